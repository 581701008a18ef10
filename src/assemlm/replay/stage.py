"""The ``replay`` stage and ``assemlm replay PATH...``: robot recordings (DESIGN 8; MCAP files,
rosbag2 directories, ROS 1 bags) turned offline into the twin's success tables.

Per recording, in one streaming pass (:mod:`.series`; memory holds one episode): its episodes
(:mod:`.episodes`, from the episode topic or the sidecar annotations), which joint-7 generation
its robot has (:mod:`.kinematics`, per episode), and, with
``logs.reinfer_model``, that model run again on each step's logged clouds, manuals and
instruction against the logged predicted pose (rotation difference in degrees, RMSE(T) of the
translations in canonical units). Outputs under ``reports/replay/`` (the stage; ``--out`` for
paths given on the command line): ``tables.json`` / ``tables.md`` (k/n per task and method,
Store Cans cumulative per step, failure reasons; simulated and real episodes apart),
``episodes/<id>.json`` and ``episodes/<id>.png`` (:mod:`.plots`) per episode, and
``recordings.json`` (what was read of each recording: counts, skipped types, notes, errors).

A recording damaged part way is replayed up to the damage, its error listed; replay fails
(naming them) when no recording gives an episode.
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from assemlm.config import LogsConfig, Params
from assemlm.fileio import write_json_atomic, write_text_atomic
from assemlm.geometry.metrics import geodesic_error_deg, rmse_translation
from assemlm.log import tqdm_disable
from assemlm.logs.reader import RecordingError
from assemlm.replay.episodes import Episode
from assemlm.replay.kinematics import KinematicsCheck, check_generation, pair_by_time
from assemlm.replay.plots import episode_figure
from assemlm.replay.series import EpisodeStream, Series, pose_matrices
from assemlm.twin.methods import Predictor, predictor
from assemlm.twin.prompts import StepPrompt
from assemlm.twin.tables import markdown, success_tables
from assemlm.twin.tasks import TASKS

REPORT_DIR = "reports/replay"
TITLE = "Replayed recordings"


# ----------------------------------------------------------------------------- recordings
def find_recordings(root: Path) -> list[Path]:
    """The recordings under ``root`` (or ``root`` itself): rosbag2 directories (with a
    ``metadata.yaml``), ``.mcap`` files outside them and ``.bag`` files, sorted."""
    root = Path(root)
    if root.is_file() or (root / "metadata.yaml").is_file():
        return [root]
    bags = sorted(p.parent for p in root.rglob("metadata.yaml"))
    inside = tuple(bags)
    files = sorted(
        p
        for p in root.rglob("*")
        if p.suffix in (".mcap", ".bag") and p.is_file() and not any(b in p.parents for b in inside)
    )
    return sorted([*bags, *files])


def kinematics(series: Series, tolerance_m: float) -> KinematicsCheck | None:
    """:func:`.kinematics.check_generation` from the robot states, else joint states paired
    with TCP poses; None without either."""
    _, q, flanges = series.robot_states
    if q:
        return check_generation(np.stack(q), pose_matrices(flanges), "robot_states", tolerance_m)
    i, j = pair_by_time(np.asarray(series.joints[0]), np.asarray(series.tcp[0]))
    if not len(i):
        return None
    return check_generation(np.stack(series.joints[1])[i], pose_matrices(series.tcp[1])[j], "tcp_pose", tolerance_m)


def recording_kinematics(checks: list[dict | None]) -> dict[str, Any] | None:
    """A recording's joint-7 verdict from its episodes' checks."""
    checks = [c for c in checks if c]
    if not checks:
        return None
    return {
        "generations": sorted({c["generation"] for c in checks if c["generation"]}),
        "mismatch": any(c["mismatch"] for c in checks),
        "ambiguous": any(c["ambiguous"] for c in checks),
    }


def _first(pairs: list) -> Any:
    return pairs[0][1] if pairs else None


def reinference(episode: Episode, series: Series, predict: Predictor) -> list[dict[str, Any]]:
    """Per step with logged inputs and a logged pose in canonical units: the model's pose again
    against the logged one."""
    rows = []
    for step in episode.steps:
        window = series.in_window(step.start_ns, step.end_ns)
        fixed, moving = _first(window.clouds["fixed"]), _first(window.clouds["moving"])
        logged = window.predicted[0] if window.predicted else None
        if fixed is None or moving is None or logged is None or logged[2] != "canonical":
            continue
        before, after = _first(window.manuals["before"]), _first(window.manuals["after"])
        prompt = StepPrompt(before, after, step.instruction or "") if before and after else None
        where = f"{episode.recording}: step {step.step}"
        new = predict(fixed, moving, prompt, where)
        rows.append(
            {
                "step": step.step,
                "rotation_deg": float(geodesic_error_deg(logged[1][:3, :3], new[:3, :3])),
                "rmse_t": float(rmse_translation(logged[1][:3, 3], new[:3, 3])),
            }
        )
    return rows


def replay_recording(
    path: Path, name: str, cfg: LogsConfig, predict: Predictor | None, episodes_dir: Path
) -> tuple[list[Episode], list[dict[str, Any]], dict[str, Any]]:
    """The episodes of one recording, their records (each written as ``episodes_dir/<id>.json``,
    with its figure beside it, as it ends) and what was read of it."""
    stream = EpisodeStream(path, name)
    found, records = [], []
    for episode, series in stream:
        episode_id = name.replace("/", "__") + f"-{len(found)}"
        check = kinematics(series, cfg.fk_tolerance_m)
        record = episode.to_json() | {"id": episode_id, "kinematics": check.to_json() if check else None}
        if predict is not None:
            record["reinference"] = reinference(episode, series, predict)
        write_json_atomic(episodes_dir / f"{episode_id}.json", record)
        if cfg.plots:
            episode_figure(episode, series, episodes_dir / f"{episode_id}.png")
        found.append(episode)
        records.append(record)
    report = stream.report
    return (
        found,
        records,
        {
            "recording": name,
            "episodes": len(found),
            "counts": dict(report.counts),
            "skipped_unknown": dict(report.skipped_unknown),
            "notes": list(report.notes),
            "error": report.error,
            "kinematics": recording_kinematics([r["kinematics"] for r in records]),
        },
    )


# ----------------------------------------------------------------------------- tables
def task_order(rows: list[dict[str, Any]]) -> list[str]:
    """The twin's task order, then any other task the rows name."""
    named = {r["task"] for r in rows}
    return [t for t in TASKS if t in named] + sorted(named - set(TASKS))


