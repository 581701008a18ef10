"""The real-task twin's speed: the wall time of one method's full table (4 tasks x 30 seeds on
2 cores: target at most 30 minutes), split into simulation (scenes, physics, IK), inference
(the method) and recording (the rosbag2 logs), per task.

Run: ``.venv/bin/python benchmarks/bench_twin.py`` (about 15 minutes for the oracle on an idle
2-core machine) or ``--quick`` (3 seeds). The trials run as the ``twin`` stage runs them
(``assemlm.twin.stage.run_trials``, recording included) in a temporary workspace, after the
tasks' parts are decomposed into its empty cache (timed apart). The in-run
baseline: the first ``--baseline-seeds`` seeds of every task again without a recorder; the
ratio printed is the recorded trials' mean time over the baseline's, on the same seeds.
``--json OUT`` also writes every figure to ``OUT``.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from assemlm.config import load_params  # noqa: E402
from assemlm.sim.convex import ConvexCache  # noqa: E402
from assemlm.twin.stage import CACHE_DIR, URDF_DIR, run_trials  # noqa: E402
from assemlm.twin.tasks import TASKS  # noqa: E402
from assemlm.twin.trial import METHODS, run_trial  # noqa: E402
from assemlm.twin.world import TwinWorld  # noqa: E402

TARGET_S = 30 * 60


def unrecorded(params, workdir: Path, method: str, seeds: int) -> dict[str, float]:
    """Seconds per task for seeds ``0 .. seeds - 1`` without a recorder."""
    cfg = params.sim
    cache = ConvexCache(workdir / CACHE_DIR, cfg.decomposition)
    out = {}
    for name in cfg.tasks:
        task = TASKS[name]()
        start = time.perf_counter()
        for seed in range(seeds):
            with TwinWorld([m for _, m in task.parts], cache, cfg, workdir / URDF_DIR) as world:
                run_trial(task, seed, method, METHODS[method], world, cfg, params.bench.points)
        out[name] = time.perf_counter() - start
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--method", default="oracle", choices=sorted(METHODS))
    parser.add_argument("--seeds", type=int, default=30)
    parser.add_argument("--baseline-seeds", type=int, default=3)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--json")
    args = parser.parse_args()
    seeds = 3 if args.quick else args.seeds
    base = load_params(ROOT / "params.yaml")
    data = base.model_dump()
    data["sim"]["trials"] = seeds
    data["sim"]["twin"]["methods"] = [args.method]
    params = type(base).model_validate(data)
    with tempfile.TemporaryDirectory() as tmp:
        workdir = Path(tmp)
        start = time.perf_counter()
        cache = ConvexCache(workdir / CACHE_DIR, params.sim.decomposition)
        for name in params.sim.tasks:  # decomposed once, before either timing
            for _, mesh in TASKS[name]().parts:
                cache.get(mesh)
        decomposition = time.perf_counter() - start
        start = time.perf_counter()
        rows = run_trials(params, workdir)
        total = time.perf_counter() - start
        baseline = unrecorded(params, workdir, args.method, min(args.baseline_seeds, seeds))
    print(
        f"{args.method}: {len(params.sim.tasks)} tasks x {seeds} seeds, recorded, 1 process "
        f"(the tasks' parts decomposed first: {decomposition:.1f} s, cold cache)\n"
    )
    print(f"{'task':14s} {'successes':>9s} {'wall s':>8s} {'sim s':>8s} {'infer s':>8s} {'record s':>8s}")
    figures: dict = {"total_s": total, "decomposition_s": decomposition, "tasks": {}}
    for name in params.sim.tasks:
        mine = [r for r in rows if r["task"] == name]
        sums = {k: sum(r[k] for r in mine) for k in ("wall_s", "sim_s", "inference_s", "record_s")}
        figures["tasks"][name] = sums | {"successes": sum(r["success"] for r in mine)}
        print(
            f"{name:14s} {sum(r['success'] for r in mine):4d}/{len(mine):<4d} {sums['wall_s']:8.1f} "
            f"{sums['sim_s']:8.1f} {sums['inference_s']:8.2f} {sums['record_s']:8.1f}"
        )
    parts = {k: sum(t[k] for t in figures["tasks"].values()) for k in ("sim_s", "inference_s", "record_s")}
    print(
        f"\ntotal {total:.0f} s = simulation {parts['sim_s']:.0f} s + inference {parts['inference_s']:.1f} s "
        f"+ recording {parts['record_s']:.0f} s (and set-up)"
    )
    n = min(args.baseline_seeds, seeds)
    recorded = sum(r["wall_s"] for r in rows if r["seed"] < n)
    ratio = recorded / sum(baseline.values())
    print(f"recorded / unrecorded, seeds 0..{n - 1}: {ratio:.2f}x")
    full = total * 30 / seeds
    print(
        f"target: a 4 x 30 table in at most {TARGET_S / 60:.0f} min: "
        f"{'measured' if seeds == 30 else 'scaled from ' + str(seeds) + ' seeds'} {full / 60:.1f} min -> "
        f"{'met' if full <= TARGET_S else 'NOT met'}"
    )
    figures |= {"baseline_s": baseline, "recorded_over_unrecorded": ratio}
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2))


if __name__ == "__main__":
    main()
