"""The IKEA Furniture Assembly Environment adapter: MuJoCo transforms composed exactly (mesh
scale, geom pose, body pose, nested bodies; w-first quaternions), names, categories and
products, every rejection with its reason, and the real models of the shared data."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import trimesh
from pydantic import ValidationError

from assemlm.assets.adapters import ADAPTERS, AdapterError
from assemlm.assets.adapters.ikea_furniture_env import (
    ATTRIBUTION,
    UNKNOWN_CATEGORY,
    product_of,
)
from tests.assets.fixtures_folder import ingest_source
from tests.assets.fixtures_ikea_furniture_env import TABLE_XML, build, write_model, write_table
from tests.conftest import SHARED_DATA

ADAPTER_NAME = "ikea_furniture_env"

ADAPTER = ADAPTERS["ikea_furniture_env"]
REAL = SHARED_DATA / "ikea_furniture_env"
TETRA = trimesh.Trimesh(
    vertices=[[1, 2, 3], [4, 1, 2], [2, 5, 1], [3, 3, 6]],
    faces=[[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]],
    process=False,
)
NESTED_XML = """\
<mujoco model="table_nested_0001">
  <asset><mesh file="table_nested_0001/tetra.stl" name="tetra" scale="2 3 4" /></asset>
  <worldbody>
    <body name="frame" pos="5 0 0" quat="0.5 0.5 0.5 0.5">
      <geom name="noviz_collision_frame" size="1 1 1" type="box" />
      <body name="0_part0" pos="0 0 10" quat="0 2 0 0">
        <geom mesh="tetra" name="0_part0_mesh" pos="1 0 0" quat="0.7 0 0 0.7" type="mesh" />
      </body>
    </body>
  </worldbody>
