"""A PostgreSQL cluster of the project's own, for MLflow and Prefect when SQLite is outgrown.

The Debian packages' server (``initdb``, ``pg_ctl``), a cluster in a folder of ours (the data,
the socket and the log), listening on 127.0.0.1 only, trust authentication for the local user
``assemlm`` (loopback and the socket: a team server puts a password or certificates in the
URLs instead). As root the server runs as the ``postgres`` system user, which PostgreSQL
requires. Used by ``make serve DB=postgres`` and the tests of the Postgres back-ends:

    python -m assemlm.postgres start .serve/pg --port 5432 --databases mlflow prefect
    python -m assemlm.postgres stop .serve/pg
"""

from __future__ import annotations

import argparse
import glob
import os
import pwd
import shutil
import subprocess
import sys
from pathlib import Path

USER = "assemlm"
SERVER_USER = "postgres"  # who runs the server when we are root


class PostgresError(RuntimeError):
    """The server could not be set up, started or stopped; the message says why."""


def server_bin() -> Path:
    """The folder of ``initdb`` and ``pg_ctl``: on PATH, else Debian's newest version."""
    found = shutil.which("pg_ctl")
    if found:
        return Path(found).resolve().parent
    versions = sorted(glob.glob("/usr/lib/postgresql/*/bin/pg_ctl"), key=lambda p: int(Path(p).parts[-3]))
    if not versions:
        raise PostgresError("no PostgreSQL server found: install Debian's postgresql package")
    return Path(versions[-1]).parent


class Cluster:
    """The cluster under ``root`` (``root/data``, the socket in ``root``, ``root/server.log``)."""

    def __init__(self, root: Path, port: int = 5432) -> None:
        self.root, self.port = Path(root).resolve(), port
        self.data, self.log = self.root / "data", self.root / "server.log"

    def url(self, database: str, driver: str = "psycopg") -> str:
        """The SQLAlchemy URL of ``database`` (``psycopg`` for MLflow, ``asyncpg`` for Prefect)."""
        return f"postgresql+{driver}://{USER}@127.0.0.1:{self.port}/{database}"

    def _as_server_user(self, cmd: list[str]) -> list[str]:
        if os.geteuid() != 0:
            return cmd
        return ["runuser", "-u", SERVER_USER, "--", *cmd]

    def _run(self, cmd: list[str], what: str) -> str:
        proc = subprocess.run(self._as_server_user(cmd), capture_output=True, text=True)
        if proc.returncode != 0:
            raise PostgresError(f"{what} failed ({proc.returncode}): {proc.stderr.strip() or proc.stdout.strip()}")
        return proc.stdout

    def init(self) -> None:
        """Create the cluster unless ``root/data`` already holds one."""
        self.root.mkdir(parents=True, exist_ok=True)
        if os.geteuid() == 0:
            server = pwd.getpwnam(SERVER_USER)
            os.chown(self.root, server.pw_uid, server.pw_gid)
            if subprocess.run(["runuser", "-u", SERVER_USER, "--", "test", "-w", str(self.root)]).returncode:
                raise PostgresError(f"{self.root}: the {SERVER_USER} user cannot reach it (a folder above is not o+x)")
        if (self.data / "PG_VERSION").exists():
            return
        initdb = str(server_bin() / "initdb")
        self._run([initdb, "-D", str(self.data), "-U", USER, "--auth=trust", "-E", "UTF8", "--no-sync"], "initdb")

    def running(self) -> bool:
        cmd = [str(server_bin() / "pg_ctl"), "-D", str(self.data), "status"]
        return subprocess.run(self._as_server_user(cmd), capture_output=True).returncode == 0

    def start(self) -> None:
        """Start the server (waits until it accepts connections); a no-op when it runs."""
        self.init()
        if self.running():
            return
        options = f"-p {self.port} -k {self.root} -c listen_addresses=127.0.0.1 -c fsync=off"
        pg_ctl = str(server_bin() / "pg_ctl")
        self._run(
            [pg_ctl, "-D", str(self.data), "-l", str(self.log), "-o", options, "-w", "-t", "60", "start"], "start"
        )

    def stop(self) -> None:
        if (self.data / "postmaster.pid").exists():
            self._run([str(server_bin() / "pg_ctl"), "-D", str(self.data), "-m", "fast", "-w", "stop"], "stop")

    def psql(self, sql: str, database: str = "postgres") -> str:
        """Run ``sql`` with ``psql`` over the socket; returns its unaligned output."""
        psql = shutil.which("psql") or str(server_bin() / "psql")
        cmd = [psql, "-h", str(self.root), "-p", str(self.port), "-U", USER, "-d", database, "-At", "-c", sql]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            raise PostgresError(f"psql {sql!r} failed: {proc.stderr.strip()}")
        return proc.stdout

    def create_database(self, name: str) -> None:
        """Create database ``name`` unless it exists."""
        if not self.psql(f"SELECT 1 FROM pg_database WHERE datname = '{name}'").strip():
            self.psql(f'CREATE DATABASE "{name}"')


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m assemlm.postgres", description=__doc__.split("\n\n")[0])
    parser.add_argument("action", choices=("start", "stop", "url"))
    parser.add_argument("root", type=Path, help="the cluster's folder")
    parser.add_argument("--port", type=int, default=5432)
    parser.add_argument("--databases", nargs="*", default=[], help="create these databases (start)")
    parser.add_argument("--driver", default="psycopg", help="SQLAlchemy driver of the printed URL (url)")
    args = parser.parse_args(argv)
    cluster = Cluster(args.root, args.port)
    try:
        if args.action == "start":
            cluster.start()
            for name in args.databases:
                cluster.create_database(name)
        elif args.action == "stop":
            cluster.stop()
        else:
            print(cluster.url(args.databases[0] if args.databases else "postgres", args.driver))
    except PostgresError as exc:
        print(f"error: {exc} (log: {cluster.log})", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
