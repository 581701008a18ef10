"""Furniture and fragment generators: names, part counts, watertight single bodies, parts that
touch face to face without overlapping, fragments that partition their base shape exactly,
and ingestion accepting every generator without repairs."""

from __future__ import annotations

import functools
import itertools
import re
from pathlib import Path

import numpy as np
import pytest
import trimesh
from manifold3d import Manifold, Mesh64
from scipy.sparse.csgraph import connected_components

from assemlm.assets.ingest import canonicalize, ingest
from assemlm.assets.procedural import GENERATORS, ProceduralObject
from assemlm.assets.procedural._fracture import (
    BASE_SHAPES,
    MIN_SHARE,
    make_shape,
    plane_fracture,
    voronoi_cells,
    voronoi_fracture,
)
from assemlm.assets.procedural.shapes import box
from assemlm.config import validate

SEEDS = range(4)
FRAGMENT_SEEDS = range(4)
#: Two parts touch when the gap between them is under this (m): exact contact, not the 6 %
#: contact tolerance of ingestion.
TOUCH_M = 1e-9
#: Largest overlap of two parts (or of a piece outside its shape), as a share of the smaller
#: volume: exact face contact gives zero up to rounding.
OVERLAP_TOL = 1e-9

_SIDE = "(left|right)"
#: Per furniture generator: (fewest parts, most parts, allowed names, required names).
FURNITURE = {
    "chair": (
        6,
        21,
        [
            "seat",
            f"leg_(front|back)_{_SIDE}",
            "(rail|stretcher)_(front|back|left|right)",
            "backrest",
            f"back_post_{_SIDE}",
            "backrest_slat_[1-3]",
            f"arm_post_{_SIDE}",
            f"armrest_{_SIDE}",
        ],
        ["seat", "leg_front_left", "leg_front_right", "leg_back_left", "leg_back_right"],
    ),
    "table": (
        3,
        10,
        [
            "tabletop",
            f"leg_(front|back)_{_SIDE}",
            "leg_[1-3]",
            "rail_(front|back|left|right)",
            "shelf",
            "column",
            "base",
            "hub",
            "foot_(front|back|left|right)",
            "top_support",
        ],
        ["tabletop"],
    ),
    "storage_cabinet": (
        6,
        19,
        [
            f"side_{_SIDE}",
            "top",
            "bottom",
            "back",
            "shelf_[1-3]",
            "door",
            f"door_{_SIDE}",
            "drawer_[1-5]",
            "handle",
            f"handle_{_SIDE}",
            "handle_[1-5]",
            "plinth",
            f"leg_(front|back)_{_SIDE}",
        ],
        ["side_left", "side_right", "top", "bottom", "back"],
    ),
    "bench": (
        4,
        24,
        [
            "seat",
            "seat_slat_[1-5]",
            "leg_(front|back)_(left|middle|right)",
            "rail_(front|back)(_left|_right)?",
            "(rail|stretcher)_(left|middle|right)",
            f"end_{_SIDE}",
            "stretcher",
            "shelf",
            f"back_post_{_SIDE}",
            "backrest",
        ],
        [],
    ),
    "desk": (
        3,
        15,
        [
            "top",
            f"panel_{_SIDE}",
            f"leg_(front|back)_{_SIDE}",
            f"rail_{_SIDE}",
            "modesty_panel",
            "drawer_unit",
            "drawer_[1-3]",
            "handle_[1-3]",
        ],
        ["top"],
    ),
    "shelf": (
        5,
        10,
        [f"side_{_SIDE}", "back", "shelf_[1-5]", "top", "plinth"],
        ["side_left", "side_right", "back", "shelf_1", "shelf_2"],
    ),
}
#: (part or "*" for the whole object, quantity, lo, hi) in metres, from the docstrings.
DIMENSIONS = {
    "chair": [("seat", "width", 0.40, 0.52), ("seat", "depth", 0.38, 0.50), ("seat", "top", 0.42, 0.48)],
    "table": [("tabletop", "top", 0.40, 0.78), ("tabletop", "width", 0.5, 1.8)],
    "storage_cabinet": [("back", "width", 0.4, 1.2), ("back", "top", 0.5, 1.9)],
    "bench": [("*", "width", 0.9, 1.8), ("*", "depth", 0.30, 0.45)],
    "desk": [("top", "top", 0.72, 0.76), ("top", "width", 1.0, 1.8), ("top", "depth", 0.55, 0.8)],
    "shelf": [("*", "top", 0.8, 2.0), ("back", "width", 0.4, 1.2)],
}
FRAGMENT_SHAPES = [
    "bowl",
    "cookie",
    "mirror",
    "mug",
    "plate",
    "ring",
    "spoon",
    "statue",
    "teacup",
    "teapot",
    "vase",
    "wine_glass",
]


