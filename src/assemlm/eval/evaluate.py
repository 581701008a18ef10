"""The ``evaluate`` stage: every method in ``eval.methods`` on the test split (and the zero-shot
split when present), as tables in the paper's layout. With ``eval.rotated_test`` also on
``test_so3``: the test steps with both input clouds rotated uniformly and independently
(seeded per sample, labels carried exactly), for comparing the equivariant encoder with the
non-equivariant one on inputs in arbitrary orientations.

Outputs: ``reports/eval/tables.json`` (every row), ``reports/eval/tables.md`` (methods side by
side), ``reports/eval/per_sample.csv``, ``reports/eval/predictions.parquet`` (every method's
pose per step, with the input frames it is expressed in: :data:`PREDICTION_SCHEMA`); the
stage's metrics JSON holds the "All" and macro rows, for ``dvc metrics show``;
``reports/plots/`` the plots (:mod:`assemlm.eval.plots`).
"""

from __future__ import annotations

import csv
import io
import logging
import time
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from assemlm.bench.generate import BENCH_DIR
from assemlm.bench.shards import read_pose_arrays, write_table_atomic
from assemlm.config import Params, settings_error
from assemlm.eval import plots
from assemlm.eval.methods import METHODS, setting_problems
from assemlm.eval.tables import METRICS, SampleMetrics, markdown_table, table_rows
from assemlm.fileio import write_json_atomic, write_text_atomic
from assemlm.geometry.perturb import rotate_inputs
from assemlm.geometry.rotations import random_rotations
from assemlm.geometry.symmetry import rotation_classes
from assemlm.seeding import stable_seed
from assemlm.steps import StepBatch, StepSource, sample_metrics

logger = logging.getLogger(__name__)

REPORT_DIR = "reports/eval"
#: Splits evaluated, with the "All" weighting of their tables (DESIGN 6).
EVAL_SPLITS = {"test": "weighted", "test_so3": "weighted", "zeroshot": "unweighted"}
ROTATED_SPLIT = "test_so3"
#: The per-sample metrics of the evaluation's tables (keys of :data:`~assemlm.eval.tables.METRICS`).
EVAL_COLUMNS = ("rmse_t", "scd", "sr", "scd_r", "geodesic_deg", "symmetric_deg", "scd_shape", "parse_failure")
_ID_COLUMNS = ("sample_id", "category", "macro_category", "source")
#: The perturbation terms of the inputs (DESIGN 3.5), carried so predictions map back to the
#: canonical frame (physics needs it).
FRAME_COLUMNS = ("A_f", "b_f", "A_m", "b_m")
PREDICTIONS_FILE = "predictions.parquet"
#: One row per split, step and method: the predicted pose ``(R row-major, t)`` in the fixed
#: input frame, and the frames ``(A_f, b_f, A_m, b_m)`` of the inputs the method saw.
PREDICTION_SCHEMA = pa.schema(
    [
        ("split", pa.string()),
        ("sample_id", pa.string()),
        ("method", pa.string()),
        ("R", pa.list_(pa.float64(), 9)),
        ("t", pa.list_(pa.float64(), 3)),
        ("parsed", pa.bool_()),
        ("A_f", pa.list_(pa.float64(), 9)),
        ("b_f", pa.list_(pa.float64(), 3)),
        ("A_m", pa.list_(pa.float64(), 9)),
        ("b_m", pa.list_(pa.float64(), 3)),
    ]
)


def load_batch(bench_dir: Path, split: str) -> tuple[StepBatch, dict[str, np.ndarray]]:
    """The split's steps as a :class:`StepBatch`, plus their ids, categories and input frames
    (``A_f`` (B, 3, 3), ``b_f`` (B, 3), ...)."""
    arrays = read_pose_arrays(bench_dir, split, _ID_COLUMNS + FRAME_COLUMNS)
    batch = StepBatch(
        fixed_cloud=arrays["fixed_cloud"].astype(np.float64),
        moving_cloud=arrays["moving_cloud"].astype(np.float64),
        label_R=arrays["label_R"],
        label_t=arrays["label_t"],
        source=StepSource(bench_dir, split, arrays["sample_id"]),
    )
    frames = {c: arrays[c].reshape(len(arrays[c]), *((3, 3) if c.startswith("A") else (3,))) for c in FRAME_COLUMNS}
    return batch, {c: arrays[c] for c in _ID_COLUMNS} | frames