</mujoco>
"""


# ----------------------------------------------------------------------------- helpers
def refs_of(root: Path, **options):
    return ADAPTER.discover(root, ADAPTER.options(options), 0)


def load(path: Path):
    """The object of the model file ``path`` (discovered from its folder)."""
    ref = next(r for r in refs_of(path.parent) if r.path == path)
    return ADAPTER.load(ref, ADAPTER.options({}))


def edited_table(objects: Path, old: str, new: str) -> Path:
    """The fixture table with ``old`` replaced by ``new`` in its XML."""
    path = write_table(objects)
    assert old in path.read_text()
    path.write_text(path.read_text().replace(old, new))
    return path


# ----------------------------------------------------------------------------- transforms
def test_vertices_are_scaled_then_placed_by_geom_body_and_parent_poses(tmp_path: Path):
    path = write_model(tmp_path, "table_nested_0001", NESTED_XML, {"tetra.stl": TETRA})
    obj = load(path)
    raw = np.asarray(trimesh.load(tmp_path / "table_nested_0001" / "tetra.stl", process=False).vertices)
    geom_r = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1]])  # quat 0.7 0 0 0.7: 90 deg about z
    body_r = np.diag([1, -1, -1])  # quat 0 2 0 0: 180 deg about x
    frame_r = np.array([[0, 0, 1], [1, 0, 0], [0, 1, 0]])  # quat 0.5 0.5 0.5 0.5: x -> y -> z
    expected = raw * [2, 3, 4]
    expected = expected @ geom_r.T + [1, 0, 0]
    expected = expected @ body_r.T + [0, 0, 10]
    expected = expected @ frame_r.T + [5, 0, 0]
    ((name, mesh),) = obj.parts
    assert name == "tetra"
    np.testing.assert_allclose(mesh.vertices, expected, rtol=0, atol=1e-9)
    # the file's vertex (1, 2, 3): (2, 6, 12) -> (-5, 2, 12) -> (-5, -2, -2) -> (3, -5, -2)
    assert np.abs(mesh.vertices - [3, -5, -2]).max(axis=1).min() < 1e-9


def test_fixture_parts_are_assembled_in_metres(tmp_path: Path):
    build(tmp_path)
    table = load(tmp_path / "objects" / "table_fixture_0001.xml")
    assert table.names == ["leg1", "leg2", "top"]
    bounds = {name: mesh.bounds for name, mesh in table.parts}
    np.testing.assert_allclose(bounds["leg1"], [[-0.27, -0.17, 0.0], [-0.23, -0.13, 0.4]], atol=1e-9)
    np.testing.assert_allclose(bounds["leg2"], [[0.23, 0.13, 0.0], [0.27, 0.17, 0.4]], atol=1e-9)
    np.testing.assert_allclose(bounds["top"], [[-0.3, -0.2, 0.4], [0.3, 0.2, 0.44]], atol=1e-9)
    assert (table.up, table.metres_per_unit, table.macro_category) == ("z", 1.0, "furniture")
    assert (table.category, table.product, table.order, table.changes) == ("table", "fixture", None, [])
    assert (table.license, table.attribution) == ("MIT", ATTRIBUTION)
    folder = tmp_path / "objects" / "table_fixture_0001"
    assert table.files == [
        str(tmp_path / "objects" / "table_fixture_0001.xml"),
        *(str(folder / f) for f in ("leg1.stl", "leg2.stl", "top.stl")),
    ]

    chair = load(tmp_path / "objects" / "swivel_chair_0002.xml")
    assert chair.names == ["foot+column", "seat"] and (chair.category, chair.product) == ("chair", None)
    base, seat = chair.meshes
    assert len(base.faces) == 24  # the union of two boxes
    np.testing.assert_allclose(base.bounds, [[-0.15, -0.25, 0.0], [0.35, 0.25, 0.45]], atol=1e-9)
    np.testing.assert_allclose(seat.bounds, [[-0.125, -0.225, 0.45], [0.325, 0.225, 0.5]], atol=1e-9)


def test_fixture_ingests_with_product_and_scale(tmp_path: Path):
    build(tmp_path / "in")
    report, stored = ingest_source(ADAPTER_NAME, tmp_path / "in", tmp_path / "store", workers=1)
    assert report.rejected == [] and sorted(stored) == ["swivel_chair_0002", "table_fixture_0001"]
    table, _ = stored["table_fixture_0001"]
    chair, _ = stored["swivel_chair_0002"]
    assert (table.category, table.product, table.original_up, table.license) == ("table", "fixture", "z", "MIT")
    assert table.scale_m == pytest.approx(0.6, rel=1e-9)
    assert (chair.category, chair.product, chair.scale_m) == ("chair", None, pytest.approx(0.5, rel=1e-9))


# ----------------------------------------------------------------------------- names
@pytest.mark.parametrize(
    ("name", "category", "product"),
    [
        ("table_lack_0825", "table", "lack"),
        ("chair_agam_0005", "chair", "agam"),
        ("bookcase_besta_0165", "shelf", "besta"),
        ("table_billsta_round_0189", "table", "billsta"),
        ("tvunit_lack_0829", "tvunit", "lack"),
        ("bed_dalselv_0270", "bed", "dalselv"),
        ("bench_bjoderna_0208", "bench", "bjoderna"),
        ("box_ivar_0666", "box", "ivar"),
        ("cabinet_akurum_0011", "cabinet", "akurum"),
        ("desk_mikael_1064", "desk", "mikael"),
        ("shelf_ivar_0678", "shelf", "ivar"),
        ("swivel_chair_0700", "chair", None),
        ("tvunit_0406", "tvunit", None),
        ("toy_table", "table", None),
        ("toy_table_flip", "table", None),
        ("three_blocks", UNKNOWN_CATEGORY, None),
    ],
)
def test_category_and_product_from_the_model_name(tmp_path: Path, name: str, category: str, product: str | None):
    (tmp_path / f"{name}.xml").write_text("<mujoco />")
    (ref,) = refs_of(tmp_path)
    assert (ref.object_id, ref.category, product_of(name)) == (name, category, product)


def test_discovery_accepts_objects_or_its_parent_and_selects_categories(tmp_path: Path):
    build(tmp_path)
    (tmp_path / "objects" / "incomplete" / "chair_x_0001").mkdir(parents=True)
    (tmp_path / "objects" / "incomplete" / "chair_x_0001" / "chair_x_0001.xml").write_text("<mujoco />")
    ids = ["swivel_chair_0002", "table_fixture_0001"]
    assert [r.object_id for r in refs_of(tmp_path)] == ids
    assert [r.object_id for r in refs_of(tmp_path / "objects")] == ids
    assert [r.object_id for r in refs_of(tmp_path, categories=["chair"])] == ["swivel_chair_0002"]
    with pytest.raises(ValidationError):
        ADAPTER.options({"categories": ["lamp"]})
    with pytest.raises(ValidationError, match="units"):
        ADAPTER.options({"units": "mm"})


def test_roots_without_models_are_errors_naming_them(tmp_path: Path):
    (tmp_path / "objects" / "table_lack_0825").mkdir(parents=True)
    with pytest.raises(AdapterError, match=f"{tmp_path}: no objects found for adapter 'ikea_furniture_env'"):
        refs_of(tmp_path)
    with pytest.raises(AdapterError, match="source folder not found"):
        refs_of(tmp_path / "nowhere")


# ----------------------------------------------------------------------------- rejections
def test_model_without_mesh_parts_is_rejected(tmp_path: Path):
    path = tmp_path / "table_blocks_0001.xml"
    path.write_text(
        '<mujoco><worldbody><body name="block"><geom size="1 1 1" type="box" /></body></worldbody></mujoco>'
    )
    with pytest.raises(AdapterError, match=f"^{path}: no mesh parts"):
        load(path)


def test_missing_mesh_file_is_rejected_naming_it(tmp_path: Path):
    path = write_table(tmp_path)
    top = tmp_path / "table_fixture_0001" / "top.stl"
    top.unlink()
    with pytest.raises(AdapterError, match=f"^{path}: mesh file missing: {top}$"):
        load(path)


def test_unreadable_mesh_file_is_rejected_naming_both_files(tmp_path: Path):
    path = write_table(tmp_path)
    top = tmp_path / "table_fixture_0001" / "top.stl"
    top.write_bytes(b"\x00 not a mesh")
    with pytest.raises(AdapterError, match=f"^{path}: mesh 'part2': {top}: "):
        load(path)


def test_malformed_xml_is_rejected_with_its_line(tmp_path: Path):
    path = tmp_path / "table_broken_0001.xml"
    path.write_text("<mujoco>\n  <worldbody>\n    <body>\n  </worldbody>\n</mujoco>\n")
    with pytest.raises(AdapterError, match=f"^{path}:4: malformed XML \\(mismatched tag"):
        load(path)


def test_unknown_mesh_is_rejected_with_its_line(tmp_path: Path):
    path = edited_table(tmp_path, 'mesh="part1"', 'mesh="part9"')
    line = next(i for i, text in enumerate(path.read_text().splitlines(), 1) if 'mesh="part9"' in text)
    with pytest.raises(
        AdapterError, match=f"^{path}:{line}: geom '1_part1_mesh' of body '1_part1' names mesh 'part9', not in <asset>"
    ):
        load(path)


def test_exploded_layout_is_rejected_naming_the_part_apart(tmp_path: Path):
    path = edited_table(tmp_path, 'pos="0.25 0.15 0.4"', 'pos="0.25 0.15 -0.6"')
    with pytest.raises(AdapterError, match=f"^{path}: not assembled") as err:
        load(path)
    assert "part 'leg2' (index 1, body '1_part1') farther than 0.0" in str(err.value)
    assert "leg1" not in str(err.value)


@pytest.mark.parametrize(
    ("old", "new", "problem"),
    [
        ('quat="1 0 0 0"', 'euler="0 0 1.57"', "sets 'euler'; only pos and quat"),
        ('quat="1 0 0 0"', 'quat="0 0 0 0"', "quat '0 0 0 0' is zero"),
        ('pos="0 0 0.42"', 'pos="0 0.42"', "pos='0 0.42' is not 3 finite numbers"),
        ('scale="0.001 0.001 0.001"', 'scale="0.001 -0.001 0.001"', "scale '0.001 -0.001 0.001' is not positive"),
        ("<worldbody>", '<worldbody><include file="more.xml" />', "<include> (an included file) is not supported"),
        ('<geom mesh="part2"', '<geom class="wood" mesh="part2"', "<geom> (a default class) is not supported"),
    ],
)
def test_unsupported_or_invalid_attributes_are_rejected_with_their_line(
    tmp_path: Path, old: str, new: str, problem: str
):
    path = edited_table(tmp_path, old, new)
    line = next(i for i, text in enumerate(path.read_text().splitlines(), 1) if new in text)
    with pytest.raises(AdapterError, match=f"^{path}:{line}: ") as err:
        load(path)
    assert problem in str(err.value)


def test_unknown_name_prefix_is_rejected(tmp_path: Path):
    write_model(
        tmp_path,
        "lamp_fixture_0001",
        TABLE_XML.replace("table_fixture_0001/", "lamp_fixture_0001/"),
        {f: trimesh.creation.box() for f in ("leg1.stl", "leg2.stl", "top.stl")},
    )
    path = tmp_path / "lamp_fixture_0001.xml"
    assert refs_of(tmp_path)[0].category == UNKNOWN_CATEGORY
    with pytest.raises(AdapterError, match=f"^{path}: the model name 'lamp_fixture_0001' starts with no known"):
        load(path)


def test_shared_mesh_gives_parts_of_one_name(tmp_path: Path):
    path = edited_table(tmp_path, 'mesh="part1"', 'mesh="part0"')
    assert load(path).names == ["leg1", "leg1", "top"]


# ----------------------------------------------------------------------------- real data
real_data = pytest.mark.shared_data


def require_real() -> Path:
    if not (REAL / "objects").is_dir():
        pytest.skip(f"IKEA Furniture Assembly Environment models absent: {REAL / 'objects'} does not exist")
    return REAL


@pytest.fixture(scope="module")
def real_ingest(tmp_path_factory):
    """Every real model ingested once (one worker): (report, {id: (record, meshes)})."""
    root = require_real()
    return ingest_source(ADAPTER_NAME, root, tmp_path_factory.mktemp("ikea_furniture_env") / "store", workers=1)


#: The adapter's own rejections of the shared snapshot: the test scenes without meshes, and
#: the model whose base.stl the public snapshot lacks.
REAL_ADAPTER_REJECTIONS = {
    "block": "block.xml: no mesh parts",
    "three_blocks": "three_blocks.xml: no mesh parts",
    "three_blocks_peg": "three_blocks_peg.xml: no mesh parts",
    "swivel_chair_0700": "swivel_chair_0700.xml: mesh file missing: ",
}
#: Models the adapter loads that validation rejects: parts overlapping by more than 1% of
#: the smaller volume (bench_bjursta_0210 has two legs in one place; table_klubbo_0743's side
#: frames, closed but no manifolds, share their corner posts and sink into the top; the others
#: have pegs and legs sunk into boards).
REAL_INTERPENETRATING = {
    "bench_bjursta_0210",
    "box_lekman_0858",
    "chair_agne_0007",
    "chair_balser_0115",
    "chair_bernhard_0146",
    "chair_ivar_0668",
    "desk_mikael_1064",
    "table_dockstra_0279",
    "table_hemnes_0541",
    "table_klubbo_0740",
    "table_klubbo_0743",
    "toy_table",
    "toy_table_flip",
}


@real_data
def test_real_models_are_discovered():
    root = require_real()
    refs = refs_of(root)
    assert len(refs) == 64
    assert [r.object_id for r in refs] == [r.object_id for r in refs_of(root / "objects")]
    assert all(r.path.parent == root / "objects" for r in refs)
    assert Counter(r.category for r in refs) == {
        "table": 19,
        "shelf": 16,
        "chair": 9,
        "cabinet": 6,
        "tvunit": 3,
        "desk": 3,
        "unknown": 3,
        "bench": 2,
        "box": 2,
        "bed": 1,
    }


@real_data
def test_real_models_load_except_the_four_without_meshes(real_ingest):
    report, _ = real_ingest
    adapter_rejections = {r.object_id: r.reason for r in report.rejected if r.reason.startswith("AdapterError: ")}
    assert sorted(adapter_rejections) == sorted(REAL_ADAPTER_REJECTIONS)
    for object_id, reason in adapter_rejections.items():
        assert f"{REAL / 'objects'}/{REAL_ADAPTER_REJECTIONS[object_id]}" in reason, reason
    assert adapter_rejections["swivel_chair_0700"].endswith(str(REAL / "objects/swivel_chair_0700/base.stl"))
    assert len(report.accepted) + len(report.rejected) - len(adapter_rejections) == 60


@real_data
def test_real_models_ingest(real_ingest):
    report, stored = real_ingest
    per_category = Counter(a.category for a in report.accepted)
    print("accepted per category:", dict(sorted(per_category.items())))
    validation = {r.object_id: r.reason for r in report.rejected if not r.reason.startswith("AdapterError: ")}
    assert set(validation) == REAL_INTERPENETRATING
    assert all(reason.startswith("interpenetration: ") for reason in validation.values())
    assert len(report.accepted) == 47 and len(stored) == 47
    assert per_category == {
        "shelf": 16,
        "table": 13,
        "cabinet": 6,
        "chair": 4,
        "tvunit": 3,
        "desk": 2,
        "bed": 1,
        "bench": 1,
        "box": 1,
    }
    assert all(
        record.product is not None
        for record, _ in stored.values()
        if record.id not in {"tvunit_0406", "toy_table", "toy_table_flip"}
    )


@real_data
@pytest.mark.parametrize(
    ("object_id", "category", "product", "names", "longest_m"),
    [
        ("table_lack_0825", "table", "lack", ["leg1", "leg2", "leg3", "leg4", "table"], 0.646),
        ("chair_agam_0005", "chair", "agam", "from the geometry", 0.590),  # its STL files are 0.stl ... 9.stl
        ("bookcase_besta_0165", "shelf", "besta", None, 0.811),
        ("tvunit_0406", "tvunit", None, None, 0.762),
    ],
)
def test_real_models_are_stored_with_their_product(real_ingest, object_id, category, product, names, longest_m):
    _, stored = real_ingest
    record, meshes = stored[object_id]
    assert (record.source, record.category, record.macro_category) == ("ikea_furniture_env", category, "furniture")
    assert (record.product, record.original_up, record.license, record.order) == (product, "z", "MIT", None)
    assert record.scale_m == pytest.approx(longest_m, abs=0.001)
    stored_names = [p.name for p in record.parts]
    if names == "from the geometry":
        assert len(set(stored_names)) == len(stored_names) and not any(n.isdigit() for n in stored_names)
    elif names is not None:
        assert stored_names == names
    assert len(meshes) == len(record.parts)
