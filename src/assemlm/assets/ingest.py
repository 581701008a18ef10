"""Ingestion: every configured source -> canonical frame -> validated asset store + report.

Output (DESIGN 7): ``<out_dir>/<source>/<object_id>/`` per accepted object, plus
``<out_dir>/report.json`` and ``<out_dir>/report.md``. The same params give a byte-identical
tree: every random choice derives from ``params.seed`` and stable ids (hashlib, not ``hash``).
"""

from __future__ import annotations

import logging
import re
import shutil
from collections import Counter
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import trimesh
from pydantic import BaseModel, ConfigDict, ValidationError
from rich.progress import Progress

from assemlm.assets.adapters import ADAPTERS, Adapter, ObjectRef, RawObject
from assemlm.assets.naming import descriptive_names
from assemlm.assets.procedural import GENERATORS
from assemlm.assets.store import (
    MacroCategory,
    ObjectRecord,
    PartRecord,
    iter_object_dirs,
    part_file_name,
    write_object,
)
from assemlm.assets.validate import check_parts, validate_object
from assemlm.config import AssetsConfig, Params, format_validation_error, settings_error
from assemlm.emptiness import check_rejections, require_output
from assemlm.fileio import write_text_atomic
from assemlm.geometry.frames import CanonicalTransform, UpAxis, canonical_transform
from assemlm.log import show_progress
from assemlm.registry import unknown_names
from assemlm.seeding import stable_seed

#: The asset store, relative to the workspace (DESIGN 7).
ASSETS_DIR = "data/assets"
REPORT_JSON = "report.json"
REPORT_MD = "report.md"
#: The commonest rejection reasons ingest names on the terminal.
REASONS_SHOWN = 5
logger = logging.getLogger(__name__)


# ----------------------------------------------------------------------------- report
class _Row(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class AcceptedObject(_Row):
    id: str
    source: str
    category: str
    macro_category: MacroCategory
    n_parts: int


class Rejection(_Row):
    """One rejected input: ``file`` is the input it came from (source-relative or a
    package-relative generator module), ``reason`` says why."""

    source: str
    object_id: str
    category: str
    file: str
    reason: str


class Repair(_Row):
    source: str
    object_id: str
    repair: str


class SkippedSource(_Row):
    source: str
    path: str
    reason: str


class IngestReport(BaseModel):
    """Everything one ingestion accepted, rejected and repaired, in processing order, and the
    optional sources it skipped."""

    model_config = ConfigDict(extra="forbid")

    accepted: list[AcceptedObject] = []
    rejected: list[Rejection] = []
    repairs: list[Repair] = []
    skipped_sources: list[SkippedSource] = []

    def summary(self) -> dict:
        """Small numbers for a DVC metrics JSON: totals, and accepted/rejected objects per
        source and per category within each source (so a file source's ``chair`` is never
        counted with the procedural ``chair``)."""
        per_source: dict[str, dict[str, int]] = {}
        per_category: dict[str, dict[str, dict[str, int]]] = {}
        for rows, key in ((self.accepted, "accepted"), (self.rejected, "rejected")):
            for row in rows:
                per_source.setdefault(row.source, {"accepted": 0, "rejected": 0})[key] += 1
                categories = per_category.setdefault(row.source, {})
                categories.setdefault(row.category, {"accepted": 0, "rejected": 0})[key] += 1
        return {
            "objects_accepted": len(self.accepted),
            "objects_rejected": len(self.rejected),
            "parts": sum(a.n_parts for a in self.accepted),
            "repairs": len(self.repairs),
            "sources_skipped": len(self.skipped_sources),
            "per_source": dict(sorted(per_source.items())),
            "per_category": {s: dict(sorted(c.items())) for s, c in sorted(per_category.items())},
        }

    def write(self, out_dir: Path) -> None:
        """Write ``report.json`` and ``report.md`` into ``out_dir``."""
        out_dir = Path(out_dir)
        write_text_atomic(out_dir / REPORT_JSON, self.model_dump_json(indent=2) + "\n")
        write_text_atomic(out_dir / REPORT_MD, self.markdown())

    def markdown(self) -> str:
        """A readable summary with one table per section."""
        s = self.summary()
        lines = [
            "# Asset ingestion report",
            "",
            f"Accepted {s['objects_accepted']} objects ({s['parts']} parts), "
            f"rejected {s['objects_rejected']}, repairs {s['repairs']}.",
            "",
            *_table(
                ["source", "category", "accepted", "rejected"],
                [
                    [source, c, n["accepted"], n["rejected"]]
                    for source, categories in s["per_category"].items()
                    for c, n in categories.items()
                ],
            ),
            "",
            "## Rejected inputs",
            "",
            *_table(
                ["source", "object", "file", "reason"],
                [[r.source, r.object_id, r.file, r.reason] for r in self.rejected],
            ),
            "",
            "## Skipped sources",
            "",
            *_table(["source", "path", "reason"], [[r.source, r.path, r.reason] for r in self.skipped_sources]),
            "",
            "## Repairs",
            "",
            *_table(["source", "object", "repair"], [[r.source, r.object_id, r.repair] for r in self.repairs]),
            "",
            "## Accepted objects",
            "",
            *_table(
                ["object", "source", "category", "macro", "parts"],
                [[a.id, a.source, a.category, a.macro_category, a.n_parts] for a in self.accepted],
            ),
        ]
        return "\n".join(lines) + "\n"


def _cell(value: object) -> str:
    return str(value).replace("|", "\\|").replace("\n", " ")


def _table(header: list[str], rows: list[list[object]]) -> list[str]:
    if not rows:
        return ["(none)"]
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(_cell(v) for v in row) + " |" for row in rows]
    return out


