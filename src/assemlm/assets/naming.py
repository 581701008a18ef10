"""Descriptive part names from geometry, for parts whose source names say nothing.

Some sources name parts by file stem (IKEA-Manuals-at-Work: ``00``, ``01``, ...), so the
instructions would read "Place the 00 to the right of the 02.". :func:`descriptive_names`
names such parts from their shape and position, once the meshes are in the canonical frame
(DESIGN 3.1: z up, longest side of the assembled object's box 1, lowest point at z = 0;
front is -y, left is -x, as in :mod:`assemlm.bench.instructions`).

Rules
-----
**Meaningful names.** A name is meaningful when one of its words (split at non-letters,
camelCase humps and letter/digit boundaries) has at least three letters, is not a generic
stem (:data:`GENERIC_STEMS`: ``part``, ``mesh``, ``piece``, ``obj``, ``object``,
``geometry``, ``component``, ...) and is not inside a hex or uuid run (8 or more hex
characters, a digit among them). When every name is meaningful all are kept; otherwise the
meaningful ones are kept and the others are named from their geometry.

**Shape word.** From area-weighted surface samples, in units of the object's longest side:
the part's box is its axis-aligned box, or its principal-axes box where that is at least
10 % smaller; its extents are a >= b >= c.

- ``frame``: seen along its thinnest axis the part covers under half of its box (a side
  frame of legs and rails, a ring);
- ``board``: long and thin (a >= 3 b and c <= b / 4);
- ``plate`` when small (a < 0.15), else ``panel``: thin only;
- ``leg``: long, its long axis within 30 degrees of vertical, reaching the ground
  (min z < 0.05); else ``pin`` when small, else ``bar``: long only;
- ``block``: anything else.

A word that is a word of a kept name is replaced by its synonym (:data:`SYNONYMS`).

**Unique names.** Parts sharing a word are split, recursively, along the axis that
separates them most clearly: their box centres fall in clusters whose gaps are wider than
half the members' median extent along that axis (and than 0.02); the axis whose clusters
have the widest smallest gap wins (ties: y, x, z). Each cluster gets the position modifier
the judge understands (:data:`AXIS_WORDS`: left/right, front/back, lower/upper, ...); an
axis is used once per name. Parts that no axis separates, and a word's whole group when one
name's words would lie within another's (an ambiguous mention), get ordinals ordered by
height, then y, then x (``bar_1``, ``bar_2``, spoken "bar 1"). Modifiers follow the word in
the order z, y, x: ``leg_front_left``, ``bar_upper_back``, ``panel_lower``.

Deterministic: the samples' seeds are fixed.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from statistics import median

import numpy as np
import trimesh

from assemlm.geometry.descriptors import principal_axes
from assemlm.geometry.sampling import sample_surface

GENERIC_STEMS = frozenset(
    {
        "part",
        "parts",
        "mesh",
        "meshes",
        "submesh",
        "piece",
        "pieces",
        "obj",
        "object",
        "objects",
        "geometry",
        "geom",
        "component",
        "components",
        "comp",
        "node",
        "group",
        "shape",
        "model",
        "item",
        "element",
        "solid",
        "instance",
        "polysurface",
        "brep",
        "asset",
        "untitled",
        "unnamed",
        "noname",
        "default",
        "copy",
        "export",
        "tmp",
        "temp",
        "new",
    }
)
SYNONYMS = {
    "leg": "post",
    "bar": "rail",
    "pin": "peg",
    "board": "plank",
    "panel": "sheet",
    "plate": "tab",
    "frame": "support",
    "block": "brick",
}
#: Position modifiers per axis (0 x, 1 y, 2 z) and number of clusters, in increasing
#: coordinate: left is -x, front is -y.
AXIS_WORDS: dict[int, dict[int, tuple[str, ...]]] = {
    0: {2: ("left", "right"), 3: ("left", "center", "right")},
    1: {2: ("front", "back"), 3: ("front", "middle", "back")},
    2: {
        2: ("lower", "upper"),
        3: ("lower", "middle", "upper"),
        4: ("bottom", "lower", "upper", "top"),
        5: ("bottom", "lower", "middle", "upper", "top"),
    },
}
SPLIT_PREFERENCE = (1, 0, 2)
MODIFIER_ORDER = (2, 1, 0)
ORDINAL = 3  # the key of an ordinal among a part's position words

SAMPLES = 4096
LONG_RATIO = 3.0
THIN_RATIO = 0.25
SMALL = 0.15
GROUND = 0.05
VERTICAL_COS = float(np.cos(np.radians(30.0)))
FRAME_COVER = 0.5
COVER_CELLS = 16
MIN_GAP = 0.02

_HEX_RUN = re.compile(r"(?=[0-9a-f]*\d)[0-9a-f]{8,}", re.I)
_WORDS = re.compile(r"[A-Z]?[a-z]+|[A-Z]+(?![a-z])")


# ----------------------------------------------------------------------------- meaningful
def name_words(name: str) -> list[str]:
    """The lower-case letter words of ``name`` outside hex/uuid runs: ``Object001`` ->
    ``["object"]``, ``legFrontLeft`` -> ``["leg", "front", "left"]``."""
    words = []
    for chunk in re.split(r"[^A-Za-z0-9]+", name):
        words += [w.lower() for w in _WORDS.findall(_HEX_RUN.sub(" ", chunk))]
    return words


def is_meaningful_name(name: str) -> bool:
    """True when ``name`` carries a word a person would say (see the module docstring)."""
    return any(len(w) >= 3 and w not in GENERIC_STEMS for w in name_words(name))


# ----------------------------------------------------------------------------- shape
@dataclass(frozen=True)
class PartShape:
    """One part in units of the object's longest side, z from the object's lowest point.

    ``extents`` (3,) a >= b >= c along the columns of ``axes`` (3, 3); ``lo``/``hi`` (3,)
    its axis-aligned box; ``cover`` in [0, 1] the share of its box it covers seen along its
    thinnest axis."""

    extents: np.ndarray
    axes: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    cover: float

    @property
    def centre(self) -> np.ndarray:
        return (self.lo + self.hi) / 2

    @property
    def size(self) -> np.ndarray:
        return self.hi - self.lo


def surface_points(mesh: trimesh.Trimesh, seed: int) -> np.ndarray:
    """(N, 3) area-weighted surface samples (degenerate faces get none); the vertices of a
    mesh without area."""
    if len(mesh.faces) and mesh.area > 0:
        return sample_surface(mesh, SAMPLES, seed=seed)
    return np.asarray(mesh.vertices, dtype=np.float64)


def _box(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(axes (3, 3) columns, extents (3,) descending): the axis-aligned box, or the
    principal-axes box where it is at least 10 % smaller."""
    candidates = []
    for axes in (np.eye(3), principal_axes(points)):
        ext = np.ptp(points @ axes, axis=0)
        order = np.argsort(-ext, kind="stable")
        candidates.append((axes[:, order], ext[order]))
    (aabb_axes, aabb_ext), (pca_axes, pca_ext) = candidates
    if np.prod(pca_ext + 1e-9) < 0.9 * np.prod(aabb_ext + 1e-9):
        return pca_axes, pca_ext
    return aabb_axes, aabb_ext


