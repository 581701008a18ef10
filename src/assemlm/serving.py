"""The registered AssemLM served over HTTP, and a bounded load test of it.

``mlflow models serve`` (MLflow's scoring server: FastAPI under uvicorn) on a registry URI
such as ``models:/assemlm@candidate``, on loopback, in this environment
(``--env-manager local``). A request is ``POST /invocations`` with
``{"inputs": [{"fixed_cloud": ..., "moving_cloud": ..., "manual_before": ..., "manual_after":
..., "instruction": ..., "id": ...}]}`` (the pyfunc's input, :class:`~assemlm.training.
registry.AssemLMPyfunc`); the answer is ``{"predictions": [...]}``, one pose per input.

:func:`load_test` sends a fixed number of requests at each concurrency from threads and
reports p50/p99 latency, throughput, errors and the server's resident memory before and
after; :data:`BAD_REQUESTS` are requests the server must refuse with a 4xx, not a crash.
``benchmarks/bench_serving.py`` prints the table.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import urllib.error
import urllib.request
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

STARTUP_TIMEOUT_S = 180


@contextmanager
def served(model_uri: str, port: int, tracking_uri: str, workers: int = 1) -> Iterator[subprocess.Popen]:
    """``mlflow models serve`` of ``model_uri`` on 127.0.0.1:``port`` until the block ends
    (its whole process group is stopped then); waits until ``/ping`` answers."""
    mlflow = Path(sys.executable).parent / "mlflow"
    cmd = [str(mlflow), "models", "serve", "-m", model_uri, "-h", "127.0.0.1", "-p", str(port)]
    cmd += ["--env-manager", "local", "-w", str(workers)]
    # MLflow starts uvicorn by name: this environment's bin first
    path = os.pathsep.join([str(Path(sys.executable).parent), os.environ.get("PATH", "")])
    env = {**os.environ, "MLFLOW_TRACKING_URI": tracking_uri, "PATH": path}
    server = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        deadline = time.monotonic() + STARTUP_TIMEOUT_S
        while not ping(port):
            if server.poll() is not None or time.monotonic() > deadline:
                output = server.stdout.read().decode(errors="replace") if server.poll() is not None else ""
                raise RuntimeError(f"`{' '.join(cmd)}` did not start serving:\n{output[-3000:]}")
            time.sleep(0.5)
        yield server
    finally:
        for sig, wait_s in ((signal.SIGTERM, 20), (signal.SIGKILL, 20)):
            try:
                os.killpg(server.pid, sig)
                server.wait(timeout=wait_s)
                break
            except ProcessLookupError:
                break
            except subprocess.TimeoutExpired:
                continue


def ping(port: int) -> bool:
    try:
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/ping", timeout=2) as r:
            return r.status == 200
    except OSError:
        return False


def post(port: int, body: bytes, content_type: str = "application/json", timeout_s: float = 300) -> tuple[int, bytes]:
    """``POST /invocations``; returns (HTTP status, body)."""
    request = urllib.request.Request(
        f"http://127.0.0.1:{port}/invocations", data=body, headers={"Content-Type": content_type}, method="POST"
    )
    try:
        with urllib.request.urlopen(request, timeout=timeout_s) as r:
            return r.status, r.read()
    except urllib.error.HTTPError as e:
        return e.code, e.read()


def request_body(inputs: list[Any]) -> bytes:
    """The JSON body for :class:`~assemlm.predict.PredictInput` ``inputs``."""

    def plain(value: Any) -> Any:
        if value is None:
            return None
        return np.asarray(value).tolist()

    rows = [
        {
            "fixed_cloud": plain(x.fixed_cloud),
            "moving_cloud": plain(x.moving_cloud),
            "manual_before": plain(x.manual_before),
            "manual_after": plain(x.manual_after),
            "instruction": x.instruction,
            "id": str(x.id),
        }
        for x in inputs
    ]
    return json.dumps({"inputs": rows}).encode()


def bad_requests(good: dict[str, Any]) -> dict[str, tuple[bytes, str]]:
    """Requests a server must refuse with a 4xx, by name: (body, content type). ``good``: one
    valid input row (as in :func:`request_body`)."""

    def body(rows: Any) -> bytes:
        return json.dumps({"inputs": rows}).encode()

    return {
        "not JSON": (b"{not json", "application/json"),
        "no inputs key": (json.dumps({"rows": [good]}).encode(), "application/json"),
        "missing moving cloud": (body([{k: v for k, v in good.items() if k != "moving_cloud"}]), "application/json"),
        "cloud of 2 numbers per point": (body([good | {"fixed_cloud": [[0.0, 1.0]] * 64}]), "application/json"),
        "cloud of one point": (body([good | {"moving_cloud": [[0.0, 0.0, 0.0]]}]), "application/json"),
        "non-finite cloud": (body([good | {"fixed_cloud": [["NaN", 0.0, 0.0]] * 64}]), "application/json"),
        "text content type": (body([good]), "text/plain"),
    }


def server_rss_mib(server: subprocess.Popen) -> float:
    """Resident memory of the server and its descendants (MiB)."""
    import psutil

    root = psutil.Process(server.pid)
    total = 0
    for p in [root, *root.children(recursive=True)]:
        try:
            total += p.memory_info().rss
        except psutil.NoSuchProcess:
            continue
    return total / 2**20


@dataclass
class LoadResult:
    concurrency: int
    requests: int
    errors: int
    p50_s: float
    p99_s: float
    throughput_rps: float
    rss_before_mib: float
    rss_after_mib: float


def load_test(server: subprocess.Popen, port: int, body: bytes, concurrency: int, requests: int) -> LoadResult:
    """``requests`` POSTs of ``body`` from ``concurrency`` threads; an error is any answer
    other than 200 with one prediction per input."""
    expected = len(json.loads(body)["inputs"])

    def one(_: int) -> tuple[float, bool]:
        started = time.perf_counter()
        status, answer = post(port, body)
        ok = status == 200 and len(json.loads(answer).get("predictions", [])) == expected
        return time.perf_counter() - started, ok

    rss_before = server_rss_mib(server)
    started = time.perf_counter()
    with ThreadPoolExecutor(concurrency) as pool:
        results = list(pool.map(one, range(requests)))
    wall = time.perf_counter() - started
    latencies = np.array([r[0] for r in results])
    return LoadResult(
        concurrency=concurrency,
        requests=requests,
        errors=sum(not r[1] for r in results),
        p50_s=float(np.percentile(latencies, 50)),
        p99_s=float(np.percentile(latencies, 99)),
        throughput_rps=requests / wall,
        rss_before_mib=rss_before,
        rss_after_mib=server_rss_mib(server),
    )


def markdown(results: list[LoadResult]) -> str:
    lines = [
        "| concurrency | requests | errors | p50 (s) | p99 (s) | throughput (req/s) | RSS before (MiB) | RSS after (MiB) |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in results:
        lines.append(
            f"| {r.concurrency} | {r.requests} | {r.errors} | {r.p50_s:.3f} | {r.p99_s:.3f} | "
            f"{r.throughput_rps:.2f} | {r.rss_before_mib:.0f} | {r.rss_after_mib:.0f} |"
        )
    return "\n".join(lines)