def replay_tables(found: list[Episode]) -> dict[str, Any]:
    """``{"simulated": tables, "real": tables}`` (:func:`assemlm.twin.tables.success_tables`)."""
    return {
        kind: success_tables([e.row() for e in found if e.simulated == simulated])
        for kind, simulated in (("simulated", True), ("real", False))
    }


def replay_markdown(
    table: dict[str, Any], found: list[Episode], read: list[dict[str, Any]], summary: dict[str, dict[str, float]]
) -> str:
    parts = []
    for kind, simulated in (("simulated", True), ("real", False)):
        rows = [e.row() for e in found if e.simulated == simulated]
        if rows:
            parts.append(markdown(table[kind], task_order(rows), f"{TITLE}: {kind} episodes"))
    damaged = [r for r in read if r["error"]]
    if damaged:
        parts.append(
            "## Recordings read up to damage\n\n" + "".join(f"- {r['recording']}: {r['error']}\n" for r in damaged)
        )
    mismatched = [r for r in read if r["kinematics"] and r["kinematics"]["mismatch"]]
    parts.append(
        "## Kinematics\n\n"
        + (
            f"{len(mismatched)} of {len(read)} recordings fit neither joint-7 "
            "generation:\n" + "".join(f"- {r['recording']}\n" for r in mismatched)
            if mismatched
            else f"All {len(read)} recordings fit a joint-7 generation.\n"
        )
    )
    if summary:
        parts.append(
            "## Re-inference on the logged inputs against the logged pose\n\n"
            "| Method (logged) | steps | max rotation difference (deg) | mean RMSE(T) difference |\n"
            "|---|---|---|---|\n"
            + "".join(
                f"| {m} | {s['steps']} | {s['max_rotation_deg']:.3g} | {s['mean_rmse_t']:.3g} |\n"
                for m, s in summary.items()
            )
        )
    return "\n".join(parts)


def reinference_summary(records: list[dict[str, Any]]) -> dict[str, dict[str, float]]:
    """Per method: steps re-inferred, the largest rotation difference and the mean RMSE(T)
    difference."""
    per_method: dict[str, list[dict]] = {}
    for record in records:
        per_method.setdefault(record["method"], []).extend(record.get("reinference") or [])
    return {
        m: {
            "steps": len(r),
            "max_rotation_deg": max(x["rotation_deg"] for x in r),
            "mean_rmse_t": float(np.mean([x["rmse_t"] for x in r])),
        }
        for m, r in per_method.items()
        if r
    }


