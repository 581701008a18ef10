"""The verification's tables, plots, pictures and metrics (:mod:`assemlm.sim.verify`).

Tables use the evaluation's layout (:func:`assemlm.eval.tables.table_rows`): per category,
macro category, source and All, per method: geometric SR, physics SR (geometric success and
every check passing) and the share of placements passing every check; then the failure
reasons counted per method, and every failure of the label listed (each is an asset or
checker defect to fix or explain).
"""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from assemlm.assets.store import object_dir, read_object
from assemlm.bullet import pb
from assemlm.config import SimConfig
from assemlm.eval.plots import category_values, method_colors, prediction_sample, save_figure
from assemlm.eval.tables import SampleMetrics, markdown_table, table_rows
from assemlm.fileio import write_json_atomic, write_text_atomic
from assemlm.sim.checks import REASONS, settle
from assemlm.sim.convex import ConvexCache
from assemlm.sim.scene import StepScene, object_scale

COLUMNS = ("sr", "physics_sr", "checks_pass")
PASS_RGBA, FAIL_RGBA = (0.17, 0.63, 0.17, 1.0), (0.84, 0.15, 0.16, 1.0)
IMAGE_PX = 200


def _by(rows: list[dict[str, Any]], key: str) -> dict[str, list[dict[str, Any]]]:
    out: dict[str, list[dict[str, Any]]] = {}
    for row in rows:
        out.setdefault(row[key], []).append(row)
    return out


def tables(rows: list[dict[str, Any]], weighting: dict[str, str]) -> dict[str, dict[str, Any]]:
    """``tables[split][method][row_key][metric]``; metrics: :data:`COLUMNS` and
    ``fail/<reason>`` (the share of placements failing that check)."""
    out: dict[str, dict[str, Any]] = {}
    for split, split_rows in _by(rows, "split").items():
        out[split] = {}
        for method, r in _by(split_rows, "method").items():
            reasons = [set(x["reasons"].split()) for x in r]
            values = {
                "sr": np.array([x["geometric_success"] for x in r], dtype=float),
                "physics_sr": np.array([x["physically_valid"] for x in r], dtype=float),
                "checks_pass": np.array([x["passed"] for x in r], dtype=float),
            }
            values |= {f"fail/{reason}": np.array([reason in s for s in reasons], dtype=float) for reason in REASONS}
            m = SampleMetrics(
                np.array([x["category"] for x in r]),
                np.array([x["macro_category"] for x in r]),
                values,
                np.array([x["source"] for x in r]),
            )
            out[split][method] = table_rows(m, weighting[split])
    return out


def settings_text(cfg: SimConfig) -> str:
    d = cfg.decomposition
    return (
        f"pybullet DIRECT, time step {cfg.time_step_s:.5f} s, {cfg.solver_iterations} solver iterations, "
        f"friction {cfg.friction}, density {cfg.density_kg_m3} kg/m³, collision margin {cfg.collision_margin_m} m, "
        f"contact slop {cfg.contact_slop_m} m; assembled parts {cfg.static_shapes} (exact up to "
        f"{cfg.exact_static_faces} triangles); "
        f"settle {cfg.settle_time_s} s, insertion {cfg.insertion_time_s} s + hold {cfg.hold_time_s} s; "
        f"tolerances (share of the object's size, floor): penetration {cfg.penetration_share} "
        f"({cfg.penetration_floor_m} m), contact {cfg.contact_share} ({cfg.contact_floor_m} m), drift "
        f"{cfg.drift_share} ({cfg.drift_floor_m} m), tilt {cfg.max_tilt_deg}°, reach {cfg.reach_share} "
        f"({cfg.reach_floor_m} m) and {cfg.reach_deg}°, approach offset {cfg.approach_share}; "
        f"moving parts: {d.method} (threshold {d.threshold}, at most {d.max_hulls} hulls; convex above "
        f"{d.convex_ratio} of the hull's volume)."
    )


def failure_counts(rows: dict[str, dict[str, float]]) -> dict[str, int]:
    """Placements failing each check, from one method's table rows (its macro rows)."""
    macro = [r for k, r in rows.items() if k.startswith("macro/")]
    return {reason: round(sum(r[f"fail/{reason}"] * r["n"] for r in macro)) for reason in REASONS}


def summary_table(by_method: dict[str, Any]) -> str:
    """One row per method: its All row's geometric SR, physics SR and checks passing, and the
    placements failing each check."""
    header = ["Method", "n", "SR", "Phys. SR", "Checks pass", *REASONS]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for method, rows in by_method.items():
        cells = [f"{100 * rows['All'][c]:.1f}%" for c in COLUMNS]
        counts = map(str, failure_counts(rows).values())
        lines.append("| " + " | ".join([method, str(rows["All"]["n"]), *cells, *counts]) + " |")
    return "\n".join(lines) + "\n"