# ----------------------------------------------------------------------------- inputs
@dataclass(frozen=True)
class SourceInput:
    """One object to ingest: the adapter that loads it, its options, and where it is."""

    source: str
    adapter: Adapter
    options: Any
    ref: ObjectRef
    #: The source entry's ``split`` (``hash``: none; ``None``: what the adapter declares).
    split: str | None = None

    def declared_split(self, adapter_split: str | None) -> str | None:
        """The split the stored object declares (see :mod:`assemlm.bench.splits`)."""
        if self.split is None:
            return adapter_split
        return None if self.split == "hash" else self.split

    @property
    def object_id(self) -> str:
        return self.ref.object_id

    @property
    def category(self) -> str:
        return self.ref.category

    @property
    def file(self) -> str:
        return str(self.ref.path)


def setting_problems(assets: AssetsConfig) -> list[str]:
    """What in ``assets`` no registry knows, one ``key: problem`` line each: unknown procedural
    categories, file sources' adapters (``procedural`` is not one) and their options."""
    problems = unknown_names("assets.procedural.categories", assets.procedural.categories, GENERATORS, "categories")
    file_adapters = {name: a for name, a in ADAPTERS.items() if a.needs_path}
    for i, source in enumerate(assets.sources):
        key = f"assets.sources.{i}"
        unknown = unknown_names(f"{key}.adapter", [source.adapter], file_adapters, "adapter")
        problems += unknown
        if not unknown:
            try:
                file_adapters[source.adapter].options(source.options)
            except ValidationError as err:
                detail = format_validation_error(err, f"options of adapter {source.adapter!r}").replace("\n", ";")
                problems.append(f"{key}.options: {detail}")
    return problems


def source_inputs(params: Params, workdir: Path, report: IngestReport) -> list[SourceInput]:
    """The procedural objects, then every configured file-based source's, in order. A missing
    optional source (``required: false``) is recorded in ``report`` and skipped; a missing or
    unusable required one raises the adapter's error."""
    items: list[SourceInput] = []
    if params.assets.procedural.categories:
        procedural = ADAPTERS["procedural"]
        for ref in procedural.discover(workdir, params.assets.procedural, params.seed):
            items.append(SourceInput("procedural", procedural, params.assets.procedural, ref))
    for cfg in params.assets.sources:
        root = workdir / cfg.path
        if not root.exists() and not cfg.required:
            report.skipped_sources.append(
                SkippedSource(source=cfg.source_name, path=str(root), reason="path does not exist (required: false)")
            )
            continue
        adapter = ADAPTERS[cfg.adapter]
        options = adapter.options(cfg.options)
        for ref in adapter.discover(root, options, params.seed):
            items.append(SourceInput(cfg.source_name, adapter, options, ref, cfg.split))
    return items


