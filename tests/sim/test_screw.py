"""Screw motions of threaded joints (DESIGN 12): the fit finds a helicoid's axis and lead and
nothing on a peg, a face or a ball; a threaded rod in its nut goes in only when screwed."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from manifold3d import CrossSection, Manifold
from scipy.spatial.transform import Rotation

from assemlm.config import DecompositionConfig, Params
from assemlm.sim.checks import Tolerances, check_placement
from assemlm.sim.convex import ConvexCache
from assemlm.sim.scene import StepScene
from assemlm.sim.screw import Screw, fit_screw

ISOLATION = Params().sim.screw_isolation
SCALE_M = 0.05
#: The rod: a disc of radius 0.25 centred 0.08 off the z axis, extruded 1 unit along z while
#: turning ``twist`` degrees about it, so a thread of lead 360 / twist units.
ROD_RADIUS, ROD_OFFSET = 0.25, 0.08


def to_trimesh(solid: Manifold) -> trimesh.Trimesh:
    mesh = solid.to_mesh()
    return trimesh.Trimesh(np.asarray(mesh.vert_properties)[:, :3], np.asarray(mesh.tri_verts))


def rod(twist_deg: float) -> Manifold:
    disc = CrossSection.circle(ROD_RADIUS, 48).translate((ROD_OFFSET, 0.0))
    return Manifold.extrude(disc, 1.0, n_divisions=48, twist_degrees=twist_deg)


def side(mesh: trimesh.Trimesh) -> tuple[np.ndarray, np.ndarray]:
    """Face centres and normals of the rod's side (the end caps left out)."""
    keep = np.abs(mesh.face_normals[:, 2]) < 0.99
    return mesh.triangles_center[keep], mesh.face_normals[keep]


