"""FurnitureBench (Heo et al., RSS 2023) from its PyPI wheel ``furniture-bench==0.1``.

The wheel is read with :mod:`zipfile`; it is never installed or imported (its modules need
Isaac Gym, gym, numba, ...). What is read, and how (all found in the wheel's own code):

- ``furniture_bench/furniture/<name>.py``: one class per furniture whose ``__init__`` sets
  ``self.parts = [PartClass(furniture_conf["<key>"], index), ...]``, the candidate slots
  ``self.assembled_rel_poses[(i, j)] = [get_mat(pos, angles), ...]`` (identical parts share
  one list: ``self.assembled_rel_poses[(0, 2)] = self.assembled_rel_poses[(0, 1)]``) and the
  assembly sequence ``self.should_be_assembled = [(i, j), ...]``. These statements are parsed
  with :mod:`ast` and the pose expressions evaluated by a small evaluator that knows numbers,
  lists, ``+ - * / @``, ``np.pi`` and the wheel's ``get_mat`` / ``rot_mat``.
- ``furniture_bench/config.py``: ``config["furniture"][<furniture>][<key>]`` gives each part's
  ``name`` and ``asset_file`` (a URDF under ``furniture_bench/assets/``); the URDF's visual mesh
  is the part's OBJ (``scale`` applied).
- Poses: ``Furniture.is_assembled_idx`` tests ``inv(pose_i) @ pose_j`` against the slots, where
  the poses are the parts' mesh frames (FurnitureSim's rigid-body poses), so the assembled pose
  is ``pose_j = pose_i @ slot`` (4x4, right-multiplied). ``get_mat(pos, angles)`` is the
  translation ``pos`` in metres and the rotation ``Rz(z) @ Ry(y) @ Rx(x)`` (fixed axes x, y,
  z). Meshes are in metres too (URDF scale 1; the simulator works in metres).
- The base part (the one no pair attaches) is the object frame. FurnitureBench models every
  furniture with the base part's -y pointing up when the furniture stands (round_table: -z; see
  :data:`UPRIGHT_AXIS`); the object is turned upright (z up) and the rotation recorded.
- ``order``: the base, then the attached part of each ``should_be_assembled`` pair in turn.

Identical parts (four legs) take distinct slots of their shared list: the slot of the part's
``default_assembled_pose`` in config.py (where FurnitureSim puts it when it starts assembled)
when it has one, else the first free slot, by part index (:func:`assign_slots`). Slots are not
always interchangeable: the drawer's two containers differ and each has its own slot. Three
published slot translations are corrected (:data:`ERRATA`, each recorded in the changes): the
validation finds them interpenetrating, and the wheel itself shows the right value. A module
without poses of its own (``one_leg``: the square table with one leg) is no object.
"""

from __future__ import annotations

import ast
import math
import posixpath
import subprocess
import sys
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from xml.etree import ElementTree

import numpy as np
import trimesh
from pydantic import BaseModel, ConfigDict, Field
from scipy.spatial.transform import Rotation

from assemlm.assets.adapters.base import Adapter, AdapterError, ObjectRef, Part, RawObject
from assemlm.assets.meshio import MeshReadError, load_mesh
from assemlm.fileio import file_sha256
from assemlm.geometry.rotations import axis_angle_to_matrix

PACKAGE = "furniture-bench==0.1"
WHEEL_NAME = "furniture_bench-0.1-py3-none-any.whl"
#: sha256 of the PyPI wheel ``furniture_bench-0.1-py3-none-any.whl`` (25,638,083 bytes).
WHEEL_SHA256 = "22548e226db880dec3dc4993fbcc40b3bbd81357b2f725d53f2c689ff32df0fc"
FURNITURE_DIR = "furniture_bench/furniture"
CONFIG_MEMBER = "furniture_bench/config.py"
ASSETS_DIR = "furniture_bench/assets"
#: Modules of FURNITURE_DIR that are no furniture.
NOT_FURNITURE = {"__init__", "furniture", "utils"}
ATTRIBUTION = (
    "Heo, Lee, Lee, Lim: FurnitureBench: Reproducible Real-World Benchmark for Long-Horizon "
    "Complex Manipulation, RSS 2023 (furniture-bench 0.1, CLVR lab @ KAIST)"
)
#: The base part's axis pointing up when the furniture stands; others: DEFAULT_UP_AXIS.
#: Found by inspecting the assembled models: legs hang along +y below the top (square_table,
#: desk, chair, stool), the lamp's bulb and hood sit along -y above its base, the cabinet's top
#: and the drawer's top container are at -y; the round table's leg hangs along +z.
UPRIGHT_AXIS = {"round_table": (0.0, 0.0, -1.0)}
DEFAULT_UP_AXIS = (0.0, -1.0, 0.0)
#: First lines of a dist-info LICENSE file and their SPDX identifiers.
SPDX = {"MIT License": "MIT"}