def input_rotations(sample_ids: np.ndarray, seed: int) -> np.ndarray:
    """(B, 2, 3, 3): the uniform rotations of each step's fixed and moving input clouds in
    ``test_so3``, drawn from ``(seed, sample_id)``."""
    return (
        np.stack([random_rotations(np.random.default_rng(stable_seed(seed, ROTATED_SPLIT, s)), 2) for s in sample_ids])
        if len(sample_ids)
        else np.zeros((0, 2, 3, 3))
    )


def rotated_batch(batch: StepBatch, sample_ids: np.ndarray, seed: int) -> StepBatch:
    """``batch`` with each step's fixed and moving clouds rotated by their own uniform
    rotations (:func:`input_rotations`), labels carried by
    :func:`~assemlm.geometry.perturb.rotate_inputs`."""
    rotations = input_rotations(sample_ids, seed)
    X_f, X_m, R, t = rotate_inputs(
        batch.fixed_cloud, batch.moving_cloud, batch.label_R, batch.label_t, rotations[:, 0], rotations[:, 1]
    )
    return StepBatch(X_f, X_m, R, t, batch.source)


def rotated_frames(ids: dict[str, np.ndarray], seed: int) -> dict[str, np.ndarray]:
    """``ids`` with the input frames of ``test_so3``: a cloud rotated by ``Q`` about the origin
    has the frame ``(Q A, Q b)``."""
    rotations = input_rotations(ids["sample_id"], seed)
    Q_f, Q_m = rotations[:, 0], rotations[:, 1]
    return ids | {
        "A_f": Q_f @ ids["A_f"],
        "b_f": np.einsum("bij,bj->bi", Q_f, ids["b_f"]),
        "A_m": Q_m @ ids["A_m"],
        "b_m": np.einsum("bij,bj->bi", Q_m, ids["b_m"]),
    }


def split_batches(params: Params, bench_dir: Path):
    """``(split, weighting, batch, ids)`` of every split to evaluate that has steps."""
    for split, weighting in EVAL_SPLITS.items():
        if split == ROTATED_SPLIT:
            if not params.eval.rotated_test:
                continue
            batch, ids = load_batch(bench_dir, "test")
            batch = rotated_batch(batch, ids["sample_id"], params.seed)
            ids = rotated_frames(ids, params.seed)
        else:
            batch, ids = load_batch(bench_dir, split)
        if len(batch.label_t):
            yield split, weighting, batch, ids


def evaluate(
    params: Params, bench_dir: Path, report_dir: Path, plots_dir: Path | None = None, workdir: Path | None = None
) -> dict[str, Any]:
    """Evaluate every configured method; writes the reports (and the plots into
    ``plots_dir`` when given); trained methods read their models under ``workdir``
    (default: the current directory); returns ``tables[split][method]``."""
    workdir = Path(workdir) if workdir is not None else Path.cwd()
    if problems := setting_problems(params.eval.methods):
        raise settings_error("eval", problems)
    if not (bench_dir / "manifest.json").exists():
        raise FileNotFoundError(f"{bench_dir}: no AssemBench manifest (run `assemlm generate`)")
    tables: dict[str, dict[str, Any]] = {}
    per_sample: list[dict[str, Any]] = []
    poses: list[pa.Table] = []
    for split, weighting, batch, ids in split_batches(params, bench_dir):
        tables[split] = {}
        picked = plots.prediction_sample(ids["sample_id"])
        predictions: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        classes = rotation_classes(batch.moving_cloud)
        for k, name in enumerate(params.eval.methods, 1):
            started = time.perf_counter()
            R_hat, t_hat, *parsed = METHODS[name].predict(batch, params, workdir)
            logger.info(
                "evaluate %s: %s (%d/%d), %d steps in %.1f s",
                split,
                name,
                k,
                len(params.eval.methods),
                len(t_hat),
                time.perf_counter() - started,
            )
            predictions[name] = (R_hat[picked], t_hat[picked])
            parsed_ok = np.asarray(parsed[0] if parsed else np.ones(len(t_hat)), dtype=bool)
            poses.append(prediction_table(split, name, ids, R_hat, t_hat, parsed_ok))
            values = sample_metrics(batch, R_hat, t_hat, params.eval.success_threshold, classes)
            values["parse_failure"] = 1.0 - parsed_ok
            tables[split][name] = table_rows(
                SampleMetrics(ids["category"], ids["macro_category"], values, ids["source"]), weighting
            )
            for i, sample_id in enumerate(ids["sample_id"]):
                per_sample.append(
                    {
                        "split": split,
                        "method": name,
                        "sample_id": sample_id,
                        "source": ids["source"][i],
                        "category": ids["category"][i],
                    }
                    | {k: float(v[i]) for k, v in values.items()}
                )
        if plots_dir is not None:
            plots.write_prediction_png(
                plots_dir / f"{split}-predictions.png",
                batch.fixed_cloud[picked],
                batch.moving_cloud[picked],
                (batch.label_R[picked], batch.label_t[picked]),
                predictions,
                list(ids["sample_id"][picked]),
            )
    if not tables:
        raise ValueError(f"{bench_dir}: the test split has no steps to evaluate")
    write_reports(tables, per_sample, report_dir)
    write_table_atomic(pa.concat_tables(poses), report_dir / PREDICTIONS_FILE)
    if plots_dir is not None:
        plots.write_plot_csvs(tables, plots_dir)
        plots.write_bar_pngs(tables, plots_dir)
    return tables