def _cover(points: np.ndarray, axes: np.ndarray, extents: np.ndarray) -> float:
    """Share of the cells of the box's two long sides (square cells, a / COVER_CELLS wide)
    that hold a point."""
    uv = points @ axes[:, :2]
    uv = uv - uv.min(axis=0)
    cell = max(float(extents[0]) / COVER_CELLS, 1e-12)
    shape = (COVER_CELLS, max(1, int(np.ceil(extents[1] / cell - 1e-9))))
    idx = np.minimum((uv / cell).astype(int), np.array(shape) - 1)
    return np.unique(idx[:, 0] * shape[1] + idx[:, 1]).size / (shape[0] * shape[1])


def part_shapes(meshes: list[trimesh.Trimesh]) -> list[PartShape]:
    """The :class:`PartShape` of every assembled part, in units of the object's longest side."""
    clouds = [surface_points(m, seed=i) for i, m in enumerate(meshes)]
    every = np.concatenate(clouds)
    lo, hi = every.min(axis=0), every.max(axis=0)
    scale = max(float((hi - lo).max()), 1e-12)
    shapes = []
    for cloud in clouds:
        pts = (cloud - [0.0, 0.0, lo[2]]) / scale
        axes, ext = _box(pts)
        shapes.append(PartShape(ext, axes, pts.min(axis=0), pts.max(axis=0), _cover(pts, axes, ext)))
    return shapes


def shape_word(shape: PartShape) -> str:
    """The noun for one part's shape (see the module docstring)."""
    a, b, c = shape.extents
    long, thin = a >= LONG_RATIO * b, b > 0 and c <= THIN_RATIO * b
    if shape.cover < FRAME_COVER:
        return "frame"
    if long and thin:
        return "board"
    if thin:
        return "plate" if a < SMALL else "panel"
    if long:
        if abs(shape.axes[2, 0]) >= VERTICAL_COS and shape.lo[2] < GROUND:
            return "leg"
        return "pin" if a < SMALL else "bar"
    return "block"


# ----------------------------------------------------------------------------- positions
def _clusters(members: list[int], shapes: list[PartShape], axis: int) -> list[list[int]]:
    """``members`` grouped by box centre along ``axis``, in increasing coordinate: a new
    cluster starts at every gap wider than half the members' median extent (and MIN_GAP)."""
    ordered = sorted(members, key=lambda p: (shapes[p].centre[axis], p))
    tol = max(MIN_GAP, 0.5 * median(float(shapes[p].size[axis]) for p in members))
    out = [[ordered[0]]]
    for prev, p in zip(ordered, ordered[1:]):
        if shapes[p].centre[axis] - shapes[prev].centre[axis] > tol:
            out.append([])
        out[-1].append(p)
    return out


