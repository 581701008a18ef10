"""The ``generate`` stage: asset store -> AssemBench step shards + ``manifest.json``.

Per object: each part is sampled once (``bench.surface_samples`` area-weighted points, then
FPS to ``bench.points``); the order comes from contacts (or the source); step k (1..K-1)
moves part ``order[k]`` onto FPS(union of the parts before it), perturbed by the configured
policy, with the exact label (DESIGN 3). Labels outside the pose tokenizer's range are
rejected and counted. Each object joins the split it declares (:mod:`assemlm.bench.splits`;
a train object of a product held zero-shot is left out and listed) and, within it, the shard
its stable id hash picks (``bench.num_shards`` per split; shards left without steps write no
file). A shard's bytes depend only on the settings, its place and its own objects: adding or
re-ingesting a source regenerates only the shards whose objects changed, and the ledger
``.shards.json`` keeps every shard's key and manifest entry between runs (it is also what an
interrupted run resumes from). A shard is written atomically, and the same params give
byte-identical shards. A split that has objects but ends with no steps is an error naming the
rejections (:mod:`assemlm.emptiness`).
"""

from __future__ import annotations

import hashlib
import json
import logging
import shutil
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from prefect import task
from prefect.cache_policies import NO_CACHE
from rich.progress import Progress

from assemlm.assets.store import iter_object_dirs, read_object, read_record
from assemlm.bench.fanout import describe_runner, run_tasks
from assemlm.bench.instructions import StepGeometry, rejection_sample_detail
from assemlm.bench.llm import client_from_config
from assemlm.bench.order import assembly_order, check_explicit_order
from assemlm.bench.render import manual_steps
from assemlm.bench.shards import (
    INSTRUCTION_KINDS,
    MANUAL_STATES,
    SCHEMA_VERSION,
    STYLES,
    instruction_column,
    manual_column,
    rows_to_table,
    shard_name,
    write_table_atomic,
)
from assemlm.bench.splits import SPLITS, excluded_from_training, split_of, zeroshot_products
from assemlm.config import GENERATE_SETTINGS, Params, params_hash
from assemlm.emptiness import require_output
from assemlm.fileio import file_sha256, write_json_atomic
from assemlm.geometry.perturb import apply_rigid, perturbation_for, pose_label
from assemlm.geometry.pose import pose9_from_rt
from assemlm.geometry.sampling import fps_points, sample_surface
from assemlm.geometry.tokenizer import PoseTokenizer
from assemlm.log import show_progress
from assemlm.seeding import stable_seed

logger = logging.getLogger(__name__)
#: The commonest rejection reasons generate names on the terminal.
REASONS_SHOWN = 5

ASSETS_DIR = "data/assets"
BENCH_DIR = "data/bench"


@dataclass
class ObjectSteps:
    """The step rows of one object, or why it yielded none, and of its kept steps how many
    manuals needed the visibility floor (:data:`~assemlm.bench.render.MIN_NEW_PART_PIXELS`)
    and how many showed no pixel of the new part without it."""

    key: str
    rows: list[dict[str, Any]] = field(default_factory=list)
    out_of_range: int = 0
    no_instruction: int = 0
    invalid_reason: str | None = None
    manual_floor_applied: int = 0
    manual_new_part_unseen: int = 0


def part_clouds(meshes: list, params: Params, source: str, object_id: str) -> tuple[list, list]:
    """Dense surface samples (for contacts) and their FPS clouds (N, 3), one per part."""
    dense = [
        sample_surface(mesh, params.bench.surface_samples, seed=stable_seed(params.seed, source, object_id, "part", i))
        for i, mesh in enumerate(meshes)
    ]
    return dense, [fps_points(d, params.bench.points) for d in dense]