class FetchError(AdapterError):
    """``pip download`` of the wheel failed (no network, no index, ...)."""


@dataclass(frozen=True)
class Erratum:
    """A published slot translation (metres) replaced by a corrected one, with the evidence."""

    furniture: str
    pair: tuple[int, int]
    slot: int
    published: tuple[float, float, float]
    corrected: tuple[float, float, float]
    reason: str


ERRATA = (
    Erratum(
        "cabinet",
        (0, 1),
        0,
        (-0.02275, -0.0375, 0.025),
        (-0.0275, -0.0375, 0.025),
        "the published x puts the left door 4.75 mm into the body (2.98% of the door's "
        "volume overlaps it); -0.0275 mirrors the right door's slot (the doors are mirror "
        "images)",
    ),
    *(
        Erratum(
            "chair",
            (0, 4),
            slot,
            (x, 0.0, 0.0795),
            (x, 0.0, 0.0815),
            "the published z overlaps the nut with the seat by 1.004% of its volume; 0.0815 is "
            "the nuts' default_assembled_pose in the wheel's config.py (FurnitureSim's "
            "assembled state)",
        )
        for slot, x in ((0, 0.035), (1, -0.035))
    ),
)


class FurnitureBenchOptions(BaseModel):
    """``furniture``: module names to ingest (default: every furniture in the wheel);
    ``download``: fetch the wheel into the source folder when it is missing; ``sha256``: the
    wheel's expected hash (``null``: not checked, for a locally built archive)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    furniture: list[str] | None = Field(default=None, min_length=1)
    download: bool = True
    sha256: str | None = Field(default=WHEEL_SHA256, pattern=r"^[0-9a-f]{64}$")


# ----------------------------------------------------------------------------- poses
def fb_rotation(angles: Any) -> np.ndarray:
    """The wheel's ``rot_mat(angles)``: ``Rz(z) @ Ry(y) @ Rx(x)`` for angles (x, y, z) in
    radians, i.e. rotations about the fixed axes x, then y, then z. Returns (3, 3)."""
    return Rotation.from_euler("xyz", np.asarray(angles, dtype=np.float64)).as_matrix()


def fb_get_mat(pos: Any, angles: Any) -> np.ndarray:
    """The wheel's ``get_mat(pos, angles)``: (4, 4) with translation ``pos`` and the rotation
    ``angles`` (x, y, z radians, see :func:`fb_rotation`) or a (3, 3)/(4, 4) matrix."""
    matrix = np.eye(4)
    angles = np.asarray(angles, dtype=np.float64)
    if angles.shape == (3,):
        matrix[:3, :3] = fb_rotation(angles)
    elif angles.shape in ((3, 3), (4, 4)):
        matrix[:3, :3] = angles[:3, :3]
    else:
        raise ValueError(f"get_mat angles of shape {angles.shape}")
    matrix[:3, 3] = np.asarray(pos, dtype=np.float64)
    return matrix


def fb_rot_mat(angles: Any, hom: bool = False) -> np.ndarray:
    """The wheel's ``rot_mat(angles, hom)``: (3, 3), or (4, 4) when ``hom``."""
    return fb_get_mat(np.zeros(3), angles) if hom else fb_rotation(angles)