# ----------------------------------------------------------------------------- one object
def canonicalize(meshes: list[trimesh.Trimesh], up: UpAxis) -> tuple[list[trimesh.Trimesh], CanonicalTransform]:
    """Copies of the assembled part meshes moved into the canonical frame (DESIGN 3.1)."""
    transform = canonical_transform(np.concatenate([m.vertices for m in meshes]), up)
    moved = []
    for mesh in meshes:
        copy = mesh.copy()
        copy.apply_transform(transform.matrix())
        moved.append(copy)
    return moved, transform


def part_names(meshes: list[trimesh.Trimesh], obj: RawObject) -> tuple[list[str], list[str]]:
    """The names instructions use for the canonical ``meshes`` of ``obj``, and one line per
    part renamed: :func:`~assemlm.assets.naming.descriptive_names`, except for fragments,
    whose pieces are pieces by nature (``piece_3`` is spoken "piece 3")."""
    if obj.macro_category == "fragment":
        return obj.names, []
    return descriptive_names(meshes, obj.names)


class _Rejected(Exception):
    """Internal: the object failed validation; ``args`` are the reason and the category the
    loaded object declared."""


def ingest_one(item: SourceInput, params: Params, out_dir: Path) -> tuple[AcceptedObject, list[str]]:
    """Load, check, canonicalize, validate and store one object; returns its row and what was
    changed (the adapter's changes, then the safe repairs).

    Raises :class:`_Rejected` (validation) or any exception (a broken input).
    """
    obj = item.adapter.load(item.ref, item.options)
    raw = check_parts(obj.meshes, obj.names, obj.metres_per_unit)
    if not raw.ok:
        raise _Rejected("; ".join(raw.reasons), obj.category)
    meshes, transform = canonicalize(raw.meshes, obj.up)
    scale_m = None if obj.metres_per_unit is None else transform.scale_m(obj.metres_per_unit)
    seed = stable_seed(params.seed, item.source, item.object_id)
    result = validate_object(meshes, obj.names, params.assets.contact_tau, seed=seed, scale_m=scale_m)
    if not result.ok:  # named as the source names them, so the user finds the part
        raise _Rejected("; ".join(result.reasons), obj.category)
    names, renamed = part_names(result.meshes, obj)
    record = ObjectRecord(
        id=item.object_id,
        source=item.source,
        category=obj.category,
        macro_category=obj.macro_category,
        license=obj.license,
        attribution=obj.attribution,
        scale_m=scale_m,
        original_up=obj.up,
        split=item.declared_split(obj.split),
        order=obj.order,
        product=obj.product,
        parts=[PartRecord(file=part_file_name(i), name=n) for i, n in enumerate(names)],
    )
    write_object(out_dir, record, result.meshes)
    row = AcceptedObject(
        id=record.id,
        source=record.source,
        category=record.category,
        macro_category=record.macro_category,
        n_parts=len(record.parts),
    )
    return row, obj.changes + raw.repairs + result.repairs + renamed


def remove_stale_objects(out_dir: Path, keep: set[Path]) -> None:
    """Delete stored objects of earlier runs that this run did not write."""
    for path in iter_object_dirs(out_dir):
        if path not in keep:
            shutil.rmtree(path)


# ----------------------------------------------------------------------------- all
@dataclass(frozen=True)
class _Outcome:
    """What one object's ingestion gave: a stored row and its changes, or a rejection reason."""

    row: AcceptedObject | None
    repairs: list[str]
    reason: str | None
    category: str | None = None  # a rejected object's category, when it loaded


def _ingest_task(args: tuple[SourceInput, Params, Path]) -> _Outcome:
    item, params, out_dir = args
    try:
        row, repairs = ingest_one(item, params, out_dir)
    except _Rejected as exc:
        return _Outcome(None, [], exc.args[0], exc.args[1])
    except Exception as exc:  # one bad object never stops the others
        return _Outcome(None, [], f"{type(exc).__name__}: {exc}")
    return _Outcome(row, repairs, None)


