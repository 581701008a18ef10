"""Procedural generators: registry, watertight parts, contacts, canonical frame."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from assemlm.assets.ingest import canonicalize, ingest
from assemlm.assets.procedural import GENERATORS
from assemlm.assets.validate import validate_object
from assemlm.config import ParamsError, validate

SEEDS = range(5)


REQUIRED = {
    "furniture": {"chair", "table", "storage_cabinet", "bench", "desk", "shelf"},
    "fragment": {
        f"fragment_{s}"
        for s in (
            "mirror",
            "plate",
            "mug",
            "bowl",
            "vase",
            "wine_glass",
            "teapot",
            "teacup",
            "spoon",
            "ring",
            "cookie",
            "statue",
        )
    },
    "daily": {"insert_plug", "store_cans", "insert_flower", "build_blocks"},
}


def test_registry_names_and_macros() -> None:
    assert all(g.name == n for n, g in GENERATORS.items())
    by_macro = {m: {n for n, g in GENERATORS.items() if g.macro_category == m} for m in REQUIRED}
    assert set(by_macro) == {"daily", "furniture", "fragment"}
    for macro, names in REQUIRED.items():
        assert names <= by_macro[macro], names - by_macro[macro]
    everyday = by_macro["daily"] - REQUIRED["daily"] - {"peg_in_hole"}
    assert len(everyday) >= 12, sorted(everyday)


def test_ingest_checks_categories_against_registry(tmp_path) -> None:
    assert set(validate({}).assets.procedural.categories) <= set(GENERATORS)
    with pytest.raises(ParamsError, match=r"assets.procedural.categories: unknown categories \['sofa'\]"):
        ingest(validate({"assets": {"procedural": {"categories": ["sofa"]}}}), tmp_path / "store", progress=False)
    assert not (tmp_path / "store").exists()


@pytest.mark.parametrize("name", sorted(GENERATORS))
@pytest.mark.parametrize("seed", SEEDS)
def test_generated_object_is_valid_and_connected(name: str, seed: int) -> None:
    obj = GENERATORS[name].generate(np.random.default_rng(seed))
    assert obj.category == name and obj.macro_category == GENERATORS[name].macro_category
    assert len(obj.parts) >= 2
    assert obj.order is None or sorted(obj.order) == list(range(len(obj.parts)))
    assert all(m.is_watertight and m.volume > 0 for m in obj.meshes)

    meshes, transform = canonicalize(obj.meshes, "z")
    points = np.concatenate([m.vertices for m in meshes])
    lo, hi = points.min(axis=0), points.max(axis=0)
    assert abs((hi - lo).max() - 1.0) < 1e-9
    assert np.abs((lo[:2] + hi[:2]) / 2).max() < 1e-9
    assert abs(lo[2]) < 1e-9
    assert 0.01 < transform.scale_m(1.0) < 2.0  # metres per canonical unit

    result = validate_object(meshes, obj.names, contact_tau=0.06, seed=seed)
    assert result.ok, result.reasons


@pytest.mark.parametrize("name", sorted(GENERATORS))
def test_same_seed_same_object(name: str) -> None:
    a = GENERATORS[name].generate(np.random.default_rng(7))
    b = GENERATORS[name].generate(np.random.default_rng(7))
    c = GENERATORS[name].generate(np.random.default_rng(8))
    assert a.names == b.names
    assert all(np.array_equal(x.vertices, y.vertices) for x, y in zip(a.meshes, b.meshes))
    assert not np.array_equal(a.meshes[0].vertices, c.meshes[0].vertices)


@pytest.mark.parametrize("seed", SEEDS)
def test_peg_sits_in_hole_with_clearance(seed: int) -> None:
    obj = GENERATORS["peg_in_hole"].generate(np.random.default_rng(seed))
    block, peg = obj.meshes
    assert obj.names == ["block", "peg"]
    assert 0.04 <= block.extents[0] <= 0.08 and 0.04 <= block.extents[1] <= 0.08
    peg_r = peg.extents[0] / 2
    assert 0.006 - 0.0004 <= peg_r <= 0.015
    assert block.bounds[0, 2] < peg.bounds[0, 2] < block.bounds[1, 2] < peg.bounds[1, 2]
    assert len(trimesh.boolean.intersection([block, peg], engine="manifold").faces) == 0
    # the hole's floor is at the peg's bottom (contact), its wall is outside the peg
    axis = peg.bounds.mean(axis=0)[:2]
    radial = np.linalg.norm(block.vertices[:, :2] - axis, axis=1)
    wall = block.vertices[radial < 2 * peg_r]
    assert np.isclose(wall[:, 2].min(), peg.bounds[0, 2], rtol=0, atol=1e-12)
    hole_r = radial[radial < 2 * peg_r].min()
    peg_radial = np.linalg.norm(peg.vertices[:, :2] - axis, axis=1).max()
    assert 0.0001 - 1e-9 <= hole_r - peg_radial <= 0.0004 + 1e-9


@pytest.mark.parametrize("seed", SEEDS)
def test_table_legs_touch_top_at_corners(seed: int) -> None:
    obj = GENERATORS["four_leg_table"].generate(np.random.default_rng(seed))
    assert obj.names == ["tabletop", "leg_front_left", "leg_front_right", "leg_back_left", "leg_back_right"]
    top, *legs = obj.meshes
    for leg in legs:
        assert leg.bounds[1, 2] == pytest.approx(top.bounds[0, 2], abs=1e-12)
        assert leg.bounds[0, 2] == 0.0
        assert (leg.bounds[0, :2] >= top.bounds[0, :2]).all()
        assert (leg.bounds[1, :2] <= top.bounds[1, :2]).all()
    front_left, back_right = legs[0].centroid, legs[3].centroid
    assert front_left[0] < 0 and front_left[1] < 0 and back_right[0] > 0 and back_right[1] > 0


@pytest.mark.parametrize("seed", SEEDS)
def test_broken_box_pieces_fill_the_box(seed: int) -> None:
    obj = GENERATORS["broken_box"].generate(np.random.default_rng(seed))
    assert 3 <= len(obj.parts) <= 5
    assert obj.names == [f"piece_{i}" for i in range(len(obj.parts))]
    volumes = np.array([m.volume for m in obj.meshes])
    box = np.prod(np.ptp(np.concatenate([m.vertices for m in obj.meshes]), axis=0))
    assert volumes.sum() == pytest.approx(box, rel=1e-9)
    assert volumes.min() >= 0.06 * box * (1 - 1e-9)