def step_instructions(geometry: StepGeometry, params: Params, seed_parts: tuple, llm=None) -> dict[str, Any] | None:
    """The precise and vague instruction columns of one step (text, judge score, rejected
    candidates), or None when every candidate of a kind was rejected. ``llm``: the optional
    chat endpoint's client (:func:`assemlm.bench.llm.client_from_config`), or None."""
    cfg = params.bench.instructions
    columns: dict[str, Any] = {}
    for kind in INSTRUCTION_KINDS:
        rng = np.random.default_rng(stable_seed(params.seed, *seed_parts, "instruction", kind))
        result = rejection_sample_detail(
            geometry, rng, cfg.candidates, kind, cfg.threshold, llm=llm, llm_candidates=cfg.llm.candidates
        )
        if result.best is None:
            return None
        col = instruction_column(kind)
        columns |= {col: result.best.text, f"{col}_score": result.score, f"{col}_rejected": result.n_rejected}
    return columns


def object_steps(object_dir: Path, params: Params, llm=None) -> ObjectSteps:
    """All steps of the object stored in ``object_dir`` (``llm``: see :func:`step_instructions`)."""
    record, meshes = read_object(object_dir)
    key = f"{record.source}/{record.id}"
    result = ObjectSteps(key=key)
    dense, clouds = part_clouds(meshes, params, record.source, record.id)
    try:
        order = (
            check_explicit_order(record.order, len(meshes))
            if record.order is not None
            else assembly_order(dense, params.assets.contact_tau)
        )
    except ValueError as exc:
        result.invalid_reason = f"{object_dir}: {exc}"
        return result
    split = split_of(record.source, record.id, params.bench.test_fraction, record.split)
    tokenizer = PoseTokenizer(params.pose.translation_range)
    names = [p.name for p in record.parts]
    manuals_by_step = manual_steps(meshes, order, params.bench.manual_size)
    n_steps = len(order) - 1
    for k in range(1, len(order)):
        fixed_parts = order[:k]
        fixed = fps_points(np.concatenate([clouds[i] for i in fixed_parts]), params.bench.points)
        moving = clouds[order[k]]
        seed = stable_seed(params.seed, record.source, record.id, "step", k)
        perturbation = perturbation_for(
            params.bench.perturbation,
            fixed,
            moving,
            np.random.default_rng(seed),
            max_rot_deg=params.bench.local.max_rot_deg,
            max_trans=params.bench.local.max_trans,
        )
        R, t = pose_label(perturbation)
        pose9 = pose9_from_rt(R, t)
        if not tokenizer.in_range(pose9):
            result.out_of_range += 1
            continue
        geometry = StepGeometry(
            names[order[k]],
            moving,
            [(names[i], clouds[i]) for i in fixed_parts],
            record.category,
            record.macro_category,
            tau=params.assets.contact_tau,
        )
        instructions = step_instructions(geometry, params, (record.source, record.id, k), llm)
        if instructions is None:
            result.no_instruction += 1
            continue
        manuals = {
            manual_column(state, style): manuals_by_step[k].images[state][style]
            for state in MANUAL_STATES
            for style in STYLES
        }
        result.rows.append(
            {
                "sample_id": f"{key}/{k:03d}",
                "object_id": record.id,
                "source": record.source,
                "category": record.category,
                "macro_category": record.macro_category,
                "split": split,
                "step": k,
                "n_steps": n_steps,
                "seed": seed,
                "moving_part": order[k],
                "fixed_parts": fixed_parts,
                "moving_part_name": names[order[k]],
                "fixed_part_names": [names[i] for i in fixed_parts],
                "fixed_cloud": apply_rigid(fixed, perturbation.A_f, perturbation.b_f),
                "moving_cloud": apply_rigid(moving, perturbation.A_m, perturbation.b_m),
                "label_R": R,
                "label_t": t,
                "pose9": pose9,
                "pose_bins": tokenizer.encode(pose9),
                "A_f": perturbation.A_f,
                "b_f": perturbation.b_f,
                "A_m": perturbation.A_m,
                "b_m": perturbation.b_m,
                **manuals,
                "manual_new_part_share": manuals_by_step[k].new_part_share,
                **instructions,
            }
        )
        result.manual_floor_applied += manuals_by_step[k].floor_applied
        result.manual_new_part_unseen += not manuals_by_step[k].new_part_visible
    return result


