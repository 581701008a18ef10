"""The fan-out of ``generate`` through a Prefect task runner: one task per shard.

- ``bench.dask_address: null`` (default): Prefect's ``ProcessPoolTaskRunner`` with
  ``bench.workers`` processes on this machine;
- ``bench.dask_address: local``: a ``distributed.LocalCluster`` of ``bench.workers``
  single-threaded worker processes (prefect-dask's ``DaskTaskRunner``);
- ``bench.dask_address: tcp://host:8786``: an existing Dask scheduler (a cluster).

A task generates the steps of its shard's objects and writes the shard file itself (so image
bytes never travel back to the driver); it returns the shard's manifest entry. With a cluster
the output directory must be one every worker can write (a shared filesystem); the README's
"Scaling out" section says how to set that up and push the result to a DVC remote on S3.

Task runs report to a Prefect API. When none is configured (no ``PREFECT_API_URL``), one
temporary server is started for the run and its URL exported, so that the pool's worker
processes report to it instead of each starting their own.
"""

from __future__ import annotations

import contextlib
import os
import uuid
from collections.abc import Callable, Iterator
from typing import Any

from prefect import flow
from prefect.futures import as_completed

from assemlm.config import Params

API_URL_ENV = "PREFECT_API_URL"
#: The parameters of the shard task, in the order the jobs give them.
SHARD_TASK_ARGS = ("split", "index", "count", "objects", "params", "out_dir")
SERVER_STARTUP_TIMEOUT_S = 120


def describe_runner(params: Params) -> str:
    """Where the fan-out runs, in words (for the progress bar)."""
    address = params.bench.dask_address
    if address is None:
        return f"process pool ({params.bench.workers} workers)"
    if address == "local":
        return f"local Dask cluster ({params.bench.workers} workers)"
    return f"Dask scheduler {address}"


def task_runner(params: Params):
    """The Prefect task runner the settings ask for (see the module docstring)."""
    address = params.bench.dask_address
    if address is None:
        from prefect.task_runners import ProcessPoolTaskRunner

        return ProcessPoolTaskRunner(max_workers=params.bench.workers)
    from prefect_dask import DaskTaskRunner

    if address == "local":
        return DaskTaskRunner(
            cluster_class="distributed.LocalCluster",
            cluster_kwargs={
                "n_workers": params.bench.workers,
                "threads_per_worker": 1,
                "processes": True,
                "dashboard_address": None,
            },
        )
    return DaskTaskRunner(address=address)


@contextlib.contextmanager
def prefect_api() -> Iterator[str]:
    """A Prefect API for the run: the configured one, else a temporary local server; its URL
    is in ``os.environ`` meanwhile (worker processes inherit it)."""
    from prefect.settings import PREFECT_API_URL, get_current_settings, temporary_settings

    configured = get_current_settings().api.url
    previous = os.environ.get(API_URL_ENV)
    server = None
    if configured:
        url = str(configured)
    else:
        from prefect.server.api.server import SubprocessASGIServer

        os.environ.setdefault("PREFECT_SERVER_ANALYTICS_ENABLED", "false")  # offline machines
        server = SubprocessASGIServer()
        server.start(timeout=SERVER_STARTUP_TIMEOUT_S)
        url = server.api_url
    os.environ[API_URL_ENV] = url
    try:
        with temporary_settings({PREFECT_API_URL: url}):
            yield url
    finally:
        if previous is None:
            os.environ.pop(API_URL_ENV, None)
        else:
            os.environ[API_URL_ENV] = previous
        if server is not None:
            from prefect.logging.handlers import APILogWorker

            APILogWorker.drain_all(timeout=5)  # the run's last logs, while the server listens
            server.stop()


#: The running fan-outs' work, by token: kept out of the flow's parameters and context,
#: which the task runner serializes to its workers (the callback holds the progress bar).
_FANOUTS: dict[str, tuple[Any, list[tuple[str, tuple]], Callable[[str, Any], None]]] = {}


def _submit_fanout(fanout: str) -> int:
    """Submit every job of fan-out ``fanout`` to the flow's task runner; returns the count."""
    shard_task, jobs, on_done = _FANOUTS[fanout]
    futures = {shard_task.submit(**dict(zip(SHARD_TASK_ARGS, args))): key for key, args in jobs}
    for future in as_completed(list(futures)):
        on_done(futures[future], future.result())
    return len(futures)


# The function keeps its own module-level name: workers receive the flow in the run context
# and must import the function by name, not unpickle it with this module's globals.
generate_shards = flow(_submit_fanout, name="assemlm-generate", log_prints=False)


def run_tasks(
    shard_task,
    jobs: list[tuple[str, tuple]],
    params: Params,
    on_done: Callable[[str, Any], None],
) -> None:
    """Run the Prefect task ``shard_task(*args)`` (defined at module level, so that workers
    import it rather than unpickle it) for every ``(key, args)`` of ``jobs`` in one run of the
    ``assemlm-generate`` flow on the configured runner; ``on_done(key, result)`` is called in
    the driver as each finishes (completion order). A failed task fails the run."""
    if not jobs:
        return
    token = uuid.uuid4().hex
    _FANOUTS[token] = (shard_task, jobs, on_done)
    try:
        with prefect_api():
            generate_shards.with_options(task_runner=task_runner(params))(token)
    finally:
        del _FANOUTS[token]