def _outcomes(tasks: list[tuple[SourceInput, Params, Path]], workers: int) -> Iterator[_Outcome]:
    """Outcomes in task order, from ``workers`` processes (in this process when 1)."""
    if workers == 1:
        yield from map(_ingest_task, tasks)
        return
    with ProcessPoolExecutor(max_workers=workers) as pool:
        yield from pool.map(_ingest_task, tasks, chunksize=4)


def ingest(params: Params, out_dir: Path, progress: bool = True, workdir: Path | None = None) -> IngestReport:
    """Ingest every source of ``params.assets`` (source paths relative to ``workdir``, default
    the cwd) into the store at ``out_dir`` with ``assets.workers`` processes, and write the
    report there. One failing object is recorded as a rejection and never stops the others;
    the store and the report do not depend on the number of workers."""
    out_dir = Path(out_dir)
    workdir = Path(workdir) if workdir is not None else Path.cwd()
    if problems := setting_problems(params.assets):
        raise settings_error("assets", problems)
    report = IngestReport()
    written: set[Path] = set()
    items = source_inputs(params, workdir, report)
    tasks = [(item, params, out_dir) for item in items]
    with Progress(disable=not (progress and show_progress())) as bar:
        task = bar.add_task("ingest assets", total=len(items))
        for item, outcome in zip(items, _outcomes(tasks, params.assets.workers)):
            if outcome.row is None:
                report.rejected.append(
                    Rejection(
                        source=item.source,
                        object_id=item.object_id,
                        category=outcome.category or item.category,
                        file=item.file,
                        reason=outcome.reason,
                    )
                )
            else:
                report.accepted.append(outcome.row)
                report.repairs += [
                    Repair(source=item.source, object_id=item.object_id, repair=r) for r in outcome.repairs
                ]
                written.add(out_dir / item.source / item.object_id)
            bar.advance(task)
    report.write(out_dir)
    log_outcome(report, out_dir / REPORT_MD)
    require_output(empty_sources(items, report), f"see {out_dir / REPORT_MD}")
    remove_stale_objects(out_dir, written)
    check_rejections(len(report.rejected), len(items), "objects", f"see {out_dir / REPORT_MD}")
    return report


def log_outcome(report: IngestReport, report_md: Path) -> None:
    """How many objects were accepted and rejected, and the commonest reasons, on stderr."""
    logger.info(
        "ingest: %d objects accepted, %d rejected, %d sources skipped (report: %s)",
        len(report.accepted),
        len(report.rejected),
        len(report.skipped_sources),
        report_md,
    )
    reasons = Counter(f"{r.source}: {_reason_kind(r.reason)}" for r in report.rejected)
    for reason, count in reasons.most_common(REASONS_SHOWN):
        logger.warning("  rejected x%d  %s", count, reason)
    for skipped in report.skipped_sources:
        logger.warning("  skipped source %s (%s): %s", skipped.source, skipped.path, skipped.reason)


def _reason_kind(reason: str) -> str:
    """A rejection reason without its exception type and file name, for grouping."""
    reason = re.sub(r"^[A-Z]\w*(Error|Exception): ", "", reason)
    return re.sub(r"^\S*[/\\]\S*: ", "", reason)


def empty_sources(items: list[SourceInput], report: IngestReport) -> list[str]:
    """One line per source that listed objects but had every one rejected: its name, how many
    and the commonest reasons."""
    listed = Counter(item.source for item in items)
    accepted = Counter(row.source for row in report.accepted)
    lines = []
    for source, n in listed.items():
        if accepted[source]:
            continue
        reasons = Counter(_reason_kind(r.reason) for r in report.rejected if r.source == source)
        common = "; ".join(f"{reason} (x{count})" for reason, count in reasons.most_common(3))
        lines.append(f"source {source!r}: all {n} objects rejected: {common}")
    return lines


def run_stage(params: Params, workdir: Path) -> dict:
    """DVC stage entry: ingest into ``<workdir>/data/assets``; returns the report summary."""
    return ingest(params, Path(workdir) / ASSETS_DIR, workdir=Path(workdir)).summary()