@functools.cache
def generated(name: str, seed: int) -> ProceduralObject:
    return GENERATORS[name].generate(np.random.default_rng(seed))


def to_manifold(mesh: trimesh.Trimesh) -> Manifold:
    return Manifold(
        Mesh64(
            vert_properties=np.array(mesh.vertices, dtype=np.float64, order="C"),
            tri_verts=np.array(mesh.faces, dtype=np.uint64, order="C"),
        )
    )


def touch_graph(solids: list[Manifold]) -> np.ndarray:
    """Adjacency: the gap between two solids is under :data:`TOUCH_M`."""
    n = len(solids)
    adjacency = np.zeros((n, n), dtype=bool)
    for i, j in itertools.combinations(range(n), 2):
        adjacency[i, j] = adjacency[j, i] = solids[i].min_gap(solids[j], 1e-6) < TOUCH_M
    return adjacency


def assert_touching_without_overlap(names: list[str], solids: list[Manifold]) -> np.ndarray:
    """No two solids overlap, each touches another, all are connected; returns the touch
    graph."""
    for (i, a), (j, b) in itertools.combinations(enumerate(solids), 2):
        shared = (a ^ b).volume()
        assert shared <= OVERLAP_TOL * min(a.volume(), b.volume()), (names[i], names[j], shared)
    adjacency = touch_graph(solids)
    lonely = [names[i] for i in range(len(names)) if not adjacency[i].any()]
    assert not lonely, f"parts touching nothing: {lonely}"
    assert connected_components(adjacency, directed=False)[0] == 1
    return adjacency


def assert_single_watertight_bodies(obj: ProceduralObject) -> list[Manifold]:
    solids = []
    for name, mesh in obj.parts:
        assert mesh.is_watertight and mesh.volume > 0, name
        solid = to_manifold(mesh)
        assert len(solid.decompose()) == 1, f"{name} is not one body"
        solids.append(solid)
    return solids


def extent(meshes: list[trimesh.Trimesh], quantity: str) -> float:
    lo = np.min([m.bounds[0] for m in meshes], axis=0)
    hi = np.max([m.bounds[1] for m in meshes], axis=0)
    return {"width": hi[0] - lo[0], "depth": hi[1] - lo[1], "top": hi[2]}[quantity]


# ----------------------------------------------------------------------------- registry
def test_generators_registered_with_macros() -> None:
    assert sorted(BASE_SHAPES) == FRAGMENT_SHAPES
    for name in FURNITURE:
        assert GENERATORS[name].macro_category == "furniture"
        assert GENERATORS[name].source_file == f"assemlm/assets/procedural/{name}.py"
    for shape in FRAGMENT_SHAPES:
        generator = GENERATORS[f"fragment_{shape}"]
        assert generator.macro_category == "fragment"
        assert generator.source_file == "assemlm/assets/procedural/fragments.py"


# ----------------------------------------------------------------------------- furniture
@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("name", sorted(FURNITURE))
def test_furniture_names_counts_and_solids(name: str, seed: int) -> None:
    fewest, most, allowed, required = FURNITURE[name]
    obj = generated(name, seed)
    assert fewest <= len(obj.parts) <= most
    pattern = re.compile("|".join(f"({p})" for p in allowed))
    assert [n for n in obj.names if not pattern.fullmatch(n)] == []
    assert set(required) <= set(obj.names)
    assert_single_watertight_bodies(obj)
    lowest = min(m.bounds[0, 2] for m in obj.meshes)
    assert lowest == 0.0  # stands on the floor
    for part, quantity, lo, hi in DIMENSIONS[name]:
        meshes = obj.meshes if part == "*" else [dict(obj.parts)[part]]
        assert lo <= extent(meshes, quantity) <= hi, (part, quantity)


