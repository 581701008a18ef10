"""The broken-input corpus: every kind of broken input the ``folder`` adapter can meet, made
here, ingested in ONE run together with good objects.

Each broken object must be rejected with its specific reason, naming its input (the report's
``file``) and, where one file is at fault, that file in the reason; every good object beside
them must land in the store; safe repairs are recorded and the object accepted.
"""

from __future__ import annotations

import io
import tarfile
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import trimesh

from assemlm.assets.ingest import IngestReport, ingest
from assemlm.assets.store import iter_object_dirs, read_object
from assemlm.config import PROJECT_ROOT, load_params
from tests.assets.fixtures_folder import tower, write_mesh, write_parts, zip_folder

# validate.overlap_fraction takes the volume of an empty intersection (trimesh warns 0/0)
pytestmark = pytest.mark.filterwarnings("ignore:.*encountered in divide:RuntimeWarning")


def pair() -> list[trimesh.Trimesh]:
    """Two unit boxes, one on the other (a valid object)."""
    return tower([(1.0, 1.0, 1.0), (1.0, 1.0, 1.0)])


def obj_text(mesh: trimesh.Trimesh) -> str:
    return mesh.export(file_type="obj")


def with_bad_vertex(text: str, replacement: str) -> str:
    """OBJ text whose first vertex line is ``replacement``."""
    lines = text.splitlines()
    first = next(i for i, line in enumerate(lines) if line.startswith("v "))
    lines[first] = replacement
    return "\n".join(lines) + "\n"


def good_a_and(folder: Path, name: str, content: bytes | str) -> None:
    """A good part ``a.obj`` and the part file ``name`` with the given raw content."""
    write_mesh(folder / "a.obj", pair()[0])
    path = folder / name
    path.write_bytes(content.encode() if isinstance(content, str) else content)


def tar_with(archive: Path, members: list[tuple[tarfile.TarInfo, bytes | None]]) -> None:
    with tarfile.open(archive, "w") as tf:
        for info, data in members:
            info.size = len(data) if data is not None else 0
            tf.addfile(info, io.BytesIO(data) if data is not None else None)


def tar_file(name: str, data: bytes) -> tuple[tarfile.TarInfo, bytes]:
    return tarfile.TarInfo(name), data


# ----------------------------------------------------------------------------- broken kinds
@dataclass(frozen=True)
class Broken:
    """One broken input: ``build(root)`` writes it as object ``name`` under the source root;
    the rejection's reason must contain ``phrase``, and ``named`` (a path relative to the root)
    must appear in the reason or be the rejection's file."""

    name: str
    build: Callable[[Path], None]
    phrase: str
    named: str


def nan_vertices(root: Path) -> None:
    good_a_and(root / "nan_vertices", "b.obj", with_bad_vertex(obj_text(pair()[1]), "v nan 0 1"))


def inf_vertices(root: Path) -> None:
    good_a_and(root / "inf_vertices", "b.obj", with_bad_vertex(obj_text(pair()[1]), "v 0 inf 1"))


def empty_mesh_file(root: Path) -> None:
    good_a_and(root / "empty_mesh_file", "b.obj", b"")


def zero_area_part(root: Path) -> None:
    good_a_and(root / "zero_area_part", "b.obj", "v 0 0 1\nv 1 0 1\nv 2 0 1\nf 1 2 3\nf 3 2 1\n")


def single_part(root: Path) -> None:
    write_mesh(root / "single_part" / "only.obj", pair()[0])


def far_part(root: Path) -> None:
    a, b = pair()
    b.apply_translation((20.0, 0.0, -1.0))
    write_parts(root / "far_part", ["a.obj", "b.obj"], [a, b])


def interpenetrating(root: Path) -> None:
    a, b = pair()
    b.apply_translation((0.0, 0.0, -0.5))  # half of b inside a
    write_parts(root / "interpenetrating", ["a.obj", "b.obj"], [a, b])