class PoseEvaluator:
    """Evaluates the pose expressions of a FurnitureBench module without importing it."""

    CALLS = {
        "get_mat": fb_get_mat,
        "rot_mat": fb_rot_mat,
        "np.array": lambda value, dtype=None: np.asarray(value, dtype=np.float64),
    }
    BINARY = {ast.Add: np.add, ast.Sub: np.subtract, ast.Mult: np.multiply, ast.Div: np.divide, ast.MatMult: np.matmul}

    def __init__(self, member: str):
        self.member = member

    def error(self, node: ast.AST, what: str) -> AdapterError:
        return AdapterError(f"{self.member}:{getattr(node, 'lineno', '?')}: {what}: {ast.unparse(node)!r}")

    def __call__(self, node: ast.AST) -> Any:
        if isinstance(node, ast.Constant) and type(node.value) in (int, float):
            return float(node.value)
        if isinstance(node, (ast.List, ast.Tuple)):
            return np.array([self(e) for e in node.elts], dtype=np.float64)
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
            value = self(node.operand)
            return -value if isinstance(node.op, ast.USub) else value
        if isinstance(node, ast.BinOp) and type(node.op) in self.BINARY:
            return self.BINARY[type(node.op)](self(node.left), self(node.right))
        if isinstance(node, ast.Attribute) and node.attr == "pi" and _name(node.value) in ("np", "numpy"):
            return math.pi
        if isinstance(node, ast.Call) and _call_name(node.func) in self.CALLS:
            args = [self(a) for a in node.args]
            kwargs = {k.arg: _constant(k.value) for k in node.keywords}
            try:
                return self.CALLS[_call_name(node.func)](*args, **kwargs)
            except (TypeError, ValueError) as exc:
                raise self.error(node, f"bad arguments ({exc})") from None
        raise self.error(node, "cannot evaluate (numbers, lists, + - * / @, np.pi, get_mat, rot_mat only)")


def _name(node: ast.AST) -> str | None:
    return node.id if isinstance(node, ast.Name) else None


def _call_name(node: ast.AST) -> str | None:
    """``f`` for ``f(...)``, ``np.f`` for ``np.f(...)`` / ``numpy.f(...)``."""
    if isinstance(node, ast.Attribute) and _name(node.value) in ("np", "numpy"):
        return f"np.{node.attr}"
    return _name(node)


def _constant(node: ast.AST) -> Any:
    return node.value if isinstance(node, ast.Constant) else None


# ----------------------------------------------------------------------------- modules
@dataclass
class FurnitureSpec:
    """What one furniture module says. ``slots[g]`` is a list of (4, 4) candidate poses shared
    by every pair ``p`` with ``pair_slots[p] == g``; ``sequence`` is ``should_be_assembled``."""

    name: str
    member: str
    conf_key: str
    part_keys: list[str]
    slots: list[list[np.ndarray]]
    pair_slots: dict[tuple[int, int], int]
    sequence: list[tuple[int, int]]


def _self_attr(node: ast.AST) -> str | None:
    """``x`` for ``self.x``."""
    if isinstance(node, ast.Attribute) and _name(node.value) == "self":
        return node.attr
    return None


def _pair(node: ast.AST, member: str) -> tuple[int, int]:
    try:
        i, j = ast.literal_eval(node)
        return int(i), int(j)
    except (ValueError, TypeError, SyntaxError):
        raise AdapterError(f"{member}:{node.lineno}: not a part pair: {ast.unparse(node)!r}") from None


def _subscript_keys(node: ast.AST) -> list[str]:
    """``["a", "b"]`` for ``x["a"]["b"]``."""
    keys = []
    while isinstance(node, ast.Subscript):
        keys.append(_constant(node.slice))
        node = node.value
    return keys[::-1]


def _init_body(tree: ast.Module) -> list[ast.stmt] | None:
    for cls in (n for n in tree.body if isinstance(n, ast.ClassDef)):
        for fn in cls.body:
            if isinstance(fn, ast.FunctionDef) and fn.name == "__init__":
                return fn.body
    return None


