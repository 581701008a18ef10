"""The bad-input corpus: every kind of bad input a user can hand the pipeline, each with the
error it must get, in ONE parametrized test (``test_bad_input_is_refused_cleanly``).

- Meshes and archives (``tests/bad_inputs/meshes.py``, ``scale_and_bombs.py``) are ingested in
  one run beside good objects: each broken object is rejected with its reason, naming its file,
  and the good ones land in the store.
- The other inputs (``tests/bad_inputs/files.py``: params, clouds, images, batches, shards,
  manifests, checkpoints, robot recordings) go to the ``assemlm`` command that reads them: it
  exits non-zero with an error naming the file, prints no traceback, and leaves the earlier
  outputs as they were.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from assemlm.assets.archives import is_archive
from assemlm.assets.ingest import IngestReport, ingest
from assemlm.assets.store import iter_object_dirs, read_object
from assemlm.cli import main
from assemlm.config import PROJECT_ROOT, load_params
from tests.bad_inputs import files, scale_and_bombs
from tests.bad_inputs.meshes import BROKEN, GOOD, Broken, good_inputs

# validate.overlap_fraction takes the volume of an empty intersection (trimesh warns 0/0)
pytestmark = pytest.mark.filterwarnings("ignore:.*encountered in divide:RuntimeWarning")

OBJECTS = BROKEN + [Broken(*case) for case in scale_and_bombs.CASES]
CORPUS: list[Broken | files.Refused] = OBJECTS + files.CASES
KINDS = ("meshes", "archives", "params", "clouds", "images", "shards", "manifests", "checkpoints", "robot logs")


def kind_of(case: Broken | files.Refused) -> str:
    if isinstance(case, files.Refused):
        return case.kind
    return "archives" if is_archive(Path(case.named)) else "meshes"


@pytest.fixture(scope="module")
def ingested(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, IngestReport]:
    """(source root, store, report) of one ingestion of every broken object and the good ones."""
    base = tmp_path_factory.mktemp("corpus")
    root = base / "input"
    root.mkdir()
    good_inputs(root)
    for case in OBJECTS:
        case.build(root)
    params = load_params(
        PROJECT_ROOT / "params.yaml",
        overrides={
            "assets.procedural.categories": [],
            "assets.sources": [{"adapter": "folder", "path": "input", "source": "corpus"}],
        },
    )
    store = base / "store"
    return root, store, ingest(params, store, progress=False, workdir=base)


def rejection(report: IngestReport, name: str):
    found = [r for r in report.rejected if r.object_id == name]
    assert len(found) == 1, f"{name} not rejected exactly once: {[r.object_id for r in report.rejected]}"
    return found[0]


def check_object_rejected(case: Broken, ingested: tuple[Path, Path, IngestReport]) -> None:
    root, _, report = ingested
    row = rejection(report, case.name)
    assert case.phrase in row.reason, row.reason
    named = str(root / case.named)
    assert named in row.reason or row.file == named, (row.file, row.reason)
    assert row.source == "corpus" and row.file.startswith(str(root))


def check_command_refuses(case: files.Refused, tmp: Path, capsys, monkeypatch) -> None:
    monkeypatch.chdir(tmp)
    argv = case.build(tmp)
    kept = {name: (tmp / name).read_bytes() for name in case.kept}
    capsys.readouterr()
    code = main(argv)
    err = capsys.readouterr().err
    assert code == case.code, (code, err)
    assert err.startswith("error: ") and "Traceback" not in err, err
    assert case.phrase in err, err
    assert case.named in err, err
    assert {name: (tmp / name).read_bytes() for name in case.kept} == kept, "an earlier output changed"


# ----------------------------------------------------------------------------- the corpus
def test_corpus_has_at_least_40_kinds_of_every_input() -> None:
    names = [c.name for c in CORPUS]
    assert len(names) >= 40 and len(set(names)) == len(names)
    assert {kind_of(c) for c in CORPUS} >= set(KINDS)


@pytest.mark.parametrize("case", CORPUS, ids=lambda c: f"{kind_of(c)}:{c.name}")
def test_bad_input_is_refused_cleanly(case, request, tmp_path: Path, capsys, monkeypatch) -> None:
    if isinstance(case, Broken):
        check_object_rejected(case, request.getfixturevalue("ingested"))
    else:
        check_command_refuses(case, tmp_path, capsys, monkeypatch)


# ----------------------------------------------------------------------------- beside the broken objects
def test_good_objects_land_beside_the_broken_ones(ingested) -> None:
    root, store, report = ingested
    assert sorted(a.id for a in report.accepted) == GOOD
    assert sorted(r.object_id for r in report.rejected) == sorted(c.name for c in OBJECTS)
    stored = iter_object_dirs(store)
    assert [d.name for d in stored] == GOOD
    for obj_dir in stored:
        record, meshes = read_object(obj_dir)
        assert len(meshes) == 2 and all(m.is_watertight for m in meshes)
        lo, hi = (
            np.concatenate([m.vertices for m in meshes]).min(0),
            np.concatenate([m.vertices for m in meshes]).max(0),
        )
        assert abs((hi - lo).max() - 1) < 1e-9 and abs(lo[2]) < 1e-9
    assert read_object(store / "corpus" / "good_glb")[0].original_up == "y"
    assert not (root.parent / "evil.obj").exists()  # nothing escaped the archives


def test_report_files_list_every_rejection(ingested) -> None:
    _, store, report = ingested
    text = (store / "report.md").read_text()
    for case in OBJECTS:
        assert f"| corpus | {case.name} |" in text
    assert report.summary()["objects_rejected"] == len(OBJECTS)


def test_safe_repairs_recorded_and_object_accepted(ingested) -> None:
    _, store, report = ingested
    repairs: dict[str, list[str]] = {}
    renamed: dict[str, list[str]] = {}
    for r in report.repairs:  # the parts are named 'a', 'b': the ingestion names them from the geometry
        (renamed if r.repair.endswith("(from its geometry)") else repairs).setdefault(r.object_id, []).append(r.repair)
    assert renamed["repairable"] == [
        "part 0 'a' named 'block_lower' (from its geometry)",
        "part 1 'b' named 'block_upper' (from its geometry)",
    ]
    assert {k: sorted(v) for k, v in repairs.items()} == {
        "good_stl_off": ["part 'a' (index 0): merged 28 duplicate vertices"],  # STL never shares
        "repairable": [
            "part 'b' (index 1): merged 28 duplicate vertices",
            "part 'b' (index 1): removed 1 degenerate faces",
        ],
    }
    _, meshes = read_object(store / "corpus" / "repairable")
    assert len(meshes[1].vertices) == 8 and len(meshes[1].faces) == 12 and meshes[1].is_watertight