def truncated_binary_ply(root: Path) -> None:
    data = pair()[1].export(file_type="ply")  # binary little endian
    good_a_and(root / "truncated_binary_ply", "b.ply", data[: len(data) // 2])


def truncated_binary_stl(root: Path) -> None:
    data = pair()[1].export(file_type="stl")
    good_a_and(root / "truncated_binary_stl", "b.stl", data[: len(data) // 2 + 7])


def garbage_obj(root: Path) -> None:
    good_a_and(root / "garbage_obj", "b.obj", np.random.default_rng(0).bytes(4096))


def unknown_extension(root: Path) -> None:
    good_a_and(root / "unknown_extension", "b.fbx", b"Kaydara FBX Binary  \x00")


def face_index_out_of_range_obj(root: Path) -> None:
    good_a_and(root / "face_index_out_of_range_obj", "b.obj", "v 0 0 1\nv 1 0 1\nv 0 1 1\nf 1 2 99\n")


def face_index_out_of_range_ply(root: Path) -> None:
    header = (
        "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
        "property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
    )
    good_a_and(root / "face_index_out_of_range_ply", "b.ply", header + "0 0 1\n1 0 1\n0 1 1\n3 0 1 99\n")


def non_utf8_obj(root: Path) -> None:
    data = obj_text(pair()[1]).encode().replace(b"v ", b"v \xff\xfe", 1)  # inside vertex data
    good_a_and(root / "non_utf8_obj", "b.obj", data)


def no_meshes(root: Path) -> None:
    (root / "no_meshes").mkdir()
    (root / "no_meshes" / "README.txt").write_text("the meshes were lost\n")


def yaml_unknown_key(root: Path) -> None:
    write_parts(root / "yaml_unknown_key", ["a.obj", "b.obj"], pair())
    (root / "yaml_unknown_key" / "object.yaml").write_text("category: stool\ncolour: red\n")


def yaml_wrong_type(root: Path) -> None:
    write_parts(root / "yaml_wrong_type", ["a.obj", "b.obj"], pair())
    (root / "yaml_wrong_type" / "object.yaml").write_text("macro_category: kitchen\n")


def yaml_not_yaml(root: Path) -> None:
    write_parts(root / "yaml_not_yaml", ["a.obj", "b.obj"], pair())
    (root / "yaml_not_yaml" / "object.yaml").write_text("category: [stool\n")


def yaml_not_utf8(root: Path) -> None:
    write_parts(root / "yaml_not_utf8", ["a.obj", "b.obj"], pair())
    (root / "yaml_not_utf8" / "object.yaml").write_bytes(b"attribution: \xe9cole\n")


def order_not_permutation(root: Path) -> None:
    write_parts(root / "order_not_permutation", ["a.obj", "b.obj"], pair())
    (root / "order_not_permutation" / "object.yaml").write_text("order: [0, 0]\n")


def part_names_count(root: Path) -> None:
    write_parts(root / "part_names_count", ["a.obj", "b.obj"], pair())
    (root / "part_names_count" / "object.yaml").write_text("part_names: [seat]\n")


def mixed_gltf_and_obj(root: Path) -> None:
    write_parts(root / "mixed_gltf_and_obj", ["a.glb", "b.obj"], pair())


def archive_dotdot(root: Path) -> None:
    with zipfile.ZipFile(root / "archive_dotdot.zip", "w") as zf:
        zf.writestr("archive_dotdot/a.obj", obj_text(pair()[0]))
        zf.writestr("../evil.obj", obj_text(pair()[1]))


def archive_absolute(root: Path) -> None:
    tar_with(
        root / "archive_absolute.tar",
        [
            tar_file("archive_absolute/a.obj", obj_text(pair()[0]).encode()),
            tar_file("/tmp/evil.obj", obj_text(pair()[1]).encode()),
        ],
    )


def archive_symlink_out(root: Path) -> None:
    link = tarfile.TarInfo("archive_symlink_out/b.obj")
    link.type, link.linkname = tarfile.SYMTYPE, "../../../../etc/passwd"
    tar_with(
        root / "archive_symlink_out.tar",
        [tar_file("archive_symlink_out/a.obj", obj_text(pair()[0]).encode()), (link, None)],
    )


def archive_corrupt(root: Path) -> None:
    (root / "archive_corrupt.zip").write_bytes(b"PK\x03\x04 this is not really a zip")


BROKEN = [
    Broken("nan_vertices", nan_vertices, "part 'b' (index 1): non-finite vertex coordinates", "nan_vertices"),
    Broken("inf_vertices", inf_vertices, "part 'b' (index 1): non-finite vertex coordinates", "inf_vertices"),
    Broken("empty_mesh_file", empty_mesh_file, "empty file (0 bytes)", "empty_mesh_file/b.obj"),
    Broken("zero_area_part", zero_area_part, "part 'b' (index 1): zero surface area", "zero_area_part"),
    Broken("single_part", single_part, "fewer than 2 parts (1)", "single_part"),
    Broken("far_part", far_part, "disconnected: part 'b' (index 1)", "far_part"),
    Broken(
        "interpenetrating",
        interpenetrating,
        "interpenetration: part 'a' (index 0) and part 'b' (index 1) overlap by 50.00%",
        "interpenetrating",
    ),
    Broken("truncated_binary_ply", truncated_binary_ply, "unreadable PLY file", "truncated_binary_ply/b.ply"),
    Broken("truncated_binary_stl", truncated_binary_stl, "b.stl: ", "truncated_binary_stl/b.stl"),
    Broken("garbage_obj", garbage_obj, "holds no triangle meshes", "garbage_obj/b.obj"),
    Broken("unknown_extension", unknown_extension, "unknown file in an object folder", "unknown_extension/b.fbx"),
    Broken(
        "face_index_out_of_range_obj",
        face_index_out_of_range_obj,
        "unreadable OBJ file (IndexError",
        "face_index_out_of_range_obj/b.obj",
    ),
    Broken(
        "face_index_out_of_range_ply",
        face_index_out_of_range_ply,
        "part 'b' (index 1): face indices out of range for 3 vertices",
        "face_index_out_of_range_ply",
    ),
    Broken("non_utf8_obj", non_utf8_obj, "unreadable OBJ file", "non_utf8_obj/b.obj"),
    Broken("no_meshes", no_meshes, "no part meshes in the folder", "no_meshes"),
    Broken("yaml_unknown_key", yaml_unknown_key, "key 'colour': unknown key", "yaml_unknown_key/object.yaml"),
    Broken(
        "yaml_wrong_type",
        yaml_wrong_type,
        "key 'macro_category': Input should be 'daily'",
        "yaml_wrong_type/object.yaml",
    ),
    Broken("yaml_not_yaml", yaml_not_yaml, "not valid YAML", "yaml_not_yaml/object.yaml"),
    Broken("yaml_not_utf8", yaml_not_utf8, "not valid YAML", "yaml_not_utf8/object.yaml"),
    Broken(
        "order_not_permutation",
        order_not_permutation,
        "key 'order': [0, 0] must name each of the 2 parts once",
        "order_not_permutation/object.yaml",
    ),
    Broken(
        "part_names_count",
        part_names_count,
        "key 'part_names': 1 names for 2 part files",
        "part_names_count/object.yaml",
    ),
    Broken("mixed_gltf_and_obj", mixed_gltf_and_obj, "glTF/GLB parts mixed with other formats", "mixed_gltf_and_obj"),
    Broken("archive_dotdot", archive_dotdot, "member '../evil.obj': path with '..'", "archive_dotdot.zip"),
    Broken("archive_absolute", archive_absolute, "member '/tmp/evil.obj': absolute path", "archive_absolute.tar"),
    Broken("archive_symlink_out", archive_symlink_out, "points outside the archive folder", "archive_symlink_out.tar"),
    Broken("archive_corrupt", archive_corrupt, "unreadable .zip archive", "archive_corrupt.zip"),
]


# ----------------------------------------------------------------------------- good objects
def good_inputs(root: Path) -> None:
    """Good objects in every format and container, plus the repairable ones."""
    write_parts(root / "good_obj", ["a.obj", "b.obj"], pair())
    write_parts(root / "good_stl_off", ["a.stl", "b.off"], pair())
    write_parts(root / "good_ply", ["a.ply", "b.ply"], pair())
    write_parts(root / "good_glb", ["a.glb", "b.glb"], tower([(1, 1, 1), (1, 1, 1)], up="y"))
    staging = root.parent / "staging"
    write_parts(staging, ["a.obj", "b.obj"], pair())
    zip_folder(staging, root / "good_zip.zip", "good_zip")
    with tarfile.open(root / "good_tar.tar.gz", "w:gz") as tf:
        for part in ("a.obj", "b.obj"):
            tf.add(staging / part, arcname=f"good_tar/{part}")
    # tolerated: a Latin-1 comment line (the geometry is intact)
    good_a_and(root / "latin1_comment", "b.obj", b"# caf\xe9\n" + obj_text(pair()[1]).encode())
    # safe repairs: every face with its own vertices (duplicates), one degenerate face
    b = pair()[1]
    vertices = b.vertices[b.faces].reshape(-1, 3)
    faces = np.vstack([np.arange(len(vertices)).reshape(-1, 3), [[0, 0, 1]]])
    repaired = trimesh.Trimesh(vertices, faces, process=False)
    good_a_and(root / "repairable", "b.ply", repaired.export(file_type="ply"))


GOOD = ["good_glb", "good_obj", "good_ply", "good_stl_off", "good_tar", "good_zip", "latin1_comment", "repairable"]


@pytest.fixture(scope="module")
def corpus(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, IngestReport]:
    """(source root, store, report) of one ingestion of the whole corpus."""
    base = tmp_path_factory.mktemp("corpus")
    root = base / "input"
    root.mkdir()
    good_inputs(root)
    for case in BROKEN:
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


# ----------------------------------------------------------------------------- tests
def test_corpus_has_at_least_15_kinds() -> None:
    assert len(BROKEN) >= 15 and len({c.name for c in BROKEN}) == len(BROKEN)


@pytest.mark.parametrize("case", BROKEN, ids=lambda c: c.name)
def test_broken_input_rejected_with_reason_and_file(corpus, case: Broken) -> None:
    root, _, report = corpus
    row = rejection(report, case.name)
    assert case.phrase in row.reason, row.reason
    named = str(root / case.named)
    assert named in row.reason or row.file == named, (row.file, row.reason)
    assert row.source == "corpus" and row.file.startswith(str(root))


def test_good_objects_land_beside_the_broken_ones(corpus) -> None:
    root, store, report = corpus
    assert sorted(a.id for a in report.accepted) == GOOD
    assert sorted(r.object_id for r in report.rejected) == sorted(c.name for c in BROKEN)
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


def test_report_files_list_every_rejection(corpus) -> None:
    _, store, report = corpus
    text = (store / "report.md").read_text()
    for case in BROKEN:
        assert f"| corpus | {case.name} |" in text
    assert report.summary()["objects_rejected"] == len(BROKEN)


def test_safe_repairs_recorded_and_object_accepted(corpus) -> None:
    _, store, report = corpus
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
