"""The four real-task sets (DESIGN 9): the paper's sizes measured on the generated meshes,
insertion geometry, validity, and ingestion."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh

from assemlm.assets.ingest import canonicalize, ingest
from assemlm.assets.procedural import GENERATORS
from assemlm.assets.procedural import task_build_blocks as blocks
from assemlm.assets.procedural import task_insert_flower as flower
from assemlm.assets.procedural import task_insert_plug as plug
from assemlm.assets.procedural._tasks import JITTER, jittered
from assemlm.assets.store import iter_object_dirs, read_object
from assemlm.assets.validate import overlap_fraction, validate_object
from assemlm.config import validate

TASKS = ("insert_plug", "store_cans", "insert_flower", "build_blocks")
#: None: the paper's object; integers: seeded (jittered) instances.
INSTANCES = (None, 0, 1, 2)
EXACT = 1e-9  # metres
# validate.overlap_fraction takes the volume of an empty intersection (trimesh warns 0/0)
pytestmark = pytest.mark.filterwarnings("ignore:.*encountered in divide:RuntimeWarning")


def built(category: str, seed: int | None) -> dict[str, trimesh.Trimesh]:
    rng = None if seed is None else np.random.default_rng(seed)
    return dict(GENERATORS[category].build(rng))


def levels(mesh: trimesh.Trimesh) -> np.ndarray:
    """The distinct vertex heights of a mesh made of axis-aligned blocks (m)."""
    return np.unique(np.round(mesh.vertices[:, 2], 12))


def at_height(mesh: trimesh.Trimesh, z: float) -> np.ndarray:
    return mesh.vertices[np.abs(mesh.vertices[:, 2] - z) < EXACT]


def close(a, b) -> bool:
    """``a`` equals ``b`` elementwise within :data:`EXACT` (absolute, metres)."""
    return bool(np.all(np.abs(np.asarray(a, dtype=float) - np.asarray(b, dtype=float)) < EXACT))


def extent(points: np.ndarray) -> np.ndarray:
    return points.max(axis=0) - points.min(axis=0)


def centre(points: np.ndarray) -> np.ndarray:
    return (points.max(axis=0) + points.min(axis=0)) / 2


def groups_by_x(points: np.ndarray, gap: float) -> list[np.ndarray]:
    """Points split where sorted x jumps by more than ``gap``."""
    points = points[np.argsort(points[:, 0])]
    cuts = np.flatnonzero(np.diff(points[:, 0]) > gap) + 1
    return np.split(points, cuts)


def quadrants(points: np.ndarray, origin=(0.0, 0.0)) -> dict[tuple[bool, bool], np.ndarray]:
    """Points by the signs of x and y relative to ``origin`` (front-left = (False, False))."""
    keys = [(bool(x > origin[0]), bool(y > origin[1])) for x, y, _ in points]
    return {k: points[[key == k for key in keys]] for k in sorted(set(keys))}


# ----------------------------------------------------------------------------- all sets
def test_registered_as_daily() -> None:
    assert {t: GENERATORS[t].macro_category for t in TASKS} == dict.fromkeys(TASKS, "daily")


@pytest.mark.parametrize("category", TASKS)
@pytest.mark.parametrize("seed", INSTANCES)
def test_watertight_touching_not_interpenetrating_valid(category: str, seed: int | None) -> None:
    parts = built(category, seed)
    meshes = list(parts.values())
    assert all(m.is_watertight and m.is_volume and m.body_count == 1 for m in meshes)
    for i in range(len(meshes)):
        for j in range(i + 1, len(meshes)):
            assert overlap_fraction(meshes[i], meshes[j]) < 1e-6, (list(parts)[i], list(parts)[j])
    canonical, _ = canonicalize(meshes, "z")
    result = validate_object(canonical, list(parts), contact_tau=0.06, seed=3)
    assert result.ok, result.reasons
    assert not result.repairs


@pytest.mark.parametrize("category", TASKS)
def test_paper_object_is_fixed_and_instances_vary_a_little(category: str) -> None:
    default = built(category, None)
    again = built(category, None)
    assert all(np.array_equal(default[n].vertices, again[n].vertices) for n in default)
    size = extent(np.concatenate([m.vertices for m in default.values()]))
    for seed in (0, 1):
        other = built(category, seed)
        assert list(other) == list(default)
        assert not all(np.array_equal(default[n].vertices, other[n].vertices) for n in default)
        other_size = extent(np.concatenate([m.vertices for m in other.values()]))
        assert np.all(np.abs(other_size / size - 1) <= JITTER + 1e-9)


def test_jitter_scales_every_field_within_bounds() -> None:
    dims = plug.PlugDims()
    assert jittered(dims, None) is dims
    ratios = [
        getattr(jittered(dims, np.random.default_rng(5)), f) / getattr(dims, f) for f in dims.__dataclass_fields__
    ]
    assert all(1 - JITTER <= r <= 1 + JITTER for r in ratios) and len(set(ratios)) == len(ratios)


# ----------------------------------------------------------------------------- plug
@pytest.mark.parametrize("seed", INSTANCES)
def test_plug_contacts_fully_inserted_in_openings_with_slack(seed: int | None) -> None:
    parts = built("insert_plug", seed)
    strip, charger = parts["power_strip"], parts["charger_plug"]
    bottom, slot_floor, top = levels(strip)
    assert bottom == 0.0 and top - slot_floor > plug.INSERTION_DEPTH
    openings = groups_by_x(at_height(strip, slot_floor), gap=0.004)
    assert len(openings) == 2 * plug.SOCKETS
    assert all(close(extent(o)[:2], (0.002, 0.008)) for o in openings)

    assert close(charger.vertices[:, 2].min(), top - 0.015)  # 1.5 cm inserted
    body_bottom = np.unique(np.round(charger.vertices[:, 2], 12))[1]
    assert close(body_bottom, top)  # the body rests on the strip
    tips = groups_by_x(charger.vertices[charger.vertices[:, 2] < top - EXACT], gap=0.005)
    assert len(tips) == 2
    for tip in tips:
        x = centre(tip)[0]
        contact = charger.vertices[
            (charger.vertices[:, 2] < top + EXACT) & (np.abs(charger.vertices[:, 0] - x) < 0.0005 + EXACT)
        ]
        assert close(extent(contact), (0.001, 0.006, 0.015))  # contact below the body
        opening = min(openings, key=lambda o: abs(centre(o)[0] - x))
        # 0.1 cm slack on each side across the contact's width, 0.05 cm across its thickness
        assert close(contact.min(axis=0)[:2] - opening.min(axis=0)[:2], (0.0005, 0.001))
        assert close(opening.max(axis=0)[:2] - contact.max(axis=0)[:2], (0.0005, 0.001))
        assert contact[:, 2].min() > slot_floor  # the tips touch nothing
    assert close(abs(centre(tips[1])[0] - centre(tips[0])[0]), plug.CONTACT_PITCH)


# ----------------------------------------------------------------------------- cans
@pytest.mark.parametrize("seed", INSTANCES)
def test_cans_stand_in_their_compartments(seed: int | None) -> None:
    parts = built("store_cans", seed)
    assert list(parts) == ["basket", "can_0", "can_1", "can_2", "can_3"]
    basket = parts["basket"]
    floor = levels(basket)[1]
    compartments = quadrants(at_height(basket, floor))
    assert len(compartments) == 4
    reference = parts["can_0"].vertices - parts["can_0"].vertices.min(axis=0)
    for i, key in enumerate([(False, False), (True, False), (False, True), (True, True)]):
        can = parts[f"can_{i}"].vertices
        room = compartments[key]
        assert len(room) == 4 and close(extent(room)[:2], (0.075, 0.075))
        assert close(extent(can)[:2], (0.07, 0.07))
        assert close(np.hypot(*(can[:, :2] - centre(can)[:2]).T).max(), 0.035)
        assert close(can.min(axis=0)[:2] - room.min(axis=0)[:2], 0.0025)  # 0.25 cm per side
        assert close(room.max(axis=0)[:2] - can.max(axis=0)[:2], 0.0025)
        assert close(can[:, 2].min(), floor)  # standing on the floor
        assert close(can - can.min(axis=0), reference)  # four identical cans
    obj = GENERATORS["store_cans"].generate(np.random.default_rng(0))
    assert obj.order == [0, 1, 2, 3, 4]


# ----------------------------------------------------------------------------- flower
@pytest.mark.parametrize("seed", INSTANCES)
def test_flower_sizes_and_stem_upright_inside_the_vase(seed: int | None) -> None:
    parts = built("insert_flower", seed)
    vase = parts["vase"]
    rng = None if seed is None else np.random.default_rng(seed)
    dims = jittered(flower.FlowerDims(), rng)
    bloom = flower.upright_flower(dims)
    assert close(extent(vase.vertices)[2], 0.232) and close(extent(bloom.vertices)[2], 0.45)
    rim = at_height(vase, 0.232)
    radius = np.hypot(rim[:, 0], rim[:, 1])
    lip = rim[radius < radius.max() - 1e-6]
    assert close(extent(lip)[:2], (0.06, 0.06))  # the opening
    assert close(np.hypot(lip[:, 0], lip[:, 1]), 0.03)

    stem_end = bloom.vertices[np.abs(bloom.vertices[:, 2] - bloom.vertices[:, 2].min()) < EXACT]
    assert close(stem_end[:, 2], dims.vase_floor)  # standing on the inside floor
    inside_floor = at_height(vase, dims.vase_floor)
    assert close(np.hypot(inside_floor[:, 0], inside_floor[:, 1]).min(), 0.0)  # floor at the axis
    assert np.allclose(centre(stem_end)[:2], 0.0, atol=1e-6)
    inside = bloom.vertices[bloom.vertices[:, 2] <= 0.232]
    gap = flower.vase_inner_radius(dims, inside[:, 2]) - np.hypot(inside[:, 0], inside[:, 1])
    assert gap.min() > flower.MIN_LIP_GAP - 1e-6
    section = bloom.section(plane_origin=(0, 0, 0.232), plane_normal=(0, 0, 1))
    assert np.hypot(section.vertices[:, 0], section.vertices[:, 1]).max() < 0.03 - 0.009


@pytest.mark.parametrize("seed", INSTANCES)
def test_flower_assembled_at_rest_on_floor_wall_and_lip(seed: int | None) -> None:
    """Assembled, the flower is the upright one tipped towards +x (its centre of mass's side):
    its foot on the inside floor against the wall at -x, its stem on the lip at +x, nowhere
    inside the vase's solid."""
    parts = built("insert_flower", seed)
    rng = None if seed is None else np.random.default_rng(seed)
    dims = jittered(flower.FlowerDims(), rng)
    upright = flower.upright_flower(dims)
    rest = flower.leaning_rest(dims, upright)
    assert np.allclose(parts["flower"].vertices, upright.vertices @ rest[:3, :3].T + rest[:3, 3], atol=EXACT)
    lean = math.degrees(math.acos(rest[2, 2]))
    assert 5.0 < lean < 30.0 and abs(rest[0, 2] - math.sin(math.radians(lean))) < 1e-12  # about +y
    assert upright.center_mass[0] > 0.1
    points = parts["flower"].vertices
    assert close(points[:, 2].min(), dims.vase_floor)
    foot = points[(np.abs(points[:, 1]) < 1e-9) & (points[:, 2] < dims.vase_floor + 0.01)]
    assert abs((foot[:, 0] + flower.vase_inner_radius(dims, foot[:, 2])).min()) < EXACT  # at the wall
    assert abs(flower.lip_reach(parts["flower"]) - 0.03) < 1e-6  # on the lip
    assert overlap_fraction(parts["flower"], parts["vase"]) == 0.0


def test_inside_vase_is_the_hollow() -> None:
    dims = flower.FlowerDims()
    assert flower.inside_vase(dims, (0.0, 0.0, dims.vase_floor))
    assert flower.inside_vase(dims, (0.049, 0.0, dims.vase_belly_z))  # in the belly
    assert not flower.inside_vase(dims, (0.051, 0.0, dims.vase_belly_z))  # in its wall
    assert not flower.inside_vase(dims, (0.045, 0.0, 0.125))  # on the shoulder, outside
    assert flower.inside_vase(dims, (0.0, 0.029, 0.2)) and not flower.inside_vase(dims, (0.0, 0.031, 0.2))
    assert not flower.inside_vase(dims, (0.0, 0.0, 0.232))  # at the lip's height: out


def test_flower_stem_spans_20_cm() -> None:
    dims = flower.FlowerDims()
    _, straight = flower.exact_height_flower(dims)
    radius = flower.STEM_SPAN / (1 - math.cos(math.radians(dims.bend_deg)))
    curve = flower.stem_centreline(straight, radius)
    (end,), (angle,) = curve(np.array([straight + radius * math.radians(dims.bend_deg)]))
    assert abs(end[0] - 0.20) < 1e-12 and abs(angle - math.radians(dims.bend_deg)) < 1e-12
    upright = flower.upright_flower(dims).vertices
    stem_only = upright[upright[:, 0] < end[0] - dims.head_radius - dims.petal_length]
    # about 20 cm: the stem's horizontal extent short of the bloom, plus the bloom's reach
    assert 0.20 - 0.05 < extent(stem_only)[0] < 0.20
    assert 0.20 < extent(upright)[0] < 0.20 + 0.05


# ----------------------------------------------------------------------------- blocks
@pytest.mark.parametrize("seed", INSTANCES)
def test_block_seat_holes_over_the_pegs_and_backrest_on_seat(seed: int | None) -> None:
    parts = built("build_blocks", seed)
    assert list(parts) == ["base", "seat", "backrest"]
    base, seat, back = (parts[n].vertices for n in ("base", "seat", "backrest"))
    seat_bottom, seat_top = seat[:, 2].min(), seat[:, 2].max()
    assert close(base[base[:, 2] < seat_bottom + EXACT][:, 2].max(), seat_bottom)  # resting
    pegs = quadrants(base[base[:, 2] > seat_bottom + EXACT])
    holes = quadrants(seat[np.abs(seat[:, 2] - seat_bottom) < EXACT])
    assert len(pegs) == 4 and len(holes) == 4
    for key, peg in pegs.items():
        hole = holes[key]
        hole = hole[np.hypot(*(hole[:, :2] - centre(peg)[:2]).T) < 0.004]  # the hole's ring
        assert close(extent(peg)[:2], (0.005, 0.005)) and close(extent(hole)[:2], (0.006, 0.006))
        assert close(centre(hole)[:2], centre(peg)[:2])  # coaxial
        ceiling = seat[np.hypot(*(seat[:, :2] - centre(peg)[:2]).T) < 0.004][:, 2].max()
        assert close(ceiling - peg[:, 2].max(), blocks.HOLE_EXTRA_DEPTH)
    assert close(back[:, 2].min(), seat_top)
    assert close(back[:, 1].max(), seat[:, 1].max())  # along the back edge
    obj = GENERATORS["build_blocks"].generate(np.random.default_rng(0))
    assert obj.order == [0, 1, 2]


# ----------------------------------------------------------------------------- ingestion
def test_ingestion_accepts_every_task_set(tmp_path) -> None:
    params = validate({"seed": 0, "assets": {"procedural": {"categories": list(TASKS), "instances_per_category": 2}}})
    report = ingest(params, tmp_path, progress=False)
    assert not report.rejected, report.rejected
    assert sorted(a.id for a in report.accepted) == sorted(f"{t}_{i:05d}" for t in TASKS for i in (0, 1))
    orders = {}
    for obj_dir in iter_object_dirs(tmp_path):
        record, meshes = read_object(obj_dir)
        assert record.macro_category == "daily" and all(m.is_watertight for m in meshes)
        orders[record.category] = record.order
    assert orders == {
        "insert_plug": None,
        "store_cans": [0, 1, 2, 3, 4],
        "insert_flower": None,
        "build_blocks": [0, 1, 2],
    }
