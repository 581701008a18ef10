"""Physical verification (``assemlm verify``) speed: placements checked per second per core with
the decomposition cache warm, the decomposition's time per part, and what the cache saves.

Run: ``.venv/bin/python benchmarks/bench_verify.py`` (a few minutes on 2 idle cores, on the tiny
profile's ``data/bench`` test split and ``data/assets``: run ``dvc repro generate`` first) or
``--quick`` (12 steps). ``--json OUT`` also writes every figure to ``OUT``.

Each step is checked at ``--placements`` poses (default 4: the label, identity (the inputs
left where they are, taken back to the canonical frame) and two label poses moved by 2% and
10% of the object's size, so the checks see passing, penetrating and floating parts as a
method's predictions do). Rows:

- ``decompose (cold)``: every moving and assembled part of the steps decomposed into a fresh
  cache (:mod:`assemlm.sim.convex`): seconds per part (median, max) and hulls per part;
- ``verify, warm cache, convex statics``: the stage's default: scene build + every check, one
  process; placements/s is per core;
- ``verify, warm cache, mesh statics``: the in-run baseline: the assembled parts as exact
  concave triangle meshes (``sim.static_shapes: mesh``);
- ``verify, cold cache``: the same steps with an empty cache (decomposition included);
- ``verify, 2 workers``: the stage's process pool over steps (``sim.workers: 2``), warm cache,
  placements/s per core = total / 2, over the steps repeated ``--pool-repeat`` times (default
  4) so that the workers' start-up is shared by more checks;
- ``verify, 2 workers, twice the steps``: the same over twice the repeats;
- ``2 workers, start-up excluded``: what the second run added over the first (its extra
  placements over its extra seconds, / 2 per core): the pool's rate once its workers run, and
  the start-up (the first run's seconds less its placements at that rate), which a run of the
  stage pays once.

Ratios printed below the table come from this one run (the machine is shared: compare them,
not absolute figures). Target: at least 20 placements/s/core with the cache warm. The pool's
workers are spawned (a few seconds each to import pybullet, trimesh and the settings), so on
a run of seconds the 2-worker row measures their start-up more than the checks.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from assemlm.assets.store import object_dir, read_object  # noqa: E402
from assemlm.bench.shards import read_split  # noqa: E402
from assemlm.config import load_params  # noqa: E402
from assemlm.sim.convex import ConvexCache  # noqa: E402
from assemlm.sim.runner import Placement, StepJob, run_checks  # noqa: E402
from assemlm.sim.scene import canonical_placement  # noqa: E402

COLUMNS = [
    "sample_id",
    "object_id",
    "source",
    "category",
    "macro_category",
    "moving_part",
    "fixed_parts",
    "fixed_part_names",
    "A_f",
    "b_f",
    "A_m",
    "b_m",
]


def steps(count: int, placements: int) -> list[StepJob]:
    """The first ``count`` test steps (spread over the split) with ``placements`` poses each."""
    rows = read_split(ROOT / "data/bench", "test", columns=COLUMNS).to_pylist()
    picked = [rows[i] for i in np.linspace(0, len(rows) - 1, min(count, len(rows))).round().astype(int)]
    rng = np.random.default_rng(0)
    jobs = []
    for r in picked:
        job = StepJob(
            "test",
            r["sample_id"],
            r["source"],
            r["object_id"],
            r["category"],
            r["macro_category"],
            r["moving_part"],
            list(r["fixed_parts"]),
            list(r["fixed_part_names"]),
        )
        frames = [
            np.asarray(r[k], dtype=np.float64).reshape((3, 3) if k[0] == "A" else 3)
            for k in ("A_f", "b_f", "A_m", "b_m")
        ]
        poses = [("label", np.eye(3), np.zeros(3)), ("identity", *canonical_placement(np.eye(3), np.zeros(3), *frames))]
        poses += [(f"off-{share:.0%}", np.eye(3), share * rng.normal(size=3) / np.sqrt(3)) for share in (0.02, 0.1)]
        for name, Q, c in poses[:placements]:
            job.placements.append(Placement(name, Q, c, name == "label"))
        jobs.append(job)
    return jobs


def decompose_all(jobs, cfg, cache_dir: Path) -> dict:
    cache = ConvexCache(cache_dir, cfg.decomposition)
    seconds, hulls, seen = [], [], set()
    for job in jobs:
        _, meshes = read_object(object_dir(ROOT / "data/assets", job.source, job.object_id))
        for index in (job.moving_part, *job.fixed_parts):
            if (job.object_id, index) in seen:
                continue
            seen.add((job.object_id, index))
            got = cache.get(meshes[index])
            if not got.cached:
                seconds.append(got.seconds)
                hulls.append(len(got.hulls))
    return {
        "parts": len(seconds),
        "median_s": statistics.median(seconds) if seconds else 0.0,
        "max_s": max(seconds, default=0.0),
        "total_s": sum(seconds),
        "median_hulls": statistics.median(hulls) if hulls else 0,
    }


def timed(jobs, cfg, cache_dir: Path) -> dict:
    start = time.perf_counter()
    rows = run_checks(jobs, cfg, ROOT / "data/assets", cache_dir)
    seconds = time.perf_counter() - start
    return {
        "placements": len(rows),
        "seconds": seconds,
        "per_s": len(rows) / seconds,
        "per_s_core": len(rows) / seconds / cfg.workers,
        "label_pass": float(np.mean([r["passed"] for r in rows if r["method"] == "label"])),
    }


def steady_state(short: dict, long: dict, workers: int) -> dict:
    """The pool's rate once its workers run (what ``long`` added over ``short``) and its
    start-up seconds (``short``'s seconds less its placements at that rate)."""
    rate = (long["placements"] - short["placements"]) / (long["seconds"] - short["seconds"])
    return {
        "placements": long["placements"] - short["placements"],
        "seconds": long["seconds"] - short["seconds"],
        "per_s": rate,
        "per_s_core": rate / workers,
        "label_pass": long["label_pass"],
        "start_up_s": short["seconds"] - short["placements"] / rate,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=40)
    parser.add_argument("--placements", type=int, default=4, choices=range(1, 5))
    parser.add_argument("--pool-repeat", type=int, default=4, help="the 2-worker row checks the steps this many times")
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--json")
    args = parser.parse_args()
    count = 12 if args.quick else args.steps
    params = load_params(ROOT / "params.yaml")
    one = params.sim.model_copy(update={"workers": 1})
    jobs = steps(count, args.placements)
    with tempfile.TemporaryDirectory() as tmp:
        warm_dir, cold_dir = Path(tmp) / "warm", Path(tmp) / "cold"
        results = {"decompose (cold)": decompose_all(jobs, one, warm_dir)}
        results["verify, warm cache, convex statics"] = timed(jobs, one, warm_dir)
        results["verify, warm cache, mesh statics"] = timed(
            jobs, one.model_copy(update={"static_shapes": "mesh"}), warm_dir
        )
        results["verify, cold cache"] = timed(jobs, one, cold_dir)
        two = one.model_copy(update={"workers": 2})
        results["verify, 2 workers"] = timed(jobs * args.pool_repeat, two, warm_dir)
        results["verify, 2 workers, twice the steps"] = timed(jobs * 2 * args.pool_repeat, two, warm_dir)
    results["2 workers, start-up excluded"] = steady_state(
        results["verify, 2 workers"], results["verify, 2 workers, twice the steps"], workers=2
    )
    d = results["decompose (cold)"]
    print(f"{len(jobs)} steps x {args.placements} placements (tiny profile test split)\n")
    print(
        f"decompose (cold): {d['parts']} parts, median {d['median_s']:.2f} s, max {d['max_s']:.2f} s, "
        f"total {d['total_s']:.1f} s, median {d['median_hulls']} hulls per part"
    )
    print(f"{'row':40s} {'placements/s':>12s} {'per core':>9s} {'seconds':>8s} {'label pass':>10s}")
    for name, r in results.items():
        if "per_s" in r:
            print(f"{name:40s} {r['per_s']:12.1f} {r['per_s_core']:9.1f} {r['seconds']:8.1f} {r['label_pass']:10.1%}")
    warm = results["verify, warm cache, convex statics"]
    print(f"\nwarm convex / mesh statics: {warm['per_s'] / results['verify, warm cache, mesh statics']['per_s']:.1f}x")
    print(f"warm / cold cache: {warm['per_s'] / results['verify, cold cache']['per_s']:.1f}x")
    print(f"2 workers / 1 worker (total): {results['verify, 2 workers']['per_s'] / warm['per_s']:.2f}x")
    steady = results["2 workers, start-up excluded"]
    print(
        f"2 workers, start-up excluded / 1 worker (total): {steady['per_s'] / warm['per_s']:.2f}x; "
        f"the pool's start-up: {steady['start_up_s']:.1f} s"
    )
    for name in ("verify, warm cache, convex statics", "verify, 2 workers", "2 workers, start-up excluded"):
        rate = results[name]["per_s_core"]
        print(f"target >= 20 placements/s/core, {name}: {rate:.1f} -> {'met' if rate >= 20 else 'NOT met'}")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
