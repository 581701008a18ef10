"""Daily-object generators (AssemBench daily categories): names, closed meshes, fits with
clearance, rest contacts, no overlaps, and acceptance by ingestion.

Every check works on the generated meshes themselves (converted back to exact manifolds):
a fit's clearance is the exact 3D gap between the inner part and the outer part cut to the
fit's height band, and "inside the opening" means every horizontal cross-section of the inner
part in that band lies in a hole of the outer part's cross-section (holes filled, it is
covered; as is, it is not touched).
"""

from __future__ import annotations

import importlib
from pathlib import Path

import numpy as np
import pytest
import trimesh
from manifold3d import Manifold, Mesh64
from shapely.geometry import Polygon
from shapely.ops import unary_union

from assemlm.assets.ingest import ingest
from assemlm.assets.procedural import GENERATORS
from assemlm.assets.procedural._daily import Design, radial_offset, slab
from assemlm.assets.validate import repair_part
from assemlm.config import validate
from assemlm.sim.prisms import layer_axis, layered_prisms

#: Part names of every daily category (fixed part first).
NAMES: dict[str, list[str]] = {
    "plug_socket": ["socket", "plug"],
    "nut_bolt": ["bolt", "nut"],
    "key_lock": ["lock", "key"],
    "usb_plug_port": ["port", "plug"],
    "coin_slot_box": ["box", "coin"],
    "bottle_cap": ["bottle", "cap"],
    "cup_saucer": ["saucer", "cup"],
    "kettle_lid": ["kettle", "lid"],
    "pot_lid": ["pot", "lid"],
    "flower_vase": ["vase", "flower"],
    "plate_rack": ["rack", "plate_0"],  # plus "plate_1" when there are two plates
    "shape_sorter": ["sorter", "block"],
    "toaster_bread": ["toaster", "bread"],
    "postbox_letter": ["postbox", "letter"],
}
#: Categories whose moving part is held by an insertion, not resting (no rest contact).
FLOATING = {"nut_bolt", "coin_slot_box", "shape_sorter", "postbox_letter"}
#: Longest side (m) of the assembled object: a sanity range per category.
SIZE_M: dict[str, tuple[float, float]] = {
    "plug_socket": (0.07, 0.11),
    "nut_bolt": (0.02, 0.12),
    "key_lock": (0.04, 0.09),
    "usb_plug_port": (0.04, 0.1),
    "coin_slot_box": (0.08, 0.15),
    "bottle_cap": (0.15, 0.32),
    "cup_saucer": (0.12, 0.2),
    "kettle_lid": (0.15, 0.4),
    "pot_lid": (0.16, 0.4),
    "flower_vase": (0.18, 0.56),
    "plate_rack": (0.19, 0.32),
    "shape_sorter": (0.12, 0.2),
    "toaster_bread": (0.15, 0.35),
    "postbox_letter": (0.2, 0.5),
}
SEEDS = range(6)
#: Clearance range (m) required of every insertion.
CLEARANCE_RANGE = (0.0002, 0.001)
#: Largest faces per part.
MAX_FACES = 20_000
#: Slack (m) for coordinates that went through manifold3d's 2D cross-sections (nanometres).
TOL = 1e-6


def module(category: str):
    return importlib.import_module(f"assemlm.assets.procedural.{category}")


def design(category: str, seed: int) -> Design:
    return module(category).design(np.random.default_rng(seed))


def exact(mesh: trimesh.Trimesh) -> Manifold:
    """A trimesh back as a manifold3d solid (float64)."""
    vertices = np.array(mesh.vertices, dtype=np.float64, order="C")
    solid = Manifold(Mesh64(vertices, np.array(mesh.faces, dtype=np.uint64, order="C")))
    assert solid.status().name == "NoError"
    return solid


#: Rotations (degrees about x, y, z) taking each fit axis to +z.
TO_Z = {"x": (0.0, -90.0, 0.0), "y": (90.0, 0.0, 0.0), "z": (0.0, 0.0, 0.0)}


def along_z(solid: Manifold, axis: str) -> Manifold:
    """``solid`` turned so that the coordinate along ``axis`` becomes its z."""
    return solid.rotate(TO_Z[axis])