def parse_furniture(source: str, name: str, member: str) -> FurnitureSpec | None:
    """The furniture a module defines, or ``None`` when it sets no ``assembled_rel_poses`` of
    its own (e.g. a subclass reusing another furniture). Raises :class:`AdapterError`."""
    try:
        tree = ast.parse(source, filename=member)
    except SyntaxError as exc:
        raise AdapterError(f"{member}: not valid Python ({exc})") from None
    body = _init_body(tree)
    if body is None:
        return None
    evaluate = PoseEvaluator(member)
    spec = FurnitureSpec(name, member, "", [], [], {}, [])
    for stmt in body:
        if not isinstance(stmt, ast.Assign) or len(stmt.targets) != 1:
            continue
        target, value = stmt.targets[0], stmt.value
        if _name(target) == "furniture_conf" and _subscript_keys(value)[:1] == ["furniture"]:
            spec.conf_key = _subscript_keys(value)[1]
        elif _self_attr(target) == "parts":
            spec.part_keys = _part_keys(value, member)
        elif _self_attr(target) == "assembled_rel_poses":  # a reset: `= {}`
            spec.slots, spec.pair_slots = [], {}
        elif isinstance(target, ast.Subscript) and _self_attr(target.value) == "assembled_rel_poses":
            pair = _pair(target.slice, member)
            if isinstance(value, ast.Subscript) and _self_attr(value.value) == "assembled_rel_poses":
                alias = _pair(value.slice, member)
                if alias not in spec.pair_slots:
                    raise AdapterError(f"{member}:{stmt.lineno}: slots of {alias} used before they are set")
                spec.pair_slots[pair] = spec.pair_slots[alias]
            else:
                if not isinstance(value, ast.List):
                    raise evaluate.error(value, "slots are not a list")
                spec.slots.append([evaluate(e) for e in value.elts])
                spec.pair_slots[pair] = len(spec.slots) - 1
        elif _self_attr(target) == "should_be_assembled":
            if not isinstance(value, ast.List):
                raise evaluate.error(value, "should_be_assembled is not a list")
            spec.sequence = [_pair(e, member) for e in value.elts]
    if not spec.pair_slots:
        return None
    if not spec.conf_key or not spec.part_keys or not spec.sequence:
        raise AdapterError(f"{member}: furniture_conf, self.parts or self.should_be_assembled not found")
    return spec


def _part_keys(node: ast.AST, member: str) -> list[str]:
    """Config keys of ``[PartClass(furniture_conf["key"], index), ...]``, by index."""
    if not isinstance(node, ast.List):
        raise AdapterError(f"{member}:{getattr(node, 'lineno', '?')}: self.parts is not a list")
    keys = []
    for position, call in enumerate(node.elts):
        ok = isinstance(call, ast.Call) and len(call.args) == 2
        key = _subscript_keys(call.args[0]) if ok else []
        if not ok or len(key) != 1 or _constant(call.args[1]) != position:
            raise AdapterError(
                f"{member}:{getattr(node, 'lineno', '?')}: part {position} is not "
                f"PartClass(furniture_conf['key'], {position})"
            )
        keys.append(key[0])
    return keys


# ----------------------------------------------------------------------------- config, URDF
def _dict_get(node: ast.AST, key: str) -> ast.AST | None:
    """The value node of ``key`` in a dict literal ``node`` (``None`` when absent)."""
    if isinstance(node, ast.Dict):
        for k, v in zip(node.keys, node.values):
            if k is not None and _constant(k) == key:
                return v
    return None


def _dict_entry(node: ast.AST, key: str, where: str) -> ast.AST:
    value = _dict_get(node, key)
    if value is None:
        raise AdapterError(f"{CONFIG_MEMBER}: no entry {where}[{key!r}]")
    return value


def parse_config(source: str) -> ast.AST:
    """The AST of the module-level ``config = {...}`` literal of the wheel's config.py."""
    for stmt in ast.parse(source, filename=CONFIG_MEMBER).body:
        target = (
            stmt.target
            if isinstance(stmt, ast.AnnAssign)
            else (stmt.targets[0] if isinstance(stmt, ast.Assign) and len(stmt.targets) == 1 else None)
        )
        if _name(target) == "config":
            return stmt.value
    raise AdapterError(f"{CONFIG_MEMBER}: no module-level `config = {{...}}`")