def helicoid(lead: float, count: int = 400, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Points and unit normals of the rod's side, exactly: the disc's rim ``q(a) = (e + r cos a,
    r sin a)`` turned by ``2 pi s / lead`` about z at height ``s``."""
    a, s = np.random.default_rng(seed).uniform((0.0, 0.0), (2 * np.pi, 1.0), size=(count, 2)).T
    k = 2 * np.pi / lead
    q = np.stack([ROD_OFFSET + ROD_RADIUS * np.cos(a), ROD_RADIUS * np.sin(a)], axis=1)
    dq = np.stack([-ROD_RADIUS * np.sin(a), ROD_RADIUS * np.cos(a)], axis=1)

    def turned(v):  # Rz(k s) v, per point
        c, n = np.cos(k * s), np.sin(k * s)
        return np.stack([c * v[:, 0] - n * v[:, 1], n * v[:, 0] + c * v[:, 1]], axis=1)

    points = np.column_stack([turned(q), s])
    d_a = np.column_stack([turned(dq), np.zeros_like(s)])
    d_s = np.column_stack([k * turned(np.stack([-q[:, 1], q[:, 0]], axis=1)), np.ones_like(s)])
    normals = np.cross(d_a, d_s)
    return points, normals / np.linalg.norm(normals, axis=1, keepdims=True)


@pytest.mark.parametrize("lead", [1.0, -1.0, 2.5, 0.2])
def test_a_helicoid_gives_its_axis_and_lead(lead):
    screw = fit_screw(*helicoid(lead), ISOLATION)
    assert screw is not None
    assert abs(screw.axis[2]) == pytest.approx(1.0, abs=1e-9)  # the z axis ...
    assert np.linalg.norm(screw.point[:2]) < 1e-9  # ... through the origin
    assert screw.lead_m == pytest.approx(lead, rel=1e-9)  # its sign the handedness, whichever way the axis points


def test_the_rods_mesh_gives_its_lead_within_its_facets():
    screw = fit_screw(*side(to_trimesh(rod(360.0))), ISOLATION)
    assert screw is not None and screw.lead_m == pytest.approx(1.0, rel=0.01)


def cylinder_side() -> tuple[np.ndarray, np.ndarray]:
    return side(trimesh.creation.cylinder(radius=0.3, height=1.0, sections=64))


def plane() -> tuple[np.ndarray, np.ndarray]:
    top = trimesh.creation.box(extents=(1.0, 1.0, 0.1)).subdivide().subdivide().subdivide()
    up = top.face_normals[:, 2] > 0.99
    return top.triangles_center[up], top.face_normals[up]


def sphere() -> tuple[np.ndarray, np.ndarray]:
    ball = trimesh.creation.icosphere(subdivisions=3)
    return ball.triangles_center, ball.face_normals


@pytest.mark.parametrize("surface", [cylinder_side, plane, sphere], ids=["peg", "face", "ball"])
def test_surfaces_with_more_than_one_sliding_motion_name_no_screw(surface):
    """A peg slides along its axis and turns about it, a face slides two ways and turns, a
    ball turns about every axis."""
    centres, normals = surface()
    assert len(centres) >= 30
    assert fit_screw(centres, normals, ISOLATION) is None


def test_too_few_points_name_no_screw():
    centres, normals = side(to_trimesh(rod(360.0)))
    assert fit_screw(centres[:29], normals[:29], ISOLATION) is None


def test_screw_moves_round_trip_and_a_lead_is_a_full_turn():
    screw = Screw(axis=np.array([0.0, 0.0, 1.0]), point=np.array([0.1, -0.2, 0.0]), pitch_m=0.01 / (2 * np.pi))
    position, rotation = np.array([0.3, 0.1, 0.5]), Rotation.from_rotvec([0.2, -0.4, 0.1]).as_matrix()
    there = screw.moved(position, rotation, 0.004)
    back = screw.moved(*there, -0.004)
    assert np.allclose(back[0], position, atol=1e-12) and np.allclose(back[1], rotation, atol=1e-12)
    turned = screw.moved(position, rotation, screw.lead_m)
    assert np.allclose(turned[0], position + [0.0, 0.0, 0.01], atol=1e-12)
    assert np.allclose(turned[1], rotation, atol=1e-12)
    assert screw.turn_deg(0.005) == pytest.approx(180.0)
    # a quarter turn about the axis through (0.1, -0.2): (0.3, 0.1) - (0.1, -0.2) = (0.2, 0.3) -> (-0.3, 0.2)
    quarter = screw.moved(position, rotation, screw.lead_m / 4)[0]
    assert np.allclose(quarter, [0.1 - 0.3, -0.2 + 0.2, 0.5 + 0.0025], atol=1e-12)


@pytest.fixture(scope="module")
def threaded(tmp_path_factory):
    """A threaded rod (lead 1 unit) in its nut (a block with the rod's shape cut through it, no
    clearance), and the decomposition cache."""
    thread = rod(360.0)
    nut = Manifold.cube((1.0, 1.0, 0.5), center=True).translate((0.0, 0.0, 0.5)) - thread
    return to_trimesh(nut), to_trimesh(thread), ConvexCache(tmp_path_factory.mktemp("convex"), DecompositionConfig())


def check_rod(threaded, cfg):
    nut, thread, cache = threaded
    with StepScene([nut], thread, cache, SCALE_M, cfg) as scene:
        return check_placement(scene, np.eye(3), np.zeros(3), Tolerances.for_object(cfg, SCALE_M, "daily"))


def test_a_threaded_rod_goes_in_screwed(threaded):
    result = check_rod(threaded, Params().sim)
    assert result.passed, result
    assert result.approach == "screw" and result.insertion == "reached"
    assert result.screw_lead_m == pytest.approx(1.0 * SCALE_M, rel=0.01)


def test_without_screwing_the_threaded_rod_cannot_go_in(threaded):
    no_thread_found = Params().sim.model_copy(update={"screw_isolation": 1e-9})
    result = check_rod(threaded, no_thread_found)
    assert {"approach_blocked", "insertion_jammed"} & set(result.reasons), result
    assert np.isnan(result.screw_lead_m)