def label_failures(rows: list[dict[str, Any]], split: str) -> str:
    failed = [r for r in rows if r["split"] == split and r["method"] == "label" and not r["passed"]]
    if not failed:
        return "The label passes every check on every step.\n"
    lines = [
        "| Category | Source | Step | Reasons | Penetration (mm) | Gap (mm) | Drift (mm) | Tilt (°) | Insertion |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in sorted(failed, key=lambda r: (r["category"], r["sample_id"])):
        lines.append(
            f"| {r['category']} | {r['source']} | {r['sample_id']} | {r['reasons']} | "
            f"{1000 * r['penetration_m']:.2f} | {1000 * r['gap_m']:.2f} | {1000 * r['drift_m']:.1f} | "
            f"{r['tilt_deg']:.1f} | {r['insertion']} ({r['approach']}) |"
        )
    return "\n".join(lines) + "\n"


def write_tables(tables_: dict[str, Any], rows: list[dict[str, Any]], cfg: SimConfig, report_dir: Path) -> None:
    write_json_atomic(report_dir / "tables.json", tables_)
    parts = [
        "# Physical verification\n",
        settings_text(cfg) + "\n",
        "Phys. SR: geometric success (SCD below the threshold) and every check passing; Checks pass: the "
        "checks alone. `label` (the assembled pose) and `identity` are the controls.\n",
    ]
    for split, by_method in tables_.items():
        parts.append(f"## {split} split\n\n" + summary_table(by_method))
        parts.append(f"### {split}: per category\n\n" + markdown_table(by_method, COLUMNS))
        parts.append(f"### {split}: the label's failures\n\n" + label_failures(rows, split))
    write_text_atomic(report_dir / "tables.md", "\n".join(parts))


# ----------------------------------------------------------------------------- plots
def write_plots(tables_: dict[str, Any], plots_dir: Path) -> None:
    """Per split: ``<split>-physics-sr.png`` (a panel per method: geometric and physics SR per
    category) and the CSVs ``{sr,physics_sr}/<split>-<method>.csv`` for ``dvc plots``."""
    for split, by_method in tables_.items():
        for metric in ("sr", "physics_sr"):
            for method, rows in by_method.items():
                out = io.StringIO()
                writer = csv.writer(out, lineterminator="\n")
                writer.writerow(["category", metric])
                writer.writerows(category_values(rows, metric))
                write_text_atomic(plots_dir / metric / f"{split}-{method}.csv", out.getvalue())
        save_figure(sr_figure(by_method, split), plots_dir / f"{split}-physics-sr.png")


def sr_figure(by_method: dict[str, Any], split: str) -> Figure:
    methods = list(by_method)
    labels = [label for label, _ in category_values(by_method[methods[0]], "sr")]
    cols = min(4, len(methods))
    nrows = -(-len(methods) // cols)
    fig = Figure(figsize=(3.6 * cols, (0.17 * len(labels) + 0.8) * nrows + 0.6), layout="constrained")
    colours = method_colors(2)
    y = np.arange(len(labels))
    for k, method in enumerate(methods):
        ax = fig.add_subplot(nrows, cols, k + 1)
        for i, (metric, name) in enumerate((("sr", "geometric SR"), ("physics_sr", "physics SR"))):
            values = dict(category_values(by_method[method], metric))
            ax.barh(
                y + 0.4 * i, [100 * values.get(label, np.nan) for label in labels], 0.4, color=colours[i], label=name
            )
        ax.set_yticks(y + 0.2, labels if k % cols == 0 else [""] * len(labels), fontsize=6)
        ax.invert_yaxis()
        ax.set_xlim(0, 100)
        ax.set_title(method, fontsize=9)
        ax.tick_params(axis="x", labelsize=7)
        if k == 0:
            ax.legend(fontsize=7, loc="lower right")
    fig.suptitle(f"Geometric and physics SR (%) per category, {split} split", fontsize=11)
    return fig


# ----------------------------------------------------------------------------- pictures
def render(scene: StepScene, size_m: float) -> np.ndarray:
    """(H, W, 3) uint8: TinyRenderer view of the scene from the front-left, above."""
    boxes = np.array([scene.call(pb.getAABB, b) for b in (*scene.static, scene.moving)]).reshape(-1, 3)
    target = (0.5 * (boxes.min(0) + boxes.max(0))).tolist()
    view = pb.computeViewMatrixFromYawPitchRoll(target, 1.9 * size_m, 40.0, -28.0, 0.0, 2)
    projection = pb.computeProjectionMatrixFOV(45.0, 1.0, 0.01 * size_m, 20.0 * size_m)
    _, _, rgba, _, _ = scene.call(pb.getCameraImage, IMAGE_PX, IMAGE_PX, view, projection, renderer=pb.ER_TINY_RENDERER)
    return np.asarray(rgba, dtype=np.uint8).reshape(IMAGE_PX, IMAGE_PX, 4)[..., :3]


def settled_image(scene: StepScene, placement, row, scale: float, cfg: SimConfig) -> np.ndarray:
    """The scene after the placement's settling (as placed when the dynamic checks did not
    run), the moving part coloured by its result."""
    scene.call(pb.changeVisualShape, scene.moving, -1, rgbaColor=list(PASS_RGBA if row["passed"] else FAIL_RGBA))
    position, quaternion = scene.placement(placement.Q, placement.c)
    down = np.asarray(row["settle_gravity"], dtype=float)
    if np.isfinite(down).all():
        settle(scene, position, quaternion, down, cfg)
    else:  # it penetrates or floats: shown where placed
        scene.put(position, quaternion)
    return render(scene, scale)


def write_scene_pictures(jobs, rows, cfg: SimConfig, asset_dir: Path, cache_dir: Path, report_dir: Path) -> None:
    """``scenes-<split>.png``: ``sim.pictures`` steps (rows) by method (columns), each scene
    after settling (as placed when it penetrates or floats); the moving part green when it
    passes every check, red (with its reasons) when not."""
    if cfg.pictures == 0:
        return
    cache = ConvexCache(cache_dir, cfg.decomposition)
    result = {(r["split"], r["sample_id"], r["method"]): r for r in rows}
    by_split: dict[str, list] = {}
    for job in jobs:
        by_split.setdefault(job.split, []).append(job)
    for split, split_jobs in by_split.items():
        picked = [split_jobs[i] for i in prediction_sample(np.array([j.sample_id for j in split_jobs]), cfg.pictures)]
        methods = [p.method for p in picked[0].placements]
        fig = Figure(figsize=(2.0 * len(methods), 2.25 * len(picked)), layout="constrained")
        for i, job in enumerate(picked):
            record, meshes = read_object(object_dir(asset_dir, job.source, job.object_id))
            scale = object_scale(record.scale_m, cfg)
            with StepScene(
                [meshes[k] for k in job.fixed_parts], meshes[job.moving_part], cache, scale, cfg, visuals=True
            ) as scene:
                for j, placement in enumerate(job.placements):
                    row = result[(split, job.sample_id, placement.method)]
                    ax = fig.add_subplot(len(picked), len(methods), i * len(methods) + j + 1)
                    ax.imshow(settled_image(scene, placement, row, scale, cfg))
                    ax.set_xticks([])
                    ax.set_yticks([])
                    ax.set_xlabel(row["reasons"] or "passes", fontsize=6)
                    if i == 0:
                        ax.set_title(placement.method, fontsize=8)
                    if j == 0:
                        ax.set_ylabel(f"{job.category}\n{job.sample_id.split('/')[-1]}", fontsize=7)
        fig.suptitle(f"Settled scenes, {split} split: moving part green = every check passes, red = fails", fontsize=10)
        save_figure(fig, report_dir / f"scenes-{split}.png")


# ----------------------------------------------------------------------------- metrics
def stage_metrics(tables_: dict[str, Any]) -> dict[str, Any]:
    """``{method: {split: {All and macro rows: COLUMNS, n}, failures}}`` for ``dvc metrics``."""
    out: dict[str, Any] = {}
    for split, by_method in tables_.items():
        for method, rows in by_method.items():
            kept = {
                k: {c: r[c] for c in (*COLUMNS, "n")} for k, r in rows.items() if k == "All" or k.startswith("macro/")
            }
            out.setdefault(method, {})[split] = kept | {"failures": failure_counts(rows)}
    return out


def log_artifacts(*dirs: Path) -> None:
    """The reports and plots as MLflow artifacts of the active run (none: nothing)."""
    import mlflow

    if mlflow.active_run() is None:
        return
    for d in dirs:
        for path in sorted(Path(d).rglob("*")):
            if path.suffix in (".md", ".png", ".json"):
                mlflow.log_artifact(str(path), artifact_path=str(path.parent.relative_to(Path(d).parent)))