def _rail_legs(name: str, names: set[str]) -> set[str]:
    """The legs a rail or stretcher named ``name`` spans (empty when it is not a leg rail)."""
    middle = "leg_front_middle" in names
    along = re.fullmatch(r"(?:rail|stretcher)_(front|back)(?:_(left|right))?", name)
    if along:
        row, half = along.groups()
        columns = {None: ("left", "right"), "left": ("left", "middle"), "right": ("middle", "right")}[
            half if middle else None
        ]
        return {f"leg_{row}_{c}" for c in columns}
    across = re.fullmatch(r"(?:rail|stretcher)_(left|middle|right)", name)
    return {f"leg_{row}_{across[1]}" for row in ("front", "back")} if across else set()


def expected_contacts(name: str, names: set[str]) -> set[str]:
    """Parts that the part ``name`` must touch, from the naming scheme of the generators."""
    sides = {"side_left", "side_right"}
    rules: list[tuple[str, set[str]]] = [
        (r"(rail|stretcher)_.*", _rail_legs(name, names)),
        (r"shelf_\d", sides | {"back"}),
        (r"top|bottom|back|plinth", sides if "side_left" in names else set()),
        (r"door", sides),
        (r"door_(left|right)", {name.replace("door", "side")}),
        (r"drawer_\d", sides if "side_left" in names else {"drawer_unit"}),
        (r"handle", {"door"}),
        (r"handle_(left|right)", {name.replace("handle", "door")}),
        (r"handle_\d", {name.replace("handle", "drawer")}),
        (r"backrest_slat_\d|backrest", {"back_post_left", "back_post_right"} & names),
        (r"armrest_(left|right)", {name.replace("armrest", "arm_post"), name.replace("armrest", "back_post")}),
        (r"stretcher|shelf", {"end_left", "end_right"} & names),
        (r"shelf", {n for n in names if n.startswith("leg_")}),
        (r"foot_.*", {"hub"}),
        (r"column", {"hub", "base"} & names),
        (r"leg_.*", {"seat", "tabletop", "top"} & names if "side_left" not in names else set()),
        (r"modesty_panel", {"top"}),
    ]
    return set().union(*(parts for pattern, parts in rules if re.fullmatch(pattern, name)))


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("name", sorted(FURNITURE))
def test_furniture_parts_touch_face_to_face_without_overlap(name: str, seed: int) -> None:
    obj = generated(name, seed)
    adjacency = assert_touching_without_overlap(obj.names, [to_manifold(m) for m in obj.meshes])
    names = set(obj.names)
    for i, part in enumerate(obj.names):
        touching = {obj.names[j] for j in np.flatnonzero(adjacency[i])}
        missing = expected_contacts(part, names) - touching
        assert not missing, f"{part} does not touch {sorted(missing)}"


@pytest.mark.parametrize("seed", range(8))
def test_storage_cabinet_is_built_in_its_explicit_order(seed: int) -> None:
    """Each part touches one fitted before it; the top goes in between the sides before the
    back and the doors close its pocket; handles follow their doors or drawers; the base is
    last."""
    obj = generated("storage_cabinet", seed)
    adjacency = assert_touching_without_overlap(obj.names, [to_manifold(m) for m in obj.meshes])
    order = obj.order
    assert sorted(order) == list(range(len(obj.names)))
    for k, i in enumerate(order[1:], start=1):
        assert adjacency[i, order[:k]].any(), f"{obj.names[i]} touches no part fitted before it"
    at = {obj.names[i]: k for k, i in enumerate(order)}
    assert at["top"] < at["back"] and all(at["top"] < k for n, k in at.items() if n.startswith("door"))
    for name, k in at.items():
        if name.startswith("handle"):
            assert all(k > at[n] for n in at if n.startswith(("door", "drawer")))
        if name == "plinth" or name.startswith("leg_"):
            assert all(k > at[n] for n in at if not (n == "plinth" or n.startswith("leg_")))


