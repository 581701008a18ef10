"""Broken meshes and archives: every kind of broken object the ``folder`` adapter can meet,
and good objects (every format and container, the safely repairable ones) to ingest beside
them.

Each ``Broken`` builder writes one object under a source root; its rejection must contain
``phrase`` and name ``named`` (the reason or the report's ``file``).
"""

from __future__ import annotations

import io
import tarfile
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from tests.assets.fixtures_folder import tower, write_mesh, write_parts, zip_folder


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