def prediction_table(
    split: str, method: str, ids: dict[str, np.ndarray], R: np.ndarray, t: np.ndarray, parsed: np.ndarray
) -> pa.Table:
    """One method's poses on one split as rows of :data:`PREDICTION_SCHEMA`."""
    n = len(t)

    def flat(a: np.ndarray, width: int) -> pa.Array:
        values = pa.array(np.asarray(a, dtype=np.float64).reshape(n * width))
        return pa.FixedSizeListArray.from_arrays(values, width)

    columns = {
        "split": pa.array([split] * n),
        "sample_id": pa.array(list(ids["sample_id"])),
        "method": pa.array([method] * n),
        "R": flat(R, 9),
        "t": flat(t, 3),
        "parsed": pa.array(parsed),
    }
    columns |= {c: flat(ids[c], 9 if c.startswith("A") else 3) for c in FRAME_COLUMNS}
    return pa.table(columns, schema=PREDICTION_SCHEMA)


def write_reports(tables: dict[str, Any], per_sample: list[dict[str, Any]], report_dir: Path) -> None:
    report_dir.mkdir(parents=True, exist_ok=True)
    write_json_atomic(report_dir / "tables.json", tables)
    write_text_atomic(report_dir / "tables.md", tables_markdown(tables))
    out = io.StringIO()
    writer = csv.DictWriter(out, fieldnames=list(per_sample[0]), lineterminator="\n")
    writer.writeheader()
    writer.writerows(per_sample)
    write_text_atomic(report_dir / "per_sample.csv", out.getvalue())


def tables_markdown(tables: dict[str, Any]) -> str:
    """Main columns (RMSE(T), SCD, SR) and the secondary ones, one pair of tables per split."""
    parts = []
    for split, by_method in tables.items():
        parts.append(f"## {split} split\n\n" + markdown_table(by_method))
        parts.append(
            f"### {split}: secondary columns\n\n"
            + markdown_table(
                by_method,
                ("scd_r", "geodesic_deg", "symmetric_deg", "symmetric_deg_median", "scd_shape", "parse_failure"),
            )
        )
    legend = ", ".join(f"{METRICS[k]} = {k}" for k in EVAL_COLUMNS)
    return (
        "# Evaluation\n\n" + "\n".join(parts) + f"\nColumns: {legend}. SR in percent. The symmetric rotation "
        "error is the geodesic error against the nearest rotation the moving part's self-symmetries allow; "
        "medians are over the row's steps.\n"
    )


def champion_update(params: Params, workdir: Path, test_sr: float) -> str:
    """Move the registry's ``champion`` to the SFT ``candidate`` if its test SR is better
    (only under an MLflow run, i.e. as a stage)."""
    import mlflow

    from assemlm.training.registry import promote_if_better

    if mlflow.active_run() is None:
        return "not under an MLflow run: the model registry is left as it is"
    return promote_if_better(params.sft.registered_model, workdir / "models/sft/model", test_sr)


def run_stage(params: Params, workdir: Path) -> dict[str, Any]:
    """DVC stage entry: evaluate, print the table, return the "All" and macro rows."""
    tables = evaluate(params, workdir / BENCH_DIR, workdir / REPORT_DIR, workdir / plots.PLOTS_DIR, workdir)
    print((workdir / REPORT_DIR / "tables.md").read_text())
    if "assemlm" in params.eval.methods and "test" in tables:
        print(champion_update(params, workdir, tables["test"]["assemlm"]["All"]["sr"]))
    return {
        method: {
            split: {k: r for k, r in rows.items() if not k.startswith("category/")}
            for split, by_method in tables.items()
            for m, rows in by_method.items()
            if m == method
        }
        for method in params.eval.methods
    }
