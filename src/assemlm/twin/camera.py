"""The twin's simulated depth cameras: the model's input clouds as a real setup would see them
(``sim.twin.clouds: depth``, the default) — pybullet depth images turned into points, with
range noise, split by the segmentation mask into the standing parts (the fixed cloud) and the
held part (the moving cloud); the arm, the gripper and the table are masked out, and what they
hide is missing.

``sim.twin.depth_cameras`` cameras stand evenly around the object (the first on the +x side,
the arm's opposite), 35 degrees above the horizon, aimed at the object's centre, at the
distance where its bounding sphere fills most of a 40 degree view; each image is
``sim.twin.depth_px`` pixels square. A pixel's depth ``d`` (the range along its ray, m) gets
Gaussian noise of ``sim.twin.depth_noise_m`` standard deviation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from assemlm.bullet import pb
from assemlm.config import TwinConfig
from assemlm.geometry.sampling import fps_points
from assemlm.twin.tasks import Task
from assemlm.twin.world import TwinWorld

FOV_DEG = 40.0
ELEVATION_DEG = 35.0
#: The share of the view's half-width the object's bounding sphere fills.
FILL = 0.75


@dataclass(frozen=True)
class DepthCamera:
    """A pinhole camera in the task frame (m): ``eye`` looking at ``target``, z up."""

    eye: tuple[float, float, float]
    target: tuple[float, float, float]
    px: int
    near: float = 0.01
    far: float = 5.0

    def matrices(self) -> tuple[list[float], list[float]]:
        """pybullet's (view, projection) matrices (16 floats each, column-major)."""
        return (
            pb.computeViewMatrix(self.eye, self.target, [0.0, 0.0, 1.0]),
            pb.computeProjectionMatrixFOV(FOV_DEG, 1.0, self.near, self.far),
        )


def ring_cameras(centre: np.ndarray, radius: float, count: int, px: int) -> list[DepthCamera]:
    """``count`` cameras evenly around the vertical through ``centre`` (3,), aimed at it, far
    enough that a sphere of ``radius`` (m) about it fills :data:`FILL` of the view."""
    distance = radius / (FILL * np.tan(np.radians(FOV_DEG / 2)))
    up = np.radians(ELEVATION_DEG)
    cameras = []
    for k in range(count):
        yaw = 2 * np.pi * k / count
        offset = distance * np.array([np.cos(up) * np.cos(yaw), np.cos(up) * np.sin(yaw), np.sin(up)])
        cameras.append(DepthCamera(tuple(map(float, centre + offset)), tuple(map(float, centre)), px))
    return cameras


def task_cameras(task: Task, twin: TwinConfig) -> list[DepthCamera]:
    """:func:`ring_cameras` about the space the task's parts take, standing or held: the
    assembled object's bounding box raised by ``twin.lift_m`` and its tallest part."""
    vertices = [np.asarray(mesh.vertices) for _, mesh in task.parts]
    low, high = np.min([v.min(0) for v in vertices], axis=0), np.max([v.max(0) for v in vertices], axis=0)
    high[2] += twin.lift_m + max(float(np.ptp(v[:, 2])) for v in vertices)
    return ring_cameras((low + high) / 2, float(np.linalg.norm(high - low)) / 2, twin.depth_cameras, twin.depth_px)


def unproject(depth_buffer: np.ndarray, view: list[float], projection: list[float]) -> np.ndarray:
    """(H, W, 3) the task-frame point (m) of every pixel of an OpenGL depth buffer (H, W) in
    [0, 1] (a pixel at the far plane maps to the far plane). pybullet's TinyRenderer samples the
    pixel of row ``i`` (top down) and column ``j`` at ``(j, H - 1 - i)`` in pixel units from the
    bottom left corner (checked against planes it drew, to 1e-5 m)."""
    h, w = depth_buffer.shape
    V = np.asarray(view, dtype=np.float64).reshape(4, 4).T  # pybullet's matrices are column-major
    P = np.asarray(projection, dtype=np.float64).reshape(4, 4).T
    x = (2 * np.arange(w) / w - 1)[None, :].repeat(h, 0)
    y = (2 * (h - 1 - np.arange(h)) / h - 1)[:, None].repeat(w, 1)
    clip = np.stack([x, y, 2 * depth_buffer - 1, np.ones_like(x)], axis=-1)
    world = clip @ np.linalg.inv(P @ V).T
    return world[..., :3] / world[..., 3:]


def depth_points(
    world: TwinWorld, camera: DepthCamera, noise_m: float, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """``(points (N, 3) m, body (N,) int)``: every pixel that sees a body, its range noised."""
    view, projection = camera.matrices()
    _, _, _, depth, segmentation = world.call(
        pb.getCameraImage, camera.px, camera.px, view, projection, renderer=pb.ER_TINY_RENDERER
    )
    depth = np.asarray(depth, dtype=np.float64).reshape(camera.px, camera.px)
    body = np.asarray(segmentation, dtype=np.int64).reshape(camera.px, camera.px)
    seen = body >= 0
    points = unproject(depth, view, projection)[seen]
    if noise_m > 0 and len(points):
        eye = np.asarray(camera.eye)
        rays = (points - eye) / np.linalg.norm(points - eye, axis=1, keepdims=True)
        points = points + rays * rng.normal(0.0, noise_m, size=(len(points), 1))
    return points, body[seen]


def resample(points: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """(n, 3): farthest-point samples of ``points``, or all of them and random repeats when
    fewer were seen."""
    if len(points) >= n:
        return fps_points(points, n)
    return np.concatenate([points, points[rng.integers(0, len(points), n - len(points))]])


def depth_clouds(
    world: TwinWorld, held: int, cameras: list[DepthCamera], noise_m: float, points: int, seed: int, where: str
) -> tuple[np.ndarray, np.ndarray]:
    """``(fixed (points, 3), moving (points, 3))`` in the task frame (m): what ``cameras`` see of
    the standing parts and of part ``held``; ``where`` names the step in the error raised when
    either is not seen at all."""
    rng = np.random.default_rng(seed)
    seen = [depth_points(world, camera, noise_m, rng) for camera in cameras]
    xyz = np.concatenate([p for p, _ in seen])
    body = np.concatenate([b for _, b in seen])
    held_body = world.bodies[held]
    standing = [b for k, b in world.bodies.items() if k != held]
    clouds = []
    for name, mask in (("standing parts", np.isin(body, standing)), ("held part", body == held_body)):
        if not mask.any():
            raise ValueError(f"{where}: the depth cameras see no point of the {name}")
        clouds.append(resample(xyz[mask], points, rng))
    return clouds[0], clouds[1]