@dataclass(frozen=True)
class ShardPlan:
    """Objects per shard per split, and the train objects left out (their product is held
    zero-shot) as ``{"object", "product"}`` rows."""

    shards: dict[str, list[list[Path]]]
    excluded: list[dict[str, str]]


def shard_index(source: str, object_id: str, count: int) -> int:
    """The shard of an object within its split: a stable hash of its key, so one object's
    arrival or change never moves another."""
    return stable_seed("shard", source, object_id) % count


def plan_shards(object_dirs: list[Path], params: Params) -> ShardPlan:
    """Objects per shard per split (by :func:`shard_index`, sorted keys within a shard)."""
    records = [(d, read_record(d)) for d in object_dirs]
    splits = {d: split_of(r.source, r.id, params.bench.test_fraction, r.split) for d, r in records}
    held_out = zeroshot_products((splits[d], r.product) for d, r in records)
    n = params.bench.num_shards
    shards: dict[str, list[list[Path]]] = {}
    excluded = []
    for d, record in sorted(records, key=lambda item: f"{item[1].source}/{item[1].id}"):
        split = splits[d]
        if excluded_from_training(split, record.product, held_out):
            excluded.append({"object": f"{record.source}/{record.id}", "product": record.product})
            continue
        shards.setdefault(split, [[] for _ in range(n)])[shard_index(record.source, record.id, n)].append(d)
    return ShardPlan({s: shards[s] for s in SPLITS if s in shards}, excluded)


LEDGER_FILE = ".shards.json"


def _object_digest(object_dir: Path) -> str:
    """sha256 over an object's files (record and meshes), for resume keys."""
    h = hashlib.sha256()
    for f in sorted(p for p in object_dir.iterdir() if p.is_file()):
        h.update(f"{f.name}:{file_sha256(f)}\n".encode())
    return h.hexdigest()


def shard_key(params_digest: str, split: str, index: int, objects: list[Path]) -> str:
    """What a shard's bytes depend on: the settings, its place and its objects' content."""
    h = hashlib.sha256(f"{params_digest}|{split}|{index}".encode())
    for d in objects:
        h.update(f"|{d.parent.name}/{d.name}:{_object_digest(d)}".encode())
    return h.hexdigest()


def write_shard(
    split: str, index: int, count: int, objects: list[Path], params: Params, out_dir: Path
) -> dict[str, Any]:
    """Generate the steps of ``objects`` and write them as shard ``index`` of ``count`` of
    ``split`` (atomically); returns the shard's manifest entry (``file`` None when it has no
    rows). One Prefect task of the fan-out (:mod:`assemlm.bench.fanout`)."""
    rows: list[dict[str, Any]] = []
    rejected = Counter()
    manuals = Counter()
    invalid = []
    llm = client_from_config(params.bench.instructions.llm)  # None unless an endpoint is set
    for object_dir in objects:
        steps = object_steps(object_dir, params, llm)
        rejected.update(label_out_of_range=steps.out_of_range, no_instruction=steps.no_instruction)
        manuals.update(floor_applied=steps.manual_floor_applied, new_part_unseen=steps.manual_new_part_unseen)
        if steps.invalid_reason:
            invalid.append({"object": steps.key, "reason": steps.invalid_reason})
        rows.extend(steps.rows)
    counts = Counter()
    for row in rows:
        counts.update(
            ["steps", f"category/{row['category']}", f"macro/{row['macro_category']}", f"source/{row['source']}"]
        )
    counts["objects"] = len({r["object_id"] for r in rows})
    counts.update({f"manual_{k}": n for k, n in manuals.items() if n})
    entry = {
        "file": None,
        "split": split,
        "rows": len(rows),
        "sha256": None,
        "counts": dict(counts),
        "label_out_of_range": rejected["label_out_of_range"],
        "no_instruction": rejected["no_instruction"],
        "invalid_objects": invalid,
    }
    if rows:  # fewer objects than shards: no empty files (readers reject them)
        entry["file"] = shard_name(split, index, count)
        entry["sha256"] = write_table_atomic(rows_to_table(rows), out_dir / entry["file"])
    return entry