@dataclass(frozen=True)
class PartEntry:
    """One part's config.py entry: ``name``, ``asset_file`` (URDF, relative to the assets
    folder) and ``default_assembled_pose`` ((4, 4) in its anchor part's frame, or ``None``)."""

    name: str
    asset_file: str
    default_pose: np.ndarray | None


def part_entry(config: ast.AST, conf_key: str, part_key: str) -> PartEntry:
    """The entry ``config["furniture"][conf_key][part_key]``."""
    where = f"config['furniture'][{conf_key!r}]"
    furniture = _dict_entry(_dict_entry(config, "furniture", "config"), conf_key, "config['furniture']")
    entry = _dict_entry(furniture, part_key, where)
    where = f"{where}[{part_key!r}]"
    name, asset_file = (_constant(_dict_entry(entry, k, where)) for k in ("name", "asset_file"))
    if not isinstance(name, str) or not isinstance(asset_file, str):
        raise AdapterError(f"{CONFIG_MEMBER}: {where} name/asset_file are not strings")
    default = _dict_get(entry, "default_assembled_pose")
    return PartEntry(name, asset_file, None if default is None else PoseEvaluator(CONFIG_MEMBER)(default))


def urdf_mesh(urdf: bytes, member: str) -> tuple[str, np.ndarray]:
    """(mesh filename as written, (3,) scale) of a one-link URDF's single visual mesh."""
    try:
        root = ElementTree.fromstring(urdf)
    except ElementTree.ParseError as exc:
        raise AdapterError(f"{member}: not valid URDF XML ({exc})") from None
    visuals = root.findall("./link/visual")
    if len(visuals) != 1 or visuals[0].find("geometry/mesh") is None:
        raise AdapterError(f"{member}: expected one link with one visual mesh, found {len(visuals)} visuals")
    origin = visuals[0].find("origin")
    if origin is not None and any(float(v) for a in ("xyz", "rpy") for v in origin.get(a, "0 0 0").split()):
        raise AdapterError(f"{member}: a visual <origin> is not supported")
    mesh = visuals[0].find("geometry/mesh")
    scale = np.array([float(v) for v in mesh.get("scale", "1 1 1").split()])
    if scale.shape != (3,) or not (scale > 0).all():
        raise AdapterError(f"{member}: mesh scale {mesh.get('scale')!r} is not three positive numbers")
    return mesh.get("filename", ""), scale


def resolve_member(names: set[str], urdf_member: str, filename: str) -> str | None:
    """The wheel member a URDF's relative mesh ``filename`` names: relative to the URDF's
    folder, else (the wheel has URDFs one folder deeper than their ``../mesh`` paths assume)
    relative to each enclosing folder up to the assets folder; ``None`` when none exists."""
    folder = posixpath.dirname(urdf_member)
    while folder.startswith(ASSETS_DIR):
        candidate = posixpath.normpath(posixpath.join(folder, filename))
        if candidate in names:
            return candidate
        folder = posixpath.dirname(folder)
    return None


# ----------------------------------------------------------------------------- assembly
#: A part's ``default_assembled_pose`` (config.py) picks the slot whose translation is this
#: close (metres; FurnitureBench's own assembled test allows 5 to 10 mm).
SLOT_MATCH_TOL = 0.005


