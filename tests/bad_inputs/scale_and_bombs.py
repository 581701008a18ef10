"""Broken inputs of scale and size: parts that are no solid, objects of implausible size or
mixed scales, decompression bombs and an oversized mesh file.

Each builder ``<kind>(root)`` writes ONE broken object named ``<kind>`` under a ``folder``
adapter source root (a folder ``root/<kind>/`` or an archive ``root/<kind>.<ext>``). ``CASES``
lists ``(name, builder, phrase, named)``: the rejection reason contains ``phrase``, and
``named`` (relative to the root) appears in the reason or is the rejection's file.
"""

from __future__ import annotations

import io
import tarfile
import zipfile
from pathlib import Path

import trimesh

from assemlm.assets.meshio import MAX_MESH_BYTES
from tests.assets.fixtures_folder import tower, write_mesh, write_parts

#: Zeros in each bomb's bad member: 64 MiB, about 64 KB deflated (ratio ~1000, limit 100).
BOMB_BYTES = 64 * 2**20
BLOCK = 2**20


class Zeros:
    """A readable stream of ``size`` zero bytes (never held in memory at once)."""

    def __init__(self, size: int) -> None:
        self.left = size

    def read(self, n: int = -1) -> bytes:
        n = self.left if n < 0 else min(n, self.left)
        self.left -= n
        return bytes(n)


def obj_text(mesh: trimesh.Trimesh) -> str:
    return mesh.export(file_type="obj")


def metres(folder: Path) -> None:
    (folder / "object.yaml").write_text("units: m\n")


def single_triangle_part(root: Path) -> None:
    folder = root / "single_triangle_part"
    write_mesh(folder / "a.obj", tower([(1.0, 1.0, 1.0)])[0])
    (folder / "b.obj").write_text("v 0 0 1\nv 1 0 1\nv 0 1 1\nf 1 2 3\n")  # lies on a's top


def flat_part(root: Path) -> None:
    folder = root / "flat_part"
    write_mesh(folder / "a.obj", tower([(1.0, 1.0, 1.0)])[0])
    grid = "".join(f"v {x} {y} 1\n" for y in (-0.5, 0, 0.5) for x in (-0.5, 0, 0.5))  # on a's top
    cells = [(1 + x + 3 * y, 2 + x + 3 * y, 5 + x + 3 * y, 4 + x + 3 * y) for y in (0, 1) for x in (0, 1)]
    faces = "".join(f"f {p} {q} {r}\nf {p} {r} {s}\n" for p, q, r, s in cells)  # 8 triangles
    (folder / "b.obj").write_text(grid + faces)


def implausible_size(root: Path) -> None:
    folder = root / "implausible_size"
    write_parts(folder, ["a.obj", "b.obj"], tower([(5e8, 5e8, 5e8), (5e8, 5e8, 5e8)]))  # 1e9 m tall
    metres(folder)


def mixed_scales(root: Path) -> None:
    folder = root / "mixed_scales"
    write_parts(folder, ["a.obj", "b.obj"], tower([(1.0, 1.0, 1.0), (1e9, 1e9, 1e9)]))  # 1 m on 1e9 m
    metres(folder)


def zip_of_zeros(archive: Path, members: dict[str, bytes | int], level: int = 6) -> Path:
    """A zip whose members hold the given bytes or, for an int, that many zero bytes (streamed
    in 1 MiB blocks, deflated at ``level``)."""
    with zipfile.ZipFile(archive, "w", zipfile.ZIP_DEFLATED, compresslevel=level) as zf:
        for name, data in members.items():
            with zf.open(name, "w") as out:
                source = Zeros(data) if isinstance(data, int) else io.BytesIO(data)
                while block := source.read(BLOCK):
                    out.write(block)
    return archive


def tar_gz_of_zeros(archive: Path, members: dict[str, bytes | int], level: int = 9) -> Path:
    """A gzipped tar whose members hold the given bytes or, for an int, that many zero bytes."""
    with tarfile.open(archive, "w:gz", compresslevel=level) as tf:
        for name, data in members.items():
            info = tarfile.TarInfo(name)
            info.size = data if isinstance(data, int) else len(data)
            tf.addfile(info, Zeros(data) if isinstance(data, int) else io.BytesIO(data))
    return archive


def bomb_members(name: str) -> dict[str, bytes | int]:
    """A good part ``a.obj`` and ``b.obj`` of ``BOMB_BYTES`` zeros in the folder ``name``."""
    return {f"{name}/a.obj": obj_text(tower([(1.0, 1.0, 1.0)])[0]).encode(), f"{name}/b.obj": BOMB_BYTES}


def zip_bomb(root: Path) -> None:
    zip_of_zeros(root / "zip_bomb.zip", bomb_members("zip_bomb"))


def tar_gz_bomb(root: Path) -> None:
    tar_gz_of_zeros(root / "tar_gz_bomb.tar.gz", bomb_members("tar_gz_bomb"))


def oversized_mesh_file(root: Path) -> None:
    folder = root / "oversized_mesh_file"
    write_mesh(folder / "a.obj", tower([(1.0, 1.0, 1.0)])[0])
    with open(folder / "b.obj", "wb") as f:
        f.truncate(MAX_MESH_BYTES + 1)  # sparse: nothing is written, and it is refused unread


CASES = [
    (
        "single_triangle_part",
        single_triangle_part,
        "part 'b' (index 1): a single triangle, not a solid part",
        "single_triangle_part",
    ),
    ("flat_part", flat_part, "part 'b' (index 1): flat (every vertex in one plane, no volume)", "flat_part"),
    ("implausible_size", implausible_size, "implausible size: the object is 1e+09 m across", "implausible_size"),
    (
        "mixed_scales",
        mixed_scales,
        "mixed scales: part 'b' (index 1) is 1e+09 m across, part 'a' (index 0) is 1 m across",
        "mixed_scales",
    ),
    ("zip_bomb", zip_bomb, "compression ratio", "zip_bomb.zip"),
    ("tar_gz_bomb", tar_gz_bomb, "compression ratio", "tar_gz_bomb.tar.gz"),
    ("oversized_mesh_file", oversized_mesh_file, "bytes for one part mesh", "oversized_mesh_file/b.obj"),
]