#: The fan-out's task (module level, and ``write_shard`` keeps its name: worker processes
#: import both by name).
write_shard_task = task(
    write_shard, name="generate-shard", task_run_name="shard-{split}-{index}", cache_policy=NO_CACHE
)


def _reusable(out_dir: Path) -> dict[str, dict[str, Any]]:
    """Shards of earlier or interrupted runs, by shard key, whose files are still there with
    their recorded sha256 (a key fixes the settings and the objects: a match is the same
    shard); anything else in ``out_dir`` is cleared."""
    ledger = out_dir / LEDGER_FILE
    done: dict[str, dict[str, Any]] = {}
    if ledger.is_file():
        try:
            shards = json.loads(ledger.read_text()).get("shards", {})
        except (json.JSONDecodeError, AttributeError):
            shards = {}
        for key, entry in shards.items():
            path = out_dir / entry["file"] if entry.get("file") else None
            if path is None or (path.is_file() and file_sha256(path) == entry.get("sha256")):
                done[key] = entry
    keep = {LEDGER_FILE} | {e["file"] for e in done.values() if e["file"]}
    if out_dir.exists():
        for child in out_dir.iterdir():
            if child.name not in keep:
                shutil.rmtree(child) if child.is_dir() else child.unlink()
    return done


def generate(params: Params, assets_dir: Path, out_dir: Path, progress: bool = True) -> dict[str, Any]:
    """Write all shards and ``manifest.json`` into ``out_dir``; returns the manifest.

    One Prefect task per shard to (re)generate on the configured runner
    (:mod:`assemlm.bench.fanout`). Incremental and resumable: as each shard finishes, the
    ledger records it; a rerun keeps every shard whose key (settings, place, objects' bytes)
    is unchanged and produces the same bytes as a run from scratch, whatever the runner and
    the order in which shards finished. Raises :class:`~assemlm.emptiness.EmptyOutputError`
    (after writing the manifest) when a split with objects has no steps.
    """
    object_dirs = iter_object_dirs(assets_dir)
    if not object_dirs:
        raise FileNotFoundError(f"{assets_dir}: no objects in the asset store (run `assemlm ingest`)")
    plan = plan_shards(object_dirs, params)
    digest = params_hash(params, GENERATE_SETTINGS)
    done = _reusable(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    keys: list[str] = []  # plan order: the manifest's order, whatever the completion order
    jobs: list[tuple[str, tuple]] = []
    for split, shards in plan.shards.items():
        for index, objects in enumerate(shards):
            key = shard_key(digest, split, index, objects)
            keys.append(key)
            if key not in done:
                jobs.append((key, (split, index, len(shards), objects, params, out_dir)))
    entries = {k: done[k] for k in keys if k in done}
    with Progress(disable=not (progress and show_progress())) as bar:
        task = bar.add_task(
            f"generate: {len(jobs)} of {len(keys)} shards on a {describe_runner(params)}",
            total=len(keys),
            completed=len(entries),
        )

        def record(key: str, entry: dict[str, Any]) -> None:
            entries[key] = entry
            write_json_atomic(out_dir / LEDGER_FILE, {"params_hash": digest, "shards": entries})
            bar.advance(task)

        run_tasks(write_shard_task, jobs, params, record)
    write_json_atomic(out_dir / LEDGER_FILE, {"params_hash": digest, "shards": {k: entries[k] for k in keys}})
    manifest = _manifest([entries[k] for k in keys], digest, plan.excluded)
    write_json_atomic(out_dir / "manifest.json", manifest)
    planned = {"manifest.json", LEDGER_FILE} | {s["file"] for s in manifest["shards"]}
    for child in out_dir.iterdir():  # shards of objects no longer in the store
        if child.name not in planned:
            shutil.rmtree(child) if child.is_dir() else child.unlink()
    log_outcome(manifest, out_dir / "manifest.json")
    require_output(empty_splits(manifest, plan), f"see {out_dir / 'manifest.json'} (rejected)")
    return manifest


def log_outcome(manifest: dict[str, Any], path: Path) -> None:
    """Steps per split and what was rejected, with the commonest reasons, on stderr."""
    steps = ", ".join(f"{split} {c.get('steps', 0)}" for split, c in manifest["counts"].items())
    rejected = manifest["rejected"]
    logger.info(
        "generate: steps %s; rejected: %d labels out of range, %d steps without an instruction, %d objects (%s)",
        steps,
        rejected["label_out_of_range"],
        rejected["no_instruction"],
        len(rejected["invalid_objects"]),
        path,
    )
    reasons = Counter(o["reason"] for o in rejected["invalid_objects"])
    for reason, count in reasons.most_common(REASONS_SHOWN):
        logger.warning("  rejected x%d objects: %s", count, reason)


def empty_splits(manifest: dict[str, Any], plan: ShardPlan) -> list[str]:
    """One line per split that has objects but no steps, with its rejection counts."""
    lines = []
    for split, shards in plan.shards.items():
        objects = sum(len(s) for s in shards)
        if objects and not manifest["counts"].get(split, {}).get("steps"):
            why = manifest["rejected_by_split"].get(split, {})
            lines.append(
                f"split {split!r}: {objects} objects gave no steps "
                f"(rejected steps: {why.get('label_out_of_range', 0)} label out of range, "
                f"{why.get('no_instruction', 0)} without an instruction above the judge's threshold; "
                f"invalid objects: {why.get('invalid_objects', 0)})"
            )
    return lines


def _manifest(entries: list[dict[str, Any]], digest: str, excluded: list[dict[str, str]]) -> dict[str, Any]:
    counts: dict[str, Counter] = {}
    by_split: dict[str, Counter] = {}
    for e in entries:
        counts.setdefault(e["split"], Counter()).update(e["counts"])
        by_split.setdefault(e["split"], Counter()).update(
            label_out_of_range=e["label_out_of_range"],
            no_instruction=e["no_instruction"],
            invalid_objects=len(e["invalid_objects"]),
        )
    written = [e for e in entries if e["file"]]
    return {
        "schema_version": SCHEMA_VERSION,
        "params_hash": digest,
        "content_hash": _content_hash(written),
        "counts": {split: dict(sorted(c.items())) for split, c in counts.items()},
        "rejected": {
            "label_out_of_range": sum(e["label_out_of_range"] for e in entries),
            "no_instruction": sum(e["no_instruction"] for e in entries),
            "invalid_objects": [o for e in entries for o in e["invalid_objects"]],
        },
        "rejected_by_split": {split: dict(sorted(c.items())) for split, c in by_split.items()},
        "excluded_zeroshot_products": excluded,
        "shards": [{k: e[k] for k in ("file", "split", "rows", "sha256")} for e in written],
    }


def _content_hash(shards_info: list[dict[str, Any]]) -> str:
    h = hashlib.sha256()
    for s in shards_info:
        h.update(f"{s['file']}:{s['sha256']}\n".encode())
    return h.hexdigest()


def run_stage(params: Params, workdir: Path) -> dict[str, Any]:
    """DVC stage entry: returns small metrics (steps and objects per split, rejections)."""
    manifest = generate(params, workdir / ASSETS_DIR, workdir / BENCH_DIR)
    metrics: dict[str, Any] = {
        split: {"steps": c.get("steps", 0), "objects": c.get("objects", 0)} for split, c in manifest["counts"].items()
    }
    metrics["rejected_label_out_of_range"] = manifest["rejected"]["label_out_of_range"]
    metrics["rejected_no_instruction"] = manifest["rejected"]["no_instruction"]
    metrics["rejected_objects"] = len(manifest["rejected"]["invalid_objects"])
    metrics["excluded_zeroshot_products"] = len(manifest["excluded_zeroshot_products"])
    return metrics