def assign_slots(spec: FurnitureSpec, defaults: dict[int, np.ndarray]) -> dict[int, tuple[int, str]]:
    """Slot index of each attached part, and why: the slot nearest the part's
    ``default_assembled_pose`` (``defaults``: (4, 4) by part index, in config.py for FurnitureSim's
    assembled state) when within :data:`SLOT_MATCH_TOL` and free; else the first free slot of its
    list, by part index. Identical parts sharing a list thus take distinct slots."""
    pairs = sorted(spec.sequence, key=lambda p: p[1])
    for pair in pairs:
        if pair not in spec.pair_slots:
            raise AdapterError(f"{spec.member}: pair {pair} of should_be_assembled has no assembled_rel_poses")
    taken: dict[int, set[int]] = {}
    chosen: dict[int, tuple[int, str]] = {}
    for i, j in pairs:
        group = spec.pair_slots[(i, j)]
        if j in defaults:
            gaps = [np.linalg.norm(s[:3, 3] - defaults[j][:3, 3]) for s in spec.slots[group]]
            slot = int(np.argmin(gaps))
            if gaps[slot] <= SLOT_MATCH_TOL and slot not in taken.setdefault(group, set()):
                taken[group].add(slot)
                chosen[j] = (slot, "the slot of its default_assembled_pose in config.py")
    for i, j in pairs:
        if j in chosen:
            continue
        group = spec.pair_slots[(i, j)]
        free = [k for k in range(len(spec.slots[group])) if k not in taken.setdefault(group, set())]
        if not free:
            raise AdapterError(f"{spec.member}: pair {(i, j)}: all {len(spec.slots[group])} slots taken")
        taken[group].add(free[0])
        chosen[j] = (free[0], "the first free slot")
    return chosen


def place_parts(
    spec: FurnitureSpec,
    defaults: dict[int, np.ndarray],
    names: list[str] | None = None,
    errata: tuple[Erratum, ...] | None = None,
) -> tuple[int, dict[int, np.ndarray], list[str]]:
    """(base part, (4, 4) pose of every part in the base's frame, changes naming the parts by
    ``names``, default their config keys). Each pair ``(i, j)`` of the sequence puts part ``j``
    at ``pose_i @ slot`` (slots from :func:`assign_slots`, corrected by ``errata``, default
    :data:`ERRATA`)."""
    names = names or spec.part_keys
    errata = ERRATA if errata is None else errata
    n = len(spec.part_keys)
    attached = [j for _, j in spec.sequence]
    bases = sorted(set(range(n)) - set(attached))
    if len(bases) != 1 or len(set(attached)) != len(attached) or not set(attached) <= set(range(n)):
        raise AdapterError(
            f"{spec.member}: should_be_assembled {spec.sequence} does not attach "
            f"every part but one exactly once to {n} parts"
        )
    slots = assign_slots(spec, defaults)
    poses = {bases[0]: np.eye(4)}
    changes = []
    for i, j in spec.sequence:
        if i not in poses:
            raise AdapterError(f"{spec.member}: pair {(i, j)}: part {i} is not placed before it")
        group = spec.pair_slots[(i, j)]
        slot, why = slots[j]
        poses[j] = poses[i] @ _corrected(spec, group, slot, errata, changes)
        if len(spec.slots[group]) > 1:
            changes.append(f"part {names[j]!r}: slot {slot} of the {len(spec.slots[group])} of pair {(i, j)}, {why}")
    return bases[0], poses, changes


def _corrected(
    spec: FurnitureSpec, group: int, slot: int, errata: tuple[Erratum, ...], changes: list[str]
) -> np.ndarray:
    pose = spec.slots[group][slot].copy()
    for e in errata:
        if (
            e.furniture == spec.name
            and e.slot == slot
            and spec.pair_slots.get(e.pair) == group
            and np.allclose(pose[:3, 3], e.published, rtol=0, atol=1e-9)
        ):
            pose[:3, 3] = e.corrected
            changes.append(
                f"slot {slot} of pair {e.pair}: translation {list(e.published)} m corrected "
                f"to {list(e.corrected)} m: {e.reason}"
            )
    return pose


def upright_rotation(up_axis: tuple[float, float, float]) -> np.ndarray:
    """(3, 3) rotation taking the unit axis ``up_axis`` (±x, ±y or ±z) to +z."""
    up = np.asarray(up_axis, dtype=np.float64)
    z = np.array([0.0, 0.0, 1.0])
    if np.allclose(up, z):
        return np.eye(3)
    if np.allclose(up, -z):
        return axis_angle_to_matrix(np.array([1.0, 0.0, 0.0]), math.pi)
    axis = np.cross(up, z)
    return axis_angle_to_matrix(axis, math.acos(float(np.clip(up @ z, -1, 1))))