# ----------------------------------------------------------------------------- entry points
def _replay_all(
    recordings: list[Path], root: Path, cfg: LogsConfig, predict: Predictor | None, episodes_dir: Path
) -> tuple[list[Episode], list[dict[str, Any]], list[dict[str, Any]], list[dict[str, str]]]:
    """(episodes, their records, what was read of each recording, the recordings not replayed);
    ValueError when no recording gave an episode."""
    found, records, read, failed = [], [], [], []
    for path in tqdm(recordings, desc="replay", unit="recording", file=sys.stderr, disable=tqdm_disable()):
        name = (
            str(path.resolve().relative_to(root.resolve()))
            if path.resolve().is_relative_to(root.resolve())
            else str(path)
        )
        try:
            episodes_of, records_of, report = replay_recording(path, name, cfg, predict, episodes_dir)
        except (RecordingError, ValueError) as exc:
            failed.append({"recording": name, "error": str(exc)})
            continue
        found += episodes_of
        records += records_of
        read.append(report)
    if not found:
        raise ValueError(
            "no episode in any recording: " + "; ".join(f["error"] for f in failed)
            if failed
            else f"no episode in the {len(recordings)} recordings"
        )
    return found, records, read, failed


def replay(paths: list[Path], root: Path, cfg: LogsConfig, predict: Predictor | None, out_dir: Path) -> dict:
    """Replay every recording under ``paths`` (named relative to ``root``) into ``out_dir``;
    returns the summary (the stage's metrics). The episodes are written to a folder beside
    ``episodes/`` that replaces it only when some recording gave episodes: a refused run leaves
    the earlier outputs as they were."""
    recordings = [r for p in paths for r in find_recordings(p)]
    if not recordings:
        raise ValueError(f"no recordings under {', '.join(map(str, paths))}")
    episodes_dir = out_dir / "episodes.partial"
    shutil.rmtree(episodes_dir, ignore_errors=True)
    try:
        found, records, read, failed = _replay_all(recordings, root, cfg, predict, episodes_dir)
    except BaseException:
        shutil.rmtree(episodes_dir, ignore_errors=True)
        raise
    shutil.rmtree(out_dir / "episodes", ignore_errors=True)
    episodes_dir.mkdir(parents=True, exist_ok=True)
    episodes_dir.replace(out_dir / "episodes")
    write_json_atomic(out_dir / "recordings.json", {"read": read, "failed": failed})
    table = replay_tables(found)
    write_json_atomic(out_dir / "tables.json", table)
    summary = reinference_summary(records)
    text = replay_markdown(table, found, read, summary)
    if failed:
        text += "\n## Recordings not replayed\n\n" + "".join(f"- {f['recording']}: {f['error']}\n" for f in failed)
    write_text_atomic(out_dir / "tables.md", text)
    print(text)
    return {
        "recordings": len(recordings),
        "episodes": len(found),
        "not_replayed": len(failed),
        "damaged": sum(bool(r["error"]) for r in read),
        "skipped_unknown": sum(sum(r["skipped_unknown"].values()) for r in read),
        "kinematics_mismatch": sum(bool(r["kinematics"] and r["kinematics"]["mismatch"]) for r in read),
        "success": {
            kind: {
                m: {t: {"successes": k, "trials": n} for t, (k, n) in per_task.items()}
                for m, per_task in tables_of["success"].items()
            }
            for kind, tables_of in table.items()
        },
        "reinference": summary,
    }


def _predictor(model_dir: Path | None, what: str) -> Predictor | None:
    if model_dir is None:
        return None
    if not model_dir.is_dir():
        raise FileNotFoundError(f"{what}: {model_dir} is not a trained model directory")
    return predictor(model_dir)


def run_stage(params: Params, workdir: Path) -> dict[str, Any]:
    """DVC stage entry: replay ``logs.dir`` into ``reports/replay``."""
    cfg = params.logs
    out_dir = workdir / REPORT_DIR
    model = workdir / cfg.reinfer_model if cfg.reinfer_model else None
    metrics = replay([workdir / cfg.dir], workdir, cfg, _predictor(model, "logs.reinfer_model"), out_dir)
    from assemlm.sim.report import log_artifacts

    log_artifacts(out_dir)
    return metrics


def replay_paths(args: argparse.Namespace, params: Params) -> int:
    """``assemlm replay PATH...``: no metrics file, no MLflow run."""
    replay(list(args.paths), Path.cwd(), params.logs, _predictor(args.model, "--model"), args.out)
    return 0