def test_furniture_part_counts_vary() -> None:
    for name in FURNITURE:
        counts = {len(GENERATORS[name].generate(np.random.default_rng(s)).parts) for s in range(12)}
        assert len(counts) >= 3, (name, counts)


# ----------------------------------------------------------------------------- fragments
@pytest.mark.parametrize("seed", FRAGMENT_SEEDS)
@pytest.mark.parametrize("shape", FRAGMENT_SHAPES)
def test_fragments_partition_their_shape(shape: str, seed: int) -> None:
    obj = generated(f"fragment_{shape}", seed)
    n = len(obj.parts)
    assert 2 <= n <= 8
    assert obj.names == [f"piece_{i}" for i in range(n)]
    base = make_shape(shape, np.random.default_rng(seed))  # the build draws the shape first
    pieces = assert_single_watertight_bodies(obj)
    volume = base.volume()
    assert sum(p.volume() for p in pieces) == pytest.approx(volume, rel=1e-6)
    assert sum(m.volume for m in obj.meshes) == pytest.approx(volume, rel=1e-6)
    for piece in pieces:
        assert piece.volume() >= MIN_SHARE / n * volume * (1 - 1e-6)
        assert (piece - base).volume() <= OVERLAP_TOL * volume  # inside the shape
    # thin walls included: every piece shares a cut face with a neighbour
    assert_touching_without_overlap(obj.names, pieces)
    meshes, _ = canonicalize(obj.meshes, "z")
    assert all(m.nondegenerate_faces().all() for m in meshes)  # nothing for ingestion to drop
    assert max(len(m.faces) for m in obj.meshes) <= 20_000


@pytest.mark.parametrize("method", [plane_fracture, voronoi_fracture])
def test_fracture_methods_give_the_drawn_count_of_connected_pieces(method) -> None:
    shape = make_shape("bowl", np.random.default_rng(0))
    for n in (2, 5, 8):
        min_volume = MIN_SHARE / n * shape.volume()
        pieces = method(shape, n, np.random.default_rng(n), min_volume)
        assert pieces is not None and len(pieces) == n
        assert all(len(p.decompose()) == 1 and p.volume() >= min_volume for p in pieces)
        assert sum(p.volume() for p in pieces) == pytest.approx(shape.volume(), rel=1e-9)


def test_voronoi_cells_tile_their_box() -> None:
    seeds = np.random.default_rng(0).uniform(0, 1, size=(6, 3))
    lo, hi = np.zeros(3), np.ones(3)
    cells = voronoi_cells(seeds, lo, hi)
    assert sum(c.volume() for c in cells) == pytest.approx(1.0, rel=1e-12)
    for a, b in itertools.combinations(cells, 2):
        assert (a ^ b).volume() < 1e-12
    for seed, cell in zip(seeds, cells):  # each seed lies in its own cell
        assert (cell ^ box(seed - 1e-6, seed + 1e-6)).volume() == pytest.approx(8e-18, rel=1e-6)


def test_fragment_piece_counts_cover_the_range() -> None:
    counts = [len(GENERATORS["fragment_cookie"].generate(np.random.default_rng(s)).parts) for s in range(16)]
    assert min(counts) >= 2 and max(counts) <= 8 and len(set(counts)) >= 5


# ----------------------------------------------------------------------------- ingestion
def test_ingestion_accepts_every_generator_without_repairs(tmp_path: Path) -> None:
    categories = sorted(FURNITURE) + [f"fragment_{s}" for s in FRAGMENT_SHAPES]
    params = validate({"seed": 0, "assets": {"procedural": {"categories": categories, "instances_per_category": 1}}})
    report = ingest(params, tmp_path, progress=False)
    assert report.rejected == []
    assert sorted(a.category for a in report.accepted) == sorted(categories)
    assert report.repairs == []