def wheel_license(zf: zipfile.ZipFile) -> str:
    """The license the wheel declares: METADATA's ``License:`` field, else the SPDX id of its
    dist-info LICENSE file's first line (or that line)."""
    names = zf.namelist()
    metadata = next((n for n in names if n.endswith(".dist-info/METADATA")), None)
    if metadata:
        for line in zf.read(metadata).decode("utf-8", "replace").splitlines():
            if not line.strip():
                break
            if line.startswith("License:") and line.split(":", 1)[1].strip() not in ("", "UNKNOWN"):
                return line.split(":", 1)[1].strip()
    for name in names:
        if posixpath.basename(name).startswith("LICENSE") and ".dist-info/" in name:
            lines = zf.read(name).decode("utf-8", "replace").splitlines()
            first = next((line.strip() for line in lines if line.strip()), "")
            return SPDX.get(first, first)
    raise AdapterError(f"{zf.filename}: the wheel declares no license (METADATA, dist-info LICENSE)")


# ----------------------------------------------------------------------------- adapter
class FurnitureBenchAdapter(Adapter):
    name = "furniture_bench"
    Options = FurnitureBenchOptions

    def fetch(self, root: Path, options: FurnitureBenchOptions) -> list[Path]:
        """``pip download furniture-bench==0.1 --no-deps`` into ``root``, then the sha256 check
        (a wheel failing it is deleted)."""
        root = Path(root)
        root.mkdir(parents=True, exist_ok=True)
        cmd = [
            sys.executable,
            "-m",
            "pip",
            "download",
            PACKAGE,
            "--no-deps",
            "--only-binary=:all:",
            "--disable-pip-version-check",
            "-d",
            str(root),
        ]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        wheel = root / WHEEL_NAME
        if proc.returncode != 0 or not wheel.is_file():
            tail = (proc.stderr or proc.stdout).strip().splitlines()[-3:]
            raise FetchError(f"{wheel}: `{' '.join(cmd[1:])}` failed ({proc.returncode}): {' | '.join(tail)}")
        try:
            self.check_wheel(wheel, options)
        except AdapterError:
            wheel.unlink()
            raise
        return [wheel]

    @staticmethod
    def check_wheel(wheel: Path, options: FurnitureBenchOptions) -> None:
        if options.sha256 is not None and (got := file_sha256(wheel)) != options.sha256:
            raise AdapterError(f"{wheel}: sha256 {got} is not the pinned {options.sha256}")

    def wheel(self, root: Path, options: FurnitureBenchOptions) -> Path:
        """The verified wheel under ``root``, fetched first when missing and allowed."""
        wheel = Path(root) / WHEEL_NAME
        if not wheel.is_file():
            if not options.download:
                raise AdapterError(
                    f"{wheel}: missing; fetch it with `{sys.executable} -m pip download {PACKAGE} "
                    f"--no-deps -d {root}` or set the source option download: true"
                )
            self.fetch(Path(root), options)
        self.check_wheel(wheel, options)
        return wheel

    def discover(self, root: Path, options: FurnitureBenchOptions, seed: int) -> list[ObjectRef]:
        wheel = self.wheel(root, options)
        with _open(wheel) as zf:
            specs = {s.name: s for s in iter_furniture(zf)}
        wanted = options.furniture if options.furniture is not None else sorted(specs)
        unknown = sorted(set(wanted) - set(specs))
        if unknown:
            raise AdapterError(f"{wheel}: no furniture {unknown}; the wheel has {sorted(specs)}")
        return [ObjectRef(n, n, wheel / specs[n].member, n) for n in wanted]

    def load(self, ref: ObjectRef, options: FurnitureBenchOptions) -> RawObject:
        wheel = root_of(ref.path)
        with _open(wheel) as zf:
            spec = next((s for s in iter_furniture(zf) if s.name == ref.key), None)
            if spec is None:
                raise AdapterError(f"{wheel}: no furniture {ref.key!r}")
            config = parse_config(zf.read(CONFIG_MEMBER).decode())
            entries = [part_entry(config, spec.conf_key, key) for key in spec.part_keys]
            defaults = {i: e.default_pose for i, e in enumerate(entries) if e.default_pose is not None}
            base, poses, changes = place_parts(spec, defaults, [e.name for e in entries])
            up_axis = UPRIGHT_AXIS.get(spec.name, DEFAULT_UP_AXIS)
            upright = np.eye(4)
            upright[:3, :3] = upright_rotation(up_axis)
            parts: list[Part] = []
            files = [spec.member, CONFIG_MEMBER]
            with tempfile.TemporaryDirectory(prefix="furniture_bench_") as tmp:
                for index, entry in enumerate(entries):
                    mesh, used, notes = read_part_mesh(zf, entry, Path(tmp) / f"part_{index}")
                    mesh.apply_transform(upright @ poses[index])
                    parts.append((entry.name, mesh))
                    files += used
                    changes += [f"part {entry.name!r}: {note}" for note in notes]
            license_ = wheel_license(zf)
        changes.append(
            f"turned upright: axis {list(up_axis)} of the base part {entries[base].name!r} "
            f"points up (rotation {np.round(upright[:3, :3], 6).tolist()})"
        )
        return RawObject(
            object_id=ref.object_id,
            category=spec.name,
            macro_category="furniture",
            parts=parts,
            up="z",
            metres_per_unit=1.0,
            license=license_,
            attribution=ATTRIBUTION,
            files=[f"{wheel}!{f}" for f in files],
            order=[base, *(j for _, j in spec.sequence)],
            changes=changes,
        )