def region(solid: Manifold, z: float, filled: bool = False):
    """The cross-section of ``solid`` at height ``z`` as a shapely geometry (even-odd of its
    contours), or with every hole filled (the union of the contours)."""
    rings = [Polygon(c) for c in solid.slice(z).to_polygons() if len(c) >= 3]
    if filled:
        return unary_union(rings)
    shape = Polygon()
    for ring in rings:
        shape = shape.symmetric_difference(ring)
    return shape


CASES = [(c, s) for c in NAMES for s in SEEDS]


def test_every_daily_category_is_registered() -> None:
    for name in NAMES:
        assert GENERATORS[name].macro_category == "daily"
        assert GENERATORS[name].source_file == f"assemlm/assets/procedural/{name}.py"


@pytest.mark.parametrize(("category", "seed"), CASES)
def test_parts_are_named_closed_and_modest(category: str, seed: int) -> None:
    d = design(category, seed)
    names = [n for n, _ in d.parts]
    expected = NAMES[category]
    if category == "plate_rack":
        expected = expected + (["plate_1"] if len(names) == 3 else [])
    assert names == expected
    built = GENERATORS[category].build(np.random.default_rng(seed))  # build is design's parts
    assert [n for n, _ in built] == names
    assert all(np.array_equal(m.vertices, b.vertices) for (_, m), (_, b) in zip(d.parts, built))
    for name, mesh in d.parts:
        assert mesh.is_watertight and mesh.is_winding_consistent, name
        assert repair_part(mesh)[1] == [], name  # no sliver faces or duplicate vertices
        assert mesh.volume > 0 and len(mesh.split(only_watertight=False)) == 1, name
        assert len(mesh.faces) <= MAX_FACES, (name, len(mesh.faces))
    longest = np.ptp(np.concatenate([m.vertices for _, m in d.parts]), axis=0).max()
    lo, hi = SIZE_M[category]
    assert lo <= longest <= hi
    # the fixed part is the base of the assembly order (lowest point)
    lowest = [m.bounds[0, 2] for _, m in d.parts]
    assert int(np.argmin(lowest)) == 0 and lowest[0] == pytest.approx(0.0, abs=TOL)


@pytest.mark.parametrize(("category", "seed"), CASES)
def test_inserted_part_sits_in_its_opening_with_clearance(category: str, seed: int) -> None:
    d = design(category, seed)
    parts = {n: exact(m) for n, m in d.parts}
    assert d.fits, "every daily object has an insertion"
    for fit in d.fits:
        inner, outer = along_z(parts[fit.inner], fit.axis), along_z(parts[fit.outer], fit.axis)
        assert fit.hi - fit.lo >= 0.001
        assert CLEARANCE_RANGE[0] <= fit.clearance <= CLEARANCE_RANGE[1]
        band = slab(fit.lo, fit.hi)
        assert (inner ^ band).volume() > 0
        gap = inner.min_gap(outer ^ band, 0.01)
        assert gap == pytest.approx(fit.clearance, abs=TOL), (fit, gap)
        for z in np.linspace(fit.lo, fit.hi, 5):
            inside, around = region(inner, z), region(outer, z)
            assert inside.area > 0, (fit, z)
            assert inside.difference(region(outer, z, filled=True)).area <= 1e-6 * inside.area
            assert inside.intersection(around).area == 0.0
            assert inside.distance(around) >= fit.clearance - TOL


@pytest.mark.parametrize(("category", "seed"), CASES)
def test_rest_contacts_touch_and_nothing_overlaps(category: str, seed: int) -> None:
    d = design(category, seed)
    parts = {n: exact(m) for n, m in d.parts}
    if category not in FLOATING:
        assert d.rests
    for upper, lower in d.rests:
        assert parts[upper].min_gap(parts[lower], 0.01) <= TOL
        assert parts[upper].bounding_box()[2] >= parts[lower].bounding_box()[2]
    names = list(parts)
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            shared = (parts[a] ^ parts[b]).volume()
            assert shared <= 1e-6 * min(parts[a].volume(), parts[b].volume()), (a, b, shared)


@pytest.mark.parametrize("seed", SEEDS)
def test_floating_parts_keep_their_clearance_everywhere(seed: int) -> None:
    """A nut, coin or block with no rest contact touches nothing: its smallest gap to the
    fixed part is its fit clearance."""
    for category in sorted(FLOATING):
        d = design(category, seed)
        (_, fixed), (_, moving) = d.parts
        (fit,) = d.fits
        gap = exact(fixed).min_gap(exact(moving), 0.01)
        assert gap == pytest.approx(fit.clearance, abs=TOL), (category, gap)


