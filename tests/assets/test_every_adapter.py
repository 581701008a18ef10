"""Every registered file-based adapter, ingested from a fixture built in its layout.

Each adapter ``X`` has ``tests/assets/fixtures_X.py`` defining ``build(root: Path) -> dict``:
it writes a small input tree under ``root`` and returns ``{"options": {...}, "objects": n}``
(the adapter options to use and how many objects must be accepted).
"""

from __future__ import annotations

import importlib
import pkgutil
from pathlib import Path

import numpy as np
import pytest

import tests.assets as fixtures_package
from assemlm.assets.adapters import ADAPTERS
from assemlm.assets.ingest import ingest
from assemlm.assets.store import iter_object_dirs, read_object
from assemlm.assets.validate import canonical_frame_problems, contact_problems
from assemlm.config import PROJECT_ROOT, load_params

FILE_ADAPTERS = sorted(name for name, a in ADAPTERS.items() if a.needs_path)


def fixture_builders() -> dict[str, object]:
    found = {}
    for info in pkgutil.iter_modules(fixtures_package.__path__):
        if info.name.startswith("fixtures_"):
            found[info.name.removeprefix("fixtures_")] = importlib.import_module(f"tests.assets.{info.name}").build
    return found


BUILDERS = fixture_builders()


def test_every_file_adapter_has_a_fixture():
    assert set(FILE_ADAPTERS) <= set(BUILDERS), f"missing fixtures for {set(FILE_ADAPTERS) - set(BUILDERS)}"


def ingest_fixture(adapter: str, root: Path, out: Path, options: dict):
    params = load_params(
        PROJECT_ROOT / "params.yaml",
        overrides={
            "assets.procedural.categories": [],
            "assets.sources": [{"adapter": adapter, "path": str(root), "options": options}],
        },
    )
    return ingest(params, out, progress=False, workdir=root.parent)


@pytest.mark.parametrize("adapter", FILE_ADAPTERS)
def test_adapter_fixture_ingests_into_valid_canonical_objects(adapter: str, tmp_path: Path):
    spec = BUILDERS[adapter](tmp_path / "input")
    report = ingest_fixture(adapter, tmp_path / "input", tmp_path / "store", spec["options"])
    assert not report.rejected, report.rejected
    assert len(report.accepted) == spec["objects"]
    for obj_dir in iter_object_dirs(tmp_path / "store"):
        record, meshes = read_object(obj_dir)
        assert record.source == adapter
        assert canonical_frame_problems(meshes) == []
        assert contact_problems(meshes, [p.name for p in record.parts], 0.06) == []
        vertices = np.concatenate([m.vertices for m in meshes])
        assert abs(np.ptp(vertices, axis=0).max() - 1) < 1e-6 and abs(vertices[:, 2].min()) < 1e-6


@pytest.mark.parametrize("adapter", FILE_ADAPTERS)
def test_adapter_output_is_deterministic(adapter: str, tmp_path: Path):
    spec = BUILDERS[adapter](tmp_path / "input")
    for out in ("a", "b"):
        ingest_fixture(adapter, tmp_path / "input", tmp_path / out, spec["options"])
    files_a = sorted(p.relative_to(tmp_path / "a") for p in (tmp_path / "a").rglob("*") if p.is_file())
    files_b = sorted(p.relative_to(tmp_path / "b") for p in (tmp_path / "b").rglob("*") if p.is_file())
    assert files_a == files_b
    for rel in files_a:
        assert (tmp_path / "a" / rel).read_bytes() == (tmp_path / "b" / rel).read_bytes(), rel