def root_of(member_path: Path) -> Path:
    """The wheel path of ``<wheel>/<member>``."""
    for parent in member_path.parents:
        if parent.suffix == ".whl":
            return parent
    raise AdapterError(f"{member_path}: not a path inside a wheel")


def _open(wheel: Path) -> zipfile.ZipFile:
    try:
        return zipfile.ZipFile(wheel)
    except (zipfile.BadZipFile, OSError) as exc:
        raise AdapterError(f"{wheel}: not a readable wheel ({exc})") from None


def iter_furniture(zf: zipfile.ZipFile) -> list[FurnitureSpec]:
    """Every furniture module of the wheel (sorted by name) that defines its own poses."""
    specs = []
    for member in sorted(zf.namelist()):
        folder, file = posixpath.split(member)
        name = file.removesuffix(".py")
        if folder != FURNITURE_DIR or not file.endswith(".py") or name in NOT_FURNITURE:
            continue
        spec = parse_furniture(zf.read(member).decode(), name, member)
        if spec is not None:
            specs.append(spec)
    return specs


def read_part_mesh(
    zf: zipfile.ZipFile, entry: PartEntry, scratch: Path
) -> tuple[trimesh.Trimesh, list[str], list[str]]:
    """(mesh in metres in the part's own frame, wheel members read, notes) of one part; the
    mesh file is extracted to ``scratch`` + its suffix for :func:`load_mesh`."""
    urdf_member = posixpath.join(ASSETS_DIR, entry.asset_file)
    names = set(zf.namelist())
    if urdf_member not in names:
        raise AdapterError(f"{zf.filename}: {CONFIG_MEMBER} names {entry.asset_file!r}, missing from the wheel")
    filename, scale = urdf_mesh(zf.read(urdf_member), urdf_member)
    mesh_member = resolve_member(names, urdf_member, filename)
    if mesh_member is None:
        raise AdapterError(f"{zf.filename}: {urdf_member} names mesh {filename!r}, missing from the wheel")
    notes = []
    if mesh_member != posixpath.normpath(posixpath.join(posixpath.dirname(urdf_member), filename)):
        notes.append(f"{urdf_member} names {filename!r}, missing relative to the URDF; read {mesh_member}")
    path = scratch.with_suffix(posixpath.splitext(mesh_member)[1])
    path.write_bytes(zf.read(mesh_member))
    try:
        mesh = load_mesh(path)
    except MeshReadError as exc:
        raise AdapterError(f"{zf.filename}!{mesh_member}: {exc}") from None
    if not np.allclose(scale, 1.0):
        mesh.apply_transform(np.diag([*scale, 1.0]))
        notes.append(f"URDF mesh scale {scale.tolist()} applied")
    return mesh, [urdf_member, mesh_member], notes


ADAPTER = FurnitureBenchAdapter()
