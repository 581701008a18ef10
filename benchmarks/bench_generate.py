"""AssemBench generation speed on one core, end to end, and what the paper's scale costs.

For the tiny profile's procedural objects (params.yaml's categories, ``instances_per_category``
instances; ingested into a temporary store first, not timed) and, on the same objects, the
paper's sizes (576 px manuals, N = 1,024):

- complete steps/s of ``object_steps`` (sampling + FPS, contact order, perturbation and labels,
  one render per state in three PNG styles, precise + vague instructions with rejection
  sampling), plus the share of each part;
- Parquet bytes per step (zstd, as the shards store them);
- ``generate()`` end to end with one worker (worker spawn, Prefect fan-out, shard writes,
  manifest), and apart from it the start-up of the temporary Prefect server a run without
  ``PREFECT_API_URL`` starts;
- FPS 10,240 -> N: the library path against the plain numpy reference, as a ratio;
- from the measured paper-size rates: core-hours and disk for 150K steps (= 900K samples:
  x 3 styles x 2 instruction kinds).

Targets (issue 4): at least 20 complete steps/s per core at the tiny profile; printed, not
asserted. Run: ``.venv/bin/python benchmarks/bench_generate.py [--categories a b ...]``.
"""

from __future__ import annotations

import argparse
import io
import os
import tempfile
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from assemlm.assets.ingest import ingest
from assemlm.assets.store import iter_object_dirs, read_object
from assemlm.bench.fanout import prefect_api
from assemlm.bench.generate import generate, object_steps, part_clouds
from assemlm.bench.order import assembly_order
from assemlm.bench.render import manual_steps
from assemlm.bench.shards import rows_to_table
from assemlm.config import PROJECT_ROOT, load_params
from assemlm.geometry.sampling import farthest_point_sampling, farthest_point_sampling_reference
from timing import median_seconds

PAPER_STEPS = 150_000
PAPER_SAMPLES = 900_000
TARGET_STEPS_PER_S = 20.0


def measure(params, object_dirs: list[Path]) -> dict[str, float]:
    """Wall seconds of ``object_steps`` over every object (one pass), its step count, the
    seconds spent rendering the manual states, and the Parquet bytes of the rows."""
    start = time.perf_counter()
    results = [object_steps(d, params) for d in object_dirs]
    total = time.perf_counter() - start
    rows = [row for r in results for row in r.rows]
    render = 0.0
    for d in object_dirs:
        record, meshes = read_object(d)
        dense, _ = part_clouds(meshes, params, record.source, record.id)
        order = record.order or assembly_order(dense, params.assets.contact_tau)
        t0 = time.perf_counter()
        manual_steps(meshes, order, params.bench.manual_size)  # incl. choosing the camera
        render += time.perf_counter() - t0
    buffer = io.BytesIO()
    pq.write_table(rows_to_table(rows), buffer, compression="zstd")
    return {"seconds": total, "steps": len(rows), "render_s": render, "bytes": buffer.tell()}


def report(name: str, m: dict[str, float]) -> float:
    rate = m["steps"] / m["seconds"]
    print(
        f"{name}: {m['steps']} steps in {m['seconds']:.2f} s = {rate:.1f} steps/s on one core "
        f"({m['seconds'] / m['steps'] * 1e3:.1f} ms/step; manuals {m['render_s'] / m['seconds']:.0%} of it); "
        f"{m['bytes'] / m['steps'] / 1024:.1f} KiB/step in Parquet"
    )
    return rate


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--categories", nargs="*", help="procedural categories (default: the tiny profile's)")
    parser.add_argument("--instances", type=int, default=None, help="instances per category")
    args = parser.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {0})  # one core; the generate() workers inherit it
    overrides = {"assets.sources": [], "bench.workers": 1}
    if args.categories:
        overrides["assets.procedural.categories"] = args.categories
    if args.instances:
        overrides["assets.procedural.instances_per_category"] = args.instances
    tiny = load_params(PROJECT_ROOT / "params.yaml", overrides=overrides)
    paper = load_params(
        PROJECT_ROOT / "params.yaml", overrides=overrides | {"bench.manual_size": 576, "bench.points": 1024}
    )
    with tempfile.TemporaryDirectory() as tmp:
        store = Path(tmp) / "assets"
        ingest(tiny, store, progress=False)
        dirs = iter_object_dirs(store)
        print(f"{len(dirs)} procedural objects ({len(tiny.assets.procedural.categories)} categories); one core\n")
        tiny_rate = report(f"tiny  ({tiny.bench.manual_size} px, N={tiny.bench.points})", measure(tiny, dirs))
        print(
            f"  target >= {TARGET_STEPS_PER_S:.0f} steps/s per core: {'meets' if tiny_rate >= TARGET_STEPS_PER_S else 'misses'}"
        )
        m = measure(paper, dirs)
        paper_rate = report(f"paper ({paper.bench.manual_size} px, N={paper.bench.points})", m)

        start = time.perf_counter()
        with prefect_api():  # what a run without PREFECT_API_URL starts first
            server_s = time.perf_counter() - start
            start = time.perf_counter()
            manifest = generate(tiny, store, Path(tmp) / "bench", progress=False)
            wall = time.perf_counter() - start
        steps = sum(shard["rows"] for shard in manifest["shards"])
        print(
            f"\ngenerate() tiny, 1 worker, end to end: {steps} steps in {wall:.1f} s = {steps / wall:.1f} steps/s "
            f"(incl. worker spawn, {len(manifest['shards'])} Prefect shard tasks, shard writes); "
            f"+ {server_s:.1f} s to start a temporary Prefect server when none is configured"
        )

    for n in (tiny.bench.points, paper.bench.points):
        points = np.random.default_rng(0).standard_normal((tiny.bench.surface_samples, 3))
        fast = median_seconds(lambda: farthest_point_sampling(points, n), 5)
        ref = median_seconds(lambda: farthest_point_sampling_reference(points, n), 3)
        print(
            f"FPS {len(points)} -> {n}: library {fast * 1e3:.1f} ms vs numpy reference {ref * 1e3:.1f} ms = {ref / fast:.1f}x"
        )

    core_hours = PAPER_STEPS / paper_rate / 3600
    disk_gb = PAPER_STEPS * m["bytes"] / m["steps"] / 1e9
    print(
        f"\npaper scale, {PAPER_STEPS:,} steps = {PAPER_SAMPLES:,} samples (x 3 styles x 2 instruction kinds), "
        f"at the measured paper-size rate: {core_hours:.1f} core-hours, {disk_gb:.1f} GB of shards "
        f"(one row per step holds all six images and both instructions)"
    )


if __name__ == "__main__":
    main()
