"""Ingestion throughput: the tiny profile's procedural set (params.yaml as it is) into a temp dir.

Run: ``.venv/bin/python benchmarks/bench_ingest.py [--params params.yaml] [--repeats 3]
[--categories insert_plug store_cans ...]``.

Runs the real :func:`assemlm.assets.ingest.ingest` with the step functions it calls wrapped in
timers here (the package has no timing code): the module-level names that ``ingest_one`` and
``validate_object`` look up are swapped for timing wrappers for the run, then restored. Steps:

- load/generate: ``Adapter.load`` (for the procedural source: the generator builds the meshes)
- part checks + repairs: ``check_parts`` (ingest_one calls it on the raw parts, and
  ``validate_object`` again on the canonical ones)
- canonical frame: ``canonicalize`` and ``canonical_frame_problems``
- contact check: ``contact_problems`` (surface samples, min distances, BFS)
- interpenetration check: ``penetration_problems`` (manifold3d intersections)
- write: ``write_object`` (PLY bytes, object.json, atomic rename)
- other: the rest of the run (discovery, records, report, progress), by difference

Prints objects/s, the share of time per step, time per object by category, and an
EXTRAPOLATION to the paper's scale (``profiles/paper.yaml``: instances_per_category x the number
of categories) serially and with 16 workers, assuming the measured per-object mix and perfect
scaling (ingestion itself is serial today).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from collections import defaultdict
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path
from typing import Any

from assemlm.assets import ingest as ingest_module
from assemlm.assets import validate as validate_module
from assemlm.assets.adapters import ADAPTERS
from assemlm.config import PROJECT_ROOT, load_params

#: (module, function name, step) for every wrapped step function.
STEPS = (
    (ingest_module, "check_parts", "part checks + repairs"),
    (validate_module, "check_parts", "part checks + repairs"),
    (ingest_module, "canonicalize", "canonical frame"),
    (validate_module, "canonical_frame_problems", "canonical frame"),
    (validate_module, "contact_problems", "contact check"),
    (validate_module, "penetration_problems", "interpenetration check"),
    (ingest_module, "write_object", "write"),
)
LOAD_STEP = "load/generate"
ORDER = (
    LOAD_STEP,
    "part checks + repairs",
    "canonical frame",
    "contact check",
    "interpenetration check",
    "write",
    "other",
)
PAPER_WORKERS = 16


class StepTimes:
    """Seconds and calls per step, and the seconds of each object's ``ingest_one`` by category."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = defaultdict(float)
        self.calls: dict[str, int] = defaultdict(int)
        self.per_category: dict[str, list[float]] = defaultdict(list)

    def timed_object(self, fn: Callable[..., Any]) -> Callable[..., Any]:
        """``ingest_one`` recording its wall time under the item's category."""

        def wrapper(item: Any, *args: Any, **kwargs: Any) -> Any:
            start = time.perf_counter()
            try:
                return fn(item, *args, **kwargs)
            finally:
                self.per_category[item.category].append(time.perf_counter() - start)

        return wrapper

    def timed(self, step: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            start = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                self.seconds[step] += time.perf_counter() - start
                self.calls[step] += 1

        return wrapper


@contextmanager
def timers_installed(times: StepTimes, adapter_names: list[str]) -> Iterator[None]:
    """Swap the step functions (and each adapter's ``load``) for timing wrappers, then restore."""
    with ExitStack() as stack:
        for module, name, step in STEPS:
            original = getattr(module, name)
            setattr(module, name, times.timed(step, original))
            stack.callback(setattr, module, name, original)
        original = ingest_module.ingest_one
        ingest_module.ingest_one = times.timed_object(original)
        stack.callback(setattr, ingest_module, "ingest_one", original)
        for adapter_name in adapter_names:
            adapter = ADAPTERS[adapter_name]
            adapter.load = times.timed(LOAD_STEP, adapter.load)  # instance attribute shadows the method
            stack.callback(delattr, adapter, "load")
        yield


def timed_ingest(params: Any, adapter_names: list[str]) -> tuple[float, StepTimes, Any]:
    """(wall seconds, step times, report) of one ingestion into a fresh temporary store."""
    times = StepTimes()
    with tempfile.TemporaryDirectory(prefix="bench-ingest-") as tmp, timers_installed(times, adapter_names):
        start = time.perf_counter()
        report = ingest_module.ingest(params, Path(tmp) / "assets", progress=False, workdir=PROJECT_ROOT)
        wall = time.perf_counter() - start
    times.seconds["other"] = wall - sum(times.seconds.values())
    return wall, times, report


def parallel_ingest(params: Any) -> float:
    """Wall seconds of one uninstrumented ingestion with ``assets.workers`` processes."""
    with tempfile.TemporaryDirectory(prefix="bench-ingest-") as tmp:
        start = time.perf_counter()
        ingest_module.ingest(params, Path(tmp) / "assets", progress=False, workdir=PROJECT_ROOT)
        return time.perf_counter() - start


def print_report(wall: float, times: StepTimes, report: Any, paper: Any) -> None:
    n = len(report.accepted) + len(report.rejected)
    print(
        f"ingest: {n} objects ({len(report.accepted)} accepted, {len(report.rejected)} rejected, "
        f"{sum(a.n_parts for a in report.accepted)} parts) in {wall:.2f} s on {os.cpu_count()} CPUs"
    )
    print(f"  throughput: {n / wall:.2f} objects/s ({wall / n * 1e3:.0f} ms per object), serial")
    print("  share of time per step:")
    for step in ORDER:
        seconds = times.seconds.get(step, 0.0)
        calls = times.calls.get(step, 0)
        print(
            f"    {step:<24s} {100 * seconds / wall:5.1f}%  {seconds:7.2f} s" + (f"  ({calls} calls)" if calls else "")
        )
    print("  time per object by category (ingest_one, mean):")
    for category, seconds in sorted(times.per_category.items()):
        print(f"    {category:<24s} {sum(seconds) / len(seconds) * 1e3:7.0f} ms  ({len(seconds)} objects)")
    categories = paper.assets.procedural.categories
    count = paper.assets.procedural.instances_per_category * len(categories)
    serial = count * wall / n
    print(
        f"EXTRAPOLATION (not measured) to profiles/paper.yaml: {paper.assets.procedural.instances_per_category}"
        f" instances x {len(categories)} categories = {count} objects, assuming this run's mix and cost per object:"
    )
    print(f"    serial:                        {serial / 60:8.1f} min")
    print(
        f"    {PAPER_WORKERS} workers, perfect scaling:  {serial / PAPER_WORKERS / 60:8.1f} min "
        f"({count / serial * PAPER_WORKERS:.1f} objects/s)"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--params", default=str(PROJECT_ROOT / "params.yaml"))
    parser.add_argument("--repeats", type=int, default=3, help="runs; the fastest is reported")
    parser.add_argument("--categories", nargs="+", help="procedural categories instead of params'")
    args = parser.parse_args()
    overrides = {"assets.procedural.categories": args.categories} if args.categories else None
    params = load_params(args.params, overrides=overrides)
    serial_params = load_params(args.params, overrides=(overrides or {}) | {"assets.workers": 1})
    paper = load_params(args.params, profile="paper", overrides=overrides)
    adapters = ["procedural"] * bool(params.assets.procedural.categories) + [s.adapter for s in params.assets.sources]
    # the step timers wrap functions in this process, so the instrumented runs are serial
    runs = [timed_ingest(serial_params, sorted(set(adapters))) for _ in range(max(1, args.repeats))]
    print(f"fastest of {len(runs)} serial runs: " + ", ".join(f"{r[0]:.2f} s" for r in runs))
    print_report(*min(runs, key=lambda r: r[0]), paper)
    serial = min(r[0] for r in runs)
    parallel = min(parallel_ingest(params) for _ in range(max(1, args.repeats)))
    print(
        f"measured with assets.workers = {params.assets.workers}: {parallel:.2f} s, "
        f"{serial / parallel:.2f}x the serial run"
    )


if __name__ == "__main__":
    main()
