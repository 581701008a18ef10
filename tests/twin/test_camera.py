"""The twin's simulated depth cameras: pixels land on the surfaces pybullet drew, the clouds
are split by part, the lift is taken off, and a part no camera sees is a clear error."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from assemlm.config import SimConfig, TwinConfig
from assemlm.sim.convex import ConvexCache
from assemlm.twin.camera import DepthCamera, depth_clouds, depth_points, ring_cameras, task_cameras
from assemlm.twin.tasks import TASKS
from assemlm.twin.trial import observed_clouds
from assemlm.twin.world import TwinWorld


def surface_distance(mesh: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    """(N,) exact distance (m) of each point to the mesh's surface (every point against every
    triangle: small meshes)."""
    triangles = np.repeat(mesh.triangles[None], len(points), axis=0).reshape(-1, 3, 3)
    queries = np.repeat(points, len(mesh.triangles), axis=0)
    closest = trimesh.triangles.closest_point(triangles, queries)
    return np.linalg.norm(closest - queries, axis=1).reshape(len(points), -1).min(axis=1)


@pytest.fixture
def plug_world(tmp_path):
    cfg, task = SimConfig(), TASKS["insert_plug"]()
    with TwinWorld(
        [m for _, m in task.parts], ConvexCache(tmp_path / "convex", cfg.decomposition), cfg, tmp_path / "urdf"
    ) as world:
        yield cfg, task, world


def lifted(dx: float, dz: float) -> np.ndarray:
    T = np.eye(4)
    T[0, 3], T[2, 3] = dx, dz
    return T


def test_pixels_unproject_onto_the_planes_pybullet_drew(plug_world):
    _, _, world = plug_world
    camera = ring_cameras(np.array([0.0, 0.0, 0.0]), 0.1, 1, 64)[0]
    points, body = depth_points(world, camera, 0.0, np.random.default_rng(0))
    table = points[body == world.table]
    assert len(table) > 1000 and np.abs(table[:, 2]).max() < 1e-5
    world.add(0)  # the power strip: a box whose +x end face the camera sees
    strip = task_mesh_x_max(world)
    points, body = depth_points(
        world, DepthCamera((0.5, 0.05, 0.02), (0.0, 0.0, 0.02), 64), 0.0, np.random.default_rng(0)
    )
    end = points[(body == world.bodies[0]) & (points[:, 0] > strip - 1e-3)]
    assert len(end) > 20 and np.abs(end[:, 0] - strip).max() < 1e-5


def task_mesh_x_max(world: TwinWorld) -> float:
    return float(world.meshes[0].vertices[:, 0].max())


def test_noiseless_clouds_lie_on_each_part_and_the_lift_is_taken_off(plug_world):
    cfg, task, world = plug_world
    world.add(0)
    held, displaced = lifted(0.01, 0.05), lifted(0.01, 0.0)
    world.add(1, held)
    twin = cfg.twin.model_copy(update={"depth_noise_m": 0.0})
    fixed, moving = depth_clouds(world, 1, task_cameras(task, twin), 0.0, 256, 0, "here")
    assert fixed.shape == moving.shape == (256, 3)
    assert np.percentile(surface_distance(task.parts[0][1], fixed), 99) < 1e-4
    assert np.percentile(surface_distance(task.parts[1][1].copy().apply_transform(held), moving), 99) < 1e-4
    cfg = cfg.model_copy(update={"twin": twin})
    _, observed = observed_clouds(world, task, 1, displaced, cfg, 256, 0, "here")
    moved = task.parts[1][1].copy().apply_transform(displaced)
    assert np.percentile(surface_distance(moved, observed), 99) < 1e-4


def test_range_noise_has_its_standard_deviation(plug_world):
    cfg, task, world = plug_world
    world.add(0)
    camera = task_cameras(task, cfg.twin)[0]
    clean, body = depth_points(world, camera, 0.0, np.random.default_rng(0))
    noisy, _ = depth_points(world, camera, 0.002, np.random.default_rng(0))
    shift = np.linalg.norm(noisy - clean, axis=1)[body == world.bodies[0]]
    assert shift.std() == pytest.approx(0.002 * np.sqrt(1 - 2 / np.pi), rel=0.1)  # |N(0, s)|


def test_mesh_clouds_are_sampled_at_the_displaced_pose(plug_world):
    cfg, task, world = plug_world
    world.add(0)
    world.add(1, lifted(0.0, 0.05))
    cfg = cfg.model_copy(update={"twin": TwinConfig(clouds="mesh")})
    displaced = lifted(0.02, 0.0)
    _, moving = observed_clouds(world, task, 1, displaced, cfg, 128, 0, "here")
    assert surface_distance(task.parts[1][1].copy().apply_transform(displaced), moving).max() < 1e-3


def test_a_part_no_camera_sees_is_a_clear_error(plug_world):
    cfg, task, world = plug_world
    world.add(0)
    world.add(1, lifted(0.0, 20.0))  # far above every camera's view
    with pytest.raises(ValueError, match="insert_plug: seed 3, step 0: the depth cameras see no point of the held"):
        depth_clouds(world, 1, task_cameras(task, cfg.twin), 0.0, 64, 0, "insert_plug: seed 3, step 0")
