"""The ``verify`` stage (DESIGN 12): every evaluated method's predicted pose checked in pybullet.

For each step of ``sim.splits`` the scene is built once (:class:`~assemlm.sim.scene.StepScene`)
and every placement is checked (:func:`~assemlm.sim.checks.check_placement`): the methods'
poses from ``reports/eval/predictions.parquet`` and two controls run with every report, the
label (``label``: the assembled pose exactly) and ``identity`` (when not evaluated). A
placement is **physically valid** when it is a geometric success (SCD below
``eval.success_threshold``, from the evaluation) and passes every check.

Outputs: ``reports/verify/results.parquet`` (one row per split, step and method: every number
and reason), ``tables.json`` and ``tables.md`` (geometric SR, physics SR and the share passing
the checks per category, macro category and All; failure reasons counted; the label's
failures listed), ``scenes-<split>.png`` (settled scenes of a fixed sample of steps per
method); ``reports/verify_plots/`` per-category bars and their CSVs; the stage's metrics.
Objects are spread over ``sim.workers`` processes; decompositions are cached under
``data/sim/convex`` (:mod:`assemlm.sim.convex`).
"""

from __future__ import annotations

import csv
import logging
import shutil
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from assemlm.bench.generate import BENCH_DIR
from assemlm.bench.shards import read_split, write_table_atomic
from assemlm.config import Params, SimConfig
from assemlm.emptiness import EmptyOutputError
from assemlm.eval.evaluate import EVAL_SPLITS, PREDICTIONS_FILE, ROTATED_SPLIT
from assemlm.eval.evaluate import REPORT_DIR as EVAL_DIR
from assemlm.sim import report
from assemlm.sim.convex import CACHE_DIR
from assemlm.sim.runner import Placement, StepJob, run_checks
from assemlm.sim.scene import canonical_placement

logger = logging.getLogger(__name__)

ASSET_DIR = "data/assets"
REPORT_DIR = "reports/verify"
PLOTS_DIR = "reports/verify_plots"
RESULTS_FILE = "results.parquet"
LABEL = "label"
IDENTITY = "identity"
_STEP_COLUMNS = [
    "sample_id",
    "object_id",
    "source",
    "category",
    "macro_category",
    "moving_part",
    "fixed_parts",
    "moving_part_name",
    "fixed_part_names",
]


# ----------------------------------------------------------------------------- inputs
def geometric_successes(eval_dir: Path) -> dict[tuple[str, str, str], bool]:
    """``(split, method, sample_id) -> SCD below the threshold`` from the evaluation."""
    path = eval_dir / "per_sample.csv"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no evaluation (run `assemlm evaluate`)")
    with path.open() as f:
        return {(r["split"], r["method"], r["sample_id"]): float(r["sr"]) > 0.5 for r in csv.DictReader(f)}


def read_predictions(eval_dir: Path) -> pa.Table:
    path = eval_dir / PREDICTIONS_FILE
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no predictions (run `assemlm evaluate`, which writes them)")
    try:
        return pq.read_table(path)
    except (pa.ArrowInvalid, OSError) as exc:
        raise ValueError(f"{path}: not a readable Parquet file: {exc}") from None


def _placement(R, t, frames: dict) -> tuple[np.ndarray, np.ndarray]:
    """:func:`canonical_placement` of a pose given row-major, in a predictions row's frames."""

    def m(values, shape):
        return np.asarray(values, dtype=np.float64).reshape(shape)

    return canonical_placement(
        m(R, (3, 3)),
        m(t, 3),
        m(frames["A_f"], (3, 3)),
        m(frames["b_f"], 3),
        m(frames["A_m"], (3, 3)),
        m(frames["b_m"], 3),
    )


def step_jobs(cfg: SimConfig, bench_dir: Path, eval_dir: Path) -> list[StepJob]:
    """Every step of ``cfg.splits`` with its placements, in (split, shard) order."""
    predictions = read_predictions(eval_dir).to_pylist()
    success = geometric_successes(eval_dir)
    methods = cfg.methods if cfg.methods is not None else list(dict.fromkeys(r["method"] for r in predictions))
    by_step: dict[tuple[str, str], list[dict]] = defaultdict(list)
    for row in predictions:
        if row["method"] in methods:
            by_step[(row["split"], row["sample_id"])].append(row)
    jobs = []
    for split in cfg.splits:
        if not any(s == split for s, _ in by_step):
            continue  # not evaluated (e.g. no zero-shot steps)
        shard_split = "test" if split == ROTATED_SPLIT else split
        steps = read_split(bench_dir, shard_split, columns=_STEP_COLUMNS).to_pylist()
        for step in steps:
            rows = by_step.get((split, step["sample_id"]), [])
            job = StepJob(
                split,
                step["sample_id"],
                step["source"],
                step["object_id"],
                step["category"],
                step["macro_category"],
                step["moving_part"],
                list(step["fixed_parts"]),
                list(step["fixed_part_names"]),
            )
            job.placements.append(Placement(LABEL, np.eye(3), np.zeros(3), True))
            for row in rows:
                Q, c = _placement(row["R"], row["t"], row)
                job.placements.append(
                    Placement(row["method"], Q, c, success.get((split, row["method"], step["sample_id"]), False))
                )
            if IDENTITY not in {p.method for p in job.placements} and rows:
                job.placements.append(Placement(IDENTITY, *_placement(np.eye(3), np.zeros(3), rows[0]), False))
            jobs.append(job)
    return jobs


# ----------------------------------------------------------------------------- stage
def verify(params: Params, workdir: Path) -> dict[str, Any]:
    """Check every placement and write the reports; returns ``tables[split][method]``."""
    cfg = params.sim
    jobs = step_jobs(cfg, workdir / BENCH_DIR, workdir / EVAL_DIR)
    if not jobs:
        raise EmptyOutputError(f"{workdir / EVAL_DIR / PREDICTIONS_FILE}: no predictions on the splits {cfg.splits}")
    start = time.perf_counter()
    rows = run_checks(jobs, cfg, workdir / ASSET_DIR, workdir / CACHE_DIR)
    elapsed = time.perf_counter() - start
    report_dir = workdir / REPORT_DIR
    if report_dir.exists():
        shutil.rmtree(report_dir)
    report_dir.mkdir(parents=True)
    write_table_atomic(pa.Table.from_pylist(rows), report_dir / RESULTS_FILE)
    weighting = {split: EVAL_SPLITS[split] for split in cfg.splits}
    tables = report.tables(rows, weighting)
    report.write_tables(tables, rows, cfg, report_dir)
    report.write_plots(tables, workdir / PLOTS_DIR)
    report.write_scene_pictures(jobs, rows, cfg, workdir / ASSET_DIR, workdir / CACHE_DIR, report_dir)
    checked = len(rows)
    decomposed = sum(r["decomposition_s"] for r in {(r["split"], r["sample_id"]): r for r in rows}.values())
    logger.info(
        "verify: %d placements of %d steps in %.1f s (%.1f/s with %d workers; decomposition %.1f s)",
        checked,
        len(jobs),
        elapsed,
        checked / elapsed,
        cfg.workers,
        decomposed,
    )
    return tables


def run_stage(params: Params, workdir: Path) -> dict[str, Any]:
    """DVC stage entry: verify, print the table, return the All and macro rows per method."""
    tables = verify(params, workdir)
    print((workdir / REPORT_DIR / "tables.md").read_text())
    report.log_artifacts(workdir / REPORT_DIR, workdir / PLOTS_DIR)
    return report.stage_metrics(tables)
