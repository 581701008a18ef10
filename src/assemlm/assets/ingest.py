"""Ingestion: every configured source -> canonical frame -> validated asset store + report.

Output (DESIGN 7): ``<out_dir>/<source>/<object_id>/`` per accepted object, plus
``<out_dir>/report.json`` and ``<out_dir>/report.md``. The same params give a byte-identical
tree: every random choice derives from ``params.seed`` and stable ids (hashlib, not ``hash``).
"""

from __future__ import annotations

import shutil
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh
from pydantic import BaseModel, ConfigDict
from rich.progress import Progress

from assemlm.assets.procedural import GENERATORS, ProceduralObject
from assemlm.assets.store import (
    MacroCategory,
    ObjectRecord,
    PartRecord,
    iter_object_dirs,
    part_file_name,
    write_object,
)
from assemlm.assets.validate import check_parts, validate_object
from assemlm.config import Params
from assemlm.fileio import write_text_atomic
from assemlm.geometry.frames import CanonicalTransform, UpAxis, canonical_transform
from assemlm.seeding import stable_seed

PROCEDURAL_LICENSE = "Apache-2.0"
PROCEDURAL_ATTRIBUTION = "AssemLM procedural library"
#: The asset store, relative to the workspace (DESIGN 7).
ASSETS_DIR = "data/assets"
REPORT_JSON = "report.json"
REPORT_MD = "report.md"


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


