"""The physical checks on a hand-made scene: a 0.2 m slab with a block standing on it and a
peg in a hole (DESIGN 12): the label passes, a sunk block fails ``penetration``, a floating one
``no_contact``, a peg that cannot go in fails the insertion; numbers repeat exactly."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from assemlm.assets.procedural import task_insert_flower
from assemlm.config import DecompositionConfig, Params
from assemlm.geometry.frames import canonical_transform
from assemlm.geometry.perturb import apply_rigid, to_canonical
from assemlm.geometry.rotations import random_rotations
from assemlm.sim.checks import APPROACHES, Tolerances, check_placement
from assemlm.sim.convex import ConvexCache
from assemlm.sim.scene import StepScene, canonical_placement

SCALE_M = 0.2
CFG = Params().sim


def box(extents, centre) -> trimesh.Trimesh:
    return trimesh.creation.box(extents=extents, transform=trimesh.transformations.translation_matrix(centre))


#: canonical units: a slab 1 x 1 x 0.2 on the ground, a block 0.3 x 0.3 x 0.3 on its top
SLAB = box((1.0, 1.0, 0.2), (0.0, 0.0, 0.1))
BLOCK = box((0.3, 0.3, 0.3), (0.0, 0.0, 0.35))


@pytest.fixture(scope="module")
def cache(tmp_path_factory) -> ConvexCache:
    return ConvexCache(tmp_path_factory.mktemp("convex"), DecompositionConfig())


def check(cache, fixed, moving, Q=None, c=(0.0, 0.0, 0.0), macro_category="daily"):
    Q = np.eye(3) if Q is None else np.asarray(Q)
    tol = Tolerances.for_object(CFG, SCALE_M, macro_category)
    with StepScene(fixed, moving, cache, SCALE_M, CFG) as scene:
        return check_placement(scene, Q, np.asarray(c, dtype=float), tol)


def test_label_passes_every_check(cache):
    result = check(cache, [SLAB], BLOCK)
    assert result.passed, result
    assert result.penetration_m < 1e-3 and abs(result.gap_m) < 1e-3
    assert result.approach == "contact" and result.insertion == "reached"
    assert result.drift_m < 1e-3 and result.tilt_deg < 0.5


def test_sunk_block_fails_with_penetration(cache):
    result = check(cache, [SLAB], BLOCK, c=(0.0, 0.0, -0.1))  # 0.1 units = 20 mm into the slab
    assert "penetration" in result.reasons
    assert result.penetration_m == pytest.approx(0.1 * SCALE_M, abs=2e-3)


def test_floating_block_fails_with_no_contact(cache):
    result = check(cache, [SLAB], BLOCK, c=(0.0, 0.0, 0.2))  # 40 mm above the slab
    assert "no_contact" in result.reasons and "penetration" not in result.reasons
    assert result.gap_m == pytest.approx(0.2 * SCALE_M, abs=2e-3) or result.gap_m == np.inf
    # it drops straight down when released: motion along gravity is not drift (a coin drops
    # on through its slot), so the floating is caught by the gap alone
    assert "unstable" not in result.reasons


def test_tilted_block_on_an_edge_is_unstable(cache):
    tilt = trimesh.transformations.rotation_matrix(np.radians(30), [1, 0, 0])[:3, :3]
    bottom = (BLOCK.vertices @ tilt.T)[:, 2].min()
    result = check(cache, [SLAB], BLOCK, Q=tilt, c=(0.0, 0.0, 0.2 - bottom))  # on one edge on the slab
    assert "unstable" in result.reasons and result.tilt_deg > 5


def test_a_joined_part_is_measured_but_not_required_to_stand_alone(cache):
    """Furniture and fragments are held by their joints (sim.joined_macro_categories): the
    block on its edge tips over all the same, and only the resting kind fails for it."""
    tilt = trimesh.transformations.rotation_matrix(np.radians(30), [1, 0, 0])[:3, :3]
    c = (0.0, 0.0, 0.2 - (BLOCK.vertices @ tilt.T)[:, 2].min())
    assert CFG.joined_macro_categories == ["furniture", "fragment"]
    resting = check(cache, [SLAB], BLOCK, Q=tilt, c=c, macro_category="daily")
    for kind in CFG.joined_macro_categories:
        joined = check(cache, [SLAB], BLOCK, Q=tilt, c=c, macro_category=kind)
        assert "unstable" not in joined.reasons and joined.tilt_deg == resting.tilt_deg > 5
        assert set(resting.reasons) - set(joined.reasons) == {"unstable"}
    sunk = check(cache, [SLAB], BLOCK, c=(0.0, 0.0, -0.1), macro_category="furniture")
    assert "penetration" in sunk.reasons  # the other checks still apply


def test_a_coin_dropping_on_through_its_slot_has_gone_in(cache):
    """A coin in the slot of a raised plate drops on through it onto a ramp and tips as it
    lands: the drop is not drift and the landing's tilt not instability (DESIGN 12's coin)."""
    w, z0, z1 = 0.05, 0.3, 0.4  # slot width (the coin's thickness), the plate from z0 to z1
    bars = [box((1.0, (1 - w) / 2, z1 - z0), (0, s * (w + (1 - w) / 2) / 2, (z0 + z1) / 2)) for s in (-1, 1)]
    bars += [box(((1 - 0.3) / 2, w, z1 - z0), (s * (0.3 + (1 - 0.3) / 2) / 2, 0, (z0 + z1) / 2)) for s in (-1, 1)]
    plate = trimesh.util.concatenate(bars)
    ramp = box((0.6, 0.6, 0.05), (0.0, 0.0, 0.0))
    ramp.apply_transform(trimesh.transformations.rotation_matrix(np.radians(12), [0, 1, 0]))
    ramp.apply_translation((0.0, 0.0, 0.1))
    coin = box((0.3, w, 0.1), (0.0, 0.0, (z0 + z1) / 2))  # in the slot, flush with the plate
    result = check(cache, [plate, ramp], coin)
    assert result.dropped_m > 0.02 * SCALE_M and result.tilt_deg > CFG.max_tilt_deg, result  # fell in, tipped
    assert "unstable" not in result.reasons and "no_contact" not in result.reasons, result


def peg_and_hole(hole_width: float):
    """A plate with a square hole (four bars around it) and a 0.2-wide peg standing in it."""
    w, t = hole_width, 0.4
    bars = [box((1.0, (1 - w) / 2, t), (0, s * (w + (1 - w) / 2) / 2, t / 2)) for s in (-1, 1)]
    bars += [box(((1 - w) / 2, w, t), (s * (w + (1 - w) / 2) / 2, 0, t / 2)) for s in (-1, 1)]
    plate = trimesh.util.concatenate(bars)
    peg = box((0.2, 0.2, 0.6), (0, 0, 0.3))
    return plate, peg


def test_peg_goes_in_from_above_only_when_it_fits(cache):
    plate, peg = peg_and_hole(0.2)
    fits = check(cache, [plate], peg)
    assert fits.passed, fits
    assert fits.approach in ("contact", "+z")
    narrow_plate, _ = peg_and_hole(0.16)  # the peg is 0.04 units (8 mm) wider than the hole
    result = check(cache, [narrow_plate], peg)
    assert "penetration" in result.reasons


def test_the_ground_does_not_block_an_approach_from_below(cache):
    """A peg standing on the ground in a blind hole (a plate with a cap over it) can only have
    come up from below: the workpiece is lifted off the ground for it, as a chair's seat is
    held up to screw its legs in (DESIGN 12)."""
    plate, _ = peg_and_hole(0.2)
    plate.apply_translation((0.0, 0.0, 0.3))  # the hole from z 0.3 to 0.7
    cap = box((1.0, 1.0, 0.1), (0.0, 0.0, 0.75))
    peg = box((0.2, 0.2, 0.7), (0.0, 0.0, 0.35))  # from the ground up to the cap
    result = check(cache, [plate, cap], peg)
    assert result.passed, result
    assert result.approach in ("-z", "outward") and result.insertion == "reached"  # outward: -z here


def test_the_flower_rests_leaning_in_its_vase(cache):
    """The real-task flower at its assembled pose (leaning, its foot in the corner, its stem
    on the lip) stays; upright, as it stood before the rest pose, it falls over on the lip."""
    parts = dict(task_insert_flower.build(None))
    frame = canonical_transform(np.concatenate([parts["vase"].vertices, parts["flower"].vertices]))
    vase, flower = (parts[n].copy().apply_transform(frame.matrix()) for n in ("vase", "flower"))
    scale_m = frame.scale_m(1.0)
    tol = Tolerances.for_object(CFG, scale_m, "daily")
    with StepScene([vase], flower, cache, scale_m, CFG) as scene:
        assert check_placement(scene, np.eye(3), np.zeros(3), tol).passed
    dims = task_insert_flower.FlowerDims()
    upright = task_insert_flower.upright_flower(dims).apply_transform(frame.matrix())
    with StepScene([vase], upright, cache, scale_m, CFG) as scene:
        assert "unstable" in check_placement(scene, np.eye(3), np.zeros(3), tol).reasons


def test_same_input_gives_the_same_numbers(cache):
    a = check(cache, [SLAB], BLOCK, c=(0.05, 0.0, 0.01)).to_dict()
    b = check(cache, [SLAB], BLOCK, c=(0.05, 0.0, 0.01)).to_dict()
    assert a == b


def test_result_does_not_depend_on_what_ran_before(cache):
    with StepScene([SLAB], BLOCK, cache, SCALE_M, CFG) as scene:
        tol = Tolerances.for_object(CFG, SCALE_M, "daily")
        first = check_placement(scene, np.eye(3), np.zeros(3), tol).to_dict()
        check_placement(scene, np.eye(3), np.array([0.0, 0.0, 0.3]), tol)
        again = check_placement(scene, np.eye(3), np.zeros(3), tol).to_dict()
    # restoreState resets bodies and contacts, but not every solver cache: round-off only
    assert first["reasons"] == again["reasons"] and first["insertion"] == again["insertion"]
    for key in ("penetration_m", "gap_m", "drift_m", "tilt_deg", "insertion_error_m"):
        assert first[key] == pytest.approx(again[key], abs=1e-2), key  # mm and hundredths of a degree


def test_canonical_placement_inverts_the_perturbation():
    rng = np.random.default_rng(0)
    P = rng.normal(size=(50, 3))
    A_f, A_m = random_rotations(rng, 2)
    b_f, b_m = rng.normal(size=3), rng.normal(size=3)
    R, t = A_f @ A_m.T, b_f - A_f @ A_m.T @ b_m
    Q, c = canonical_placement(R, t, A_f, b_f, A_m, b_m)
    np.testing.assert_allclose(Q, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(c, np.zeros(3), atol=1e-12)
    R_hat, t_hat = random_rotations(rng, 1)[0], rng.normal(size=3)
    X_m = apply_rigid(P, A_m, b_m)
    expected = to_canonical(X_m @ R_hat.T + t_hat, A_f, b_f)
    Q, c = canonical_placement(R_hat, t_hat, A_f, b_f, A_m, b_m)
    np.testing.assert_allclose(P @ Q.T + c, expected, atol=1e-12)


def test_approach_directions_are_unit_and_named_once():
    names = [n for n, _ in APPROACHES]
    assert len(set(names)) == len(names) and names[0] == "+z"
    np.testing.assert_allclose([np.linalg.norm(u) for _, u in APPROACHES], 1.0)


def test_joined_macro_categories_are_the_asset_stores():
    from typing import get_args

    from assemlm.assets.store import MacroCategory
    from assemlm.config import SimConfig

    field = SimConfig.model_fields["joined_macro_categories"].annotation
    assert set(get_args(get_args(field)[0])) == set(get_args(MacroCategory))