def _smallest_gap(clusters: list[list[int]], shapes: list[PartShape], axis: int) -> float:
    return min(shapes[nxt[0]].centre[axis] - shapes[cur[-1]].centre[axis] for cur, nxt in zip(clusters, clusters[1:]))


def _best_split(
    members: list[int], shapes: list[PartShape], used: frozenset[int]
) -> tuple[int, list[list[int]]] | None:
    """(axis, clusters) that separates ``members`` most clearly, or None."""
    options = []
    for rank, axis in enumerate(SPLIT_PREFERENCE):
        if axis in used:
            continue
        clusters = _clusters(members, shapes, axis)
        if len(clusters) in AXIS_WORDS[axis]:
            options.append((-_smallest_gap(clusters, shapes, axis), rank, axis, clusters))
    if not options:
        return None
    _, _, axis, clusters = min(options, key=lambda o: o[:2])
    return axis, clusters


def _by_position(members: list[int], shapes: list[PartShape]) -> list[int]:
    """``members`` by height, then y, then x, then index."""
    return sorted(members, key=lambda p: (*np.round(shapes[p].centre[::-1], 6), p))


def position_words(
    members: list[int], shapes: list[PartShape], used: frozenset[int] = frozenset()
) -> dict[int, dict[int, str]]:
    """``{part: {axis: modifier}}`` telling ``members`` apart (key :data:`ORDINAL`: an
    ordinal for parts no unused axis separates)."""
    if len(members) == 1:
        return {members[0]: {}}
    split = _best_split(members, shapes, used)
    if split is None:
        return {p: {ORDINAL: str(k)} for k, p in enumerate(_by_position(members, shapes), 1)}
    axis, clusters = split
    out: dict[int, dict[int, str]] = {}
    for word, cluster in zip(AXIS_WORDS[axis][len(clusters)], clusters):
        for p, words in position_words(cluster, shapes, used | {axis}).items():
            out[p] = {axis: word, **words}
    return out


def _joined(word: str, modifiers: dict[int, str]) -> str:
    return "_".join([word] + [modifiers[k] for k in (*MODIFIER_ORDER, ORDINAL) if k in modifiers])


def _ambiguous(names: list[str]) -> bool:
    """True when two names are equal or one's words all lie within another's."""
    words = [set(n.split("_")) for n in names]
    return any(i != j and a <= b for i, a in enumerate(words) for j, b in enumerate(words))


def _group_names(word: str, members: list[int], shapes: list[PartShape], taken: set[str]) -> dict[int, str]:
    """Unique names for the parts ``members`` that share ``word``, none in ``taken``."""
    named = {p: _joined(word, mods) for p, mods in position_words(members, shapes).items()}
    if len(members) > 1 and (_ambiguous(list(named.values())) or set(named.values()) & taken):
        named, k = {}, 0
        for p in _by_position(members, shapes):
            k += 1
            while f"{word}_{k}" in taken:
                k += 1
            named[p] = f"{word}_{k}"
    elif set(named.values()) & taken:
        named = {members[0]: next(f"{word}_{k}" for k in range(1, len(taken) + 2) if f"{word}_{k}" not in taken)}
    return named


# ----------------------------------------------------------------------------- naming
def _free_word(word: str, kept_words: set[str]) -> str:
    """``word``, or its synonym where a kept name uses ``word``."""
    if word in kept_words and SYNONYMS.get(word, word) not in kept_words:
        return SYNONYMS[word]
    return word


def descriptive_names(meshes: list[trimesh.Trimesh], names: list[str]) -> tuple[list[str], list[str]]:
    """(names, changes): ``names`` with every name that is not meaningful replaced by one from
    the part's geometry (``meshes``: the assembled parts in the canonical frame), unchanged
    when all are meaningful; ``changes``: one report line per renamed part."""
    if len(meshes) != len(names):
        raise ValueError(f"{len(meshes)} meshes but {len(names)} names")
    renamed = [i for i, n in enumerate(names) if not is_meaningful_name(n)]
    if not renamed:
        return list(names), []
    kept = {n for i, n in enumerate(names) if i not in renamed}
    kept_words = {w for n in kept for w in re.split(r"[^a-z0-9]+", n.lower()) if w}
    shapes = part_shapes(meshes)
    groups: dict[str, list[int]] = {}
    for i in renamed:
        groups.setdefault(_free_word(shape_word(shapes[i]), kept_words), []).append(i)
    out = list(names)
    for word, members in sorted(groups.items()):
        for i, name in _group_names(word, members, shapes, kept).items():
            out[i] = name
    changes = [f"part {i} {names[i]!r} named {out[i]!r} (from its geometry)" for i in renamed]
    return out, changes