class IngestReport(BaseModel):
    """Everything one ingestion accepted, rejected and repaired, in processing order."""

    model_config = ConfigDict(extra="forbid")

    accepted: list[AcceptedObject] = []
    rejected: list[Rejection] = []
    repairs: list[Repair] = []

    def summary(self) -> dict:
        """Small numbers for a DVC metrics JSON."""
        per_category: dict[str, dict[str, int]] = {}
        for rows, key in ((self.accepted, "accepted"), (self.rejected, "rejected")):
            for row in rows:
                counts = per_category.setdefault(row.category, {"accepted": 0, "rejected": 0})
                counts[key] += 1
        return {
            "objects_accepted": len(self.accepted),
            "objects_rejected": len(self.rejected),
            "parts": sum(a.n_parts for a in self.accepted),
            "repairs": len(self.repairs),
            "per_category": dict(sorted(per_category.items())),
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
            *_table(["category", "accepted", "rejected"],
                    [[c, n["accepted"], n["rejected"]] for c, n in s["per_category"].items()]),
            "",
            "## Rejected inputs",
            "",
            *_table(["source", "object", "file", "reason"],
                    [[r.source, r.object_id, r.file, r.reason] for r in self.rejected]),
            "",
            "## Repairs",
            "",
            *_table(["source", "object", "repair"],
                    [[r.source, r.object_id, r.repair] for r in self.repairs]),
            "",
            "## Accepted objects",
            "",
            *_table(["object", "source", "category", "macro", "parts"],
                    [[a.id, a.source, a.category, a.macro_category, a.n_parts]
                     for a in self.accepted]),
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
    """One object to ingest: where it comes from, its source frame (``up`` axis) and unit
    (``metres_per_unit``; procedural objects are built in metres)."""

    source: str
    object_id: str
    category: str
    file: str
    seed: int
    license: str
    attribution: str
    up: UpAxis
    metres_per_unit: float = 1.0

    def load(self) -> ProceduralObject:
        if self.source == "procedural":
            return GENERATORS[self.category].generate(np.random.default_rng(self.seed))
        raise ValueError(f"unknown source {self.source!r}")


def object_seed(base_seed: int, category: str, index: int) -> int:
    """The stable seed of procedural instance ``index`` of ``category`` under ``params.seed``."""
    return stable_seed(base_seed, "procedural", category, index)


def procedural_inputs(params: Params) -> Iterator[SourceInput]:
    """The procedural objects of ``params``: category by category, instance by instance."""
    cfg = params.assets.procedural
    for category in cfg.categories:
        generator = GENERATORS[category]
        for i in range(cfg.instances_per_category):
            yield SourceInput(
                source="procedural",
                object_id=f"{category}_{i:05d}",
                category=category,
                file=generator.source_file,
                seed=object_seed(params.seed, category, i),
                license=PROCEDURAL_LICENSE,
                attribution=PROCEDURAL_ATTRIBUTION,
                up="z",
            )


SOURCES = {"procedural": procedural_inputs}


def all_inputs(params: Params) -> list[SourceInput]:
    """Every input of every configured source, in a fixed order."""
    return [item for source in params.assets.sources for item in SOURCES[source](params)]


# ----------------------------------------------------------------------------- one object
def canonicalize(
    meshes: list[trimesh.Trimesh], up: UpAxis
) -> tuple[list[trimesh.Trimesh], CanonicalTransform]:
    """Copies of the assembled part meshes moved into the canonical frame (DESIGN 3.1)."""
    transform = canonical_transform(np.concatenate([m.vertices for m in meshes]), up)
    moved = []
    for mesh in meshes:
        copy = mesh.copy()
        copy.apply_transform(transform.matrix())
        moved.append(copy)
    return moved, transform


class _Rejected(Exception):
    """Internal: the object failed validation; ``args[0]`` is the reason."""


def ingest_one(item: SourceInput, params: Params, out_dir: Path) -> tuple[AcceptedObject, list[str]]:
    """Build, canonicalize, validate and store one object; returns its row and the repairs.

    Raises :class:`_Rejected` (validation) or any exception (a broken input).
    """
    obj = item.load()
    raw = check_parts(obj.meshes, obj.names)
    if not raw.ok:
        raise _Rejected("; ".join(raw.reasons))
    meshes, transform = canonicalize(raw.meshes, item.up)
    result = validate_object(meshes, obj.names, params.assets.contact_tau, seed=item.seed)
    if not result.ok:
        raise _Rejected("; ".join(result.reasons))
    record = ObjectRecord(
        id=item.object_id,
        source=item.source,
        category=obj.category,
        macro_category=obj.macro_category,
        license=item.license,
        attribution=item.attribution,
        scale_m=transform.scale_m(item.metres_per_unit),
        original_up=item.up,
        order=obj.order,
        parts=[PartRecord(file=part_file_name(i), name=n) for i, n in enumerate(obj.names)],
    )
    write_object(out_dir, record, result.meshes)
    row = AcceptedObject(id=record.id, source=record.source, category=record.category,
                         macro_category=record.macro_category, n_parts=len(record.parts))
    return row, raw.repairs + result.repairs


def remove_stale_objects(out_dir: Path, keep: set[Path]) -> None:
    """Delete stored objects of earlier runs that this run did not write."""
    for path in iter_object_dirs(out_dir):
        if path not in keep:
            shutil.rmtree(path)


# ----------------------------------------------------------------------------- all
def ingest(params: Params, out_dir: Path, progress: bool = True) -> IngestReport:
    """Ingest every source of ``params.assets`` into the store at ``out_dir`` and write the
    report there. One failing object is recorded as a rejection and never stops the others."""
    out_dir = Path(out_dir)
    report = IngestReport()
    written: set[Path] = set()
    items = all_inputs(params)
    with Progress(disable=not progress) as bar:
        task = bar.add_task("ingest assets", total=len(items))
        for item in items:
            bar.update(task, description=f"ingest {item.object_id}")
            try:
                row, repairs = ingest_one(item, params, out_dir)
            except Exception as exc:  # one bad object never stops the others
                reason = str(exc) if isinstance(exc, _Rejected) else f"{type(exc).__name__}: {exc}"
                report.rejected.append(Rejection(
                    source=item.source, object_id=item.object_id, category=item.category,
                    file=item.file, reason=reason))
            else:
                report.accepted.append(row)
                report.repairs += [
                    Repair(source=item.source, object_id=item.object_id, repair=r) for r in repairs
                ]
                written.add(out_dir / item.source / item.object_id)
            bar.advance(task)
    remove_stale_objects(out_dir, written)
    report.write(out_dir)
    return report


def run_stage(params: Params, workdir: Path) -> dict:
    """DVC stage entry: ingest into ``<workdir>/data/assets``; returns the report summary."""
    return ingest(params, Path(workdir) / ASSETS_DIR).summary()