def test_radial_offset_gives_the_gap_between_same_phase_polygons() -> None:
    for segments in (16, 32, 48):
        shaft = Manifold.cylinder(0.01, 0.005, 0.005, circular_segments=segments)
        r = 0.005 + radial_offset(0.0004, segments)
        tube = Manifold.cylinder(0.01, r + 0.002, r + 0.002, circular_segments=segments) - Manifold.cylinder(
            0.03, r, r, circular_segments=segments
        ).translate((0, 0, -0.01))
        assert shaft.min_gap(tube, 0.01) == pytest.approx(0.0004, abs=1e-12)


def radius(points: np.ndarray) -> np.ndarray:
    return np.linalg.norm(points[:, :2], axis=1)


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("category", ["pot_lid", "kettle_lid"])
def test_lid_flange_sits_on_the_rim_and_only_the_lip_goes_in(category: str, seed: int) -> None:
    parts = dict(design(category, seed).parts)
    body, lid = parts[NAMES[category][0]], parts["lid"]
    seat = body.bounds[1, 2]  # the rim is the body's top
    opening = radius(body.vertices[body.vertices[:, 2] >= seat - TOL]).min()
    v = lid.vertices
    assert np.isclose(v[:, 2], seat, atol=TOL).sum() >= 3  # flange underside on the rim
    below = v[v[:, 2] < seat - TOL]
    assert len(below) and (radius(below) < opening).all()  # only the lip is inside
    assert radius(v).max() > radius(body.vertices[body.vertices[:, 2] >= seat - TOL]).max()


@pytest.mark.parametrize("seed", SEEDS)
def test_cap_top_sits_on_the_lip_and_skirt_surrounds_the_neck(seed: int) -> None:
    parts = dict(design("bottle_cap", seed).parts)
    bottle, cap = parts["bottle"], parts["cap"]
    lip = bottle.bounds[1, 2]
    assert np.isclose(cap.vertices[:, 2], lip, atol=TOL).sum() >= 3  # inner top face
    skirt = cap.vertices[cap.vertices[:, 2] < lip - TOL]
    neck = bottle.vertices[bottle.vertices[:, 2] >= skirt[:, 2].min()]
    assert radius(skirt).min() > radius(neck).max()


@pytest.mark.parametrize("seed", SEEDS)
def test_cap_is_cut_exactly_into_prisms(seed: int) -> None:
    """Every face of the cap is horizontal or vertical, so verification cuts it exactly into
    prisms (DESIGN 9) and no approximate decomposition narrows its 0.3-0.7 mm clearance."""
    cap = dict(design("bottle_cap", seed).parts)["cap"]
    pieces = layered_prisms(cap)
    assert layer_axis(cap) == 2 and pieces is not None
    assert sum(trimesh.convex.convex_hull(p).volume for p in pieces) == pytest.approx(cap.volume, rel=1e-6)


@pytest.mark.parametrize("seed", SEEDS)
def test_coin_is_half_inserted(seed: int) -> None:
    parts = dict(design("coin_slot_box", seed).parts)
    box, coin = parts["box"], parts["coin"]
    top = box.bounds[1, 2]
    diameter = coin.extents[2]
    centre = coin.bounds[:, 2].mean()
    assert abs(centre - top) <= 0.1 * diameter + 1e-9


def test_plate_rack_holds_one_or_two_plates() -> None:
    counts = {len(design("plate_rack", seed).parts) for seed in SEEDS}
    assert counts == {2, 3}


def test_ingestion_accepts_every_daily_category(tmp_path: Path) -> None:
    names = list(NAMES)
    params = validate({"seed": 3, "assets": {"procedural": {"categories": names, "instances_per_category": 2}}})
    report = ingest(params, tmp_path, progress=False)
    assert [r.reason for r in report.rejected] == []
    assert report.repairs == []  # stored exactly as generated (no sliver faces to drop)
    summary = report.summary()
    assert summary["objects_accepted"] == 2 * len(names)
    assert {c: n["accepted"] for c, n in summary["per_category"]["procedural"].items()} == {c: 2 for c in names}
    assert {a.macro_category for a in report.accepted} == {"daily"}
