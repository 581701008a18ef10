"""One assembly step's scene in pybullet (DESIGN 12): headless (DIRECT), in metres, z up.

The object's canonical frame is scaled by ``scale_m``: the parts assembled before the step
are static bodies (mass 0) with their exact surfaces (concave triangle meshes: holes, slots
and compartments stay open) when they have at most ``sim.exact_static_faces`` triangles, and
as their convex pieces otherwise (``sim.static_shapes: convex``, the default: real CAD meshes
of 10^4 triangles make contacts 10 to 100 times slower; ``mesh``: exact surfaces always). An
exact surface does not see a part wholly inside it (the moving part then fails
``no_contact``, not ``penetration``); a ground plane lies at z = 0 (the object's lowest point, DESIGN 3.1), and the
moving part is one dynamic body from its convex decomposition (:mod:`assemlm.sim.convex`),
with its frame at its centre of mass and its mass from the hulls' volume and
``sim.density_kg_m3``. Poses of
the moving part are canonical rigid motions ``P -> P @ Q.T + c`` of its assembled mesh (the
label is ``(I, 0)``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import trimesh
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from assemlm.bullet import pb
from assemlm.config import SimConfig
from assemlm.sim.convex import ConvexCache

GREY = (0.62, 0.62, 0.62, 1.0)
BLUE = (0.2, 0.5, 0.9, 1.0)
#: The mean contact normal names a direction only when at least this long (unit normals).
CONSISTENT_NORMALS = 0.3
#: First radius (m) of a nearest-distance query, which grows fourfold up to its search radius.
NEAREST_START_M = 1e-4


def canonical_placement(
    R: np.ndarray, t: np.ndarray, A_f: np.ndarray, b_f: np.ndarray, A_m: np.ndarray, b_m: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The rigid motion ``(Q (3, 3), c (3,))`` of the moving part's canonical (assembled) mesh
    that a pose ``(R, t)`` in the fixed input frame stands for: the moving input cloud placed
    by the pose, ``X_m @ R.T + t``, taken back through the fixed part's perturbation
    (``to_canonical``, DESIGN 3.5 and 12), as a map of canonical points ``P -> P @ Q.T + c``:
    ``Q = A_f^T R A_m``, ``c = A_f^T (R b_m + t - b_f)``. The label gives ``(I, 0)`` exactly."""
    R, A_f, A_m = (np.asarray(a, dtype=np.float64) for a in (R, A_f, A_m))
    t, b_f, b_m = (np.asarray(a, dtype=np.float64) for a in (t, b_f, b_m))
    return A_f.T @ R @ A_m, A_f.T @ (R @ b_m + t - b_f)


def object_scale(scale_m: float | None, cfg: SimConfig) -> float:
    """Metres per canonical unit; ``sim.unitless_scale_m`` for sources without a unit."""
    return scale_m if scale_m is not None else cfg.unitless_scale_m


def quaternion_xyzw(Q: np.ndarray) -> list[float]:
    """pybullet's (x, y, z, w) quaternion of a rotation matrix (3, 3)."""
    return Rotation.from_matrix(np.asarray(Q, dtype=np.float64)).as_quat().tolist()


def rotation_matrix(quaternion: Sequence[float]) -> np.ndarray:
    """(3, 3) rotation of a pybullet (x, y, z, w) quaternion."""
    return Rotation.from_quat(np.asarray(quaternion, dtype=np.float64)).as_matrix()


class PybulletWorld:
    """One pybullet DIRECT connection (``client``); a context manager that disconnects on exit."""

    client: int | None = None

    def call(self, fn, *args, **kwargs):
        """``fn(*args, **kwargs)`` of pybullet on this world's client."""
        return fn(*args, **kwargs, physicsClientId=self.client)

    def close(self) -> None:
        if self.client is not None and pb.isConnected(self.client):
            pb.disconnect(self.client)
        self.client = None

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class StepScene(PybulletWorld):
    """A pybullet world of one step; a context manager that disconnects on exit.

    ``fixed`` are the assembled parts' meshes, ``moving`` the moving part's (canonical units);
    decompositions come from ``cache``. With ``visuals`` the meshes are drawn for pictures
    (grey; the moving part blue until recoloured)."""

    def __init__(
        self,
        fixed: Sequence[trimesh.Trimesh],
        moving: trimesh.Trimesh,
        cache: ConvexCache,
        scale_m: float,
        cfg: SimConfig,
        visuals: bool = False,
    ):
        self.cfg = cfg
        self.scale = float(scale_m)
        self._fixed_meshes, self._moving_mesh = list(fixed), moving
        self._fixed_tree: cKDTree | None = None
        self.client = pb.connect(pb.DIRECT)
        try:
            self._build(fixed, moving, cache, visuals)
        except BaseException:
            pb.disconnect(self.client)
            raise

    def _build(self, fixed, moving, cache, visuals) -> None:
        cfg, s = self.cfg, self.scale
        self.call(pb.setGravity, 0.0, 0.0, -9.81)
        self.call(
            pb.setPhysicsEngineParameter,
            fixedTimeStep=cfg.time_step_s,
            numSolverIterations=cfg.solver_iterations,
            deterministicOverlappingPairs=1,
            contactSlop=cfg.contact_slop_m,
        )
        plane = self.call(pb.createCollisionShape, pb.GEOM_PLANE)
        self.ground = self.call(pb.createMultiBody, 0, plane)
        self.static: list[int] = []
        for mesh in fixed:
            if cfg.static_shapes == "convex" and len(mesh.faces) > cfg.exact_static_faces:
                shape = self.call(
                    pb.createCollisionShape, pb.GEOM_MESH, fileName=str(cache.get(mesh).path), meshScale=[s] * 3
                )
            else:
                shape = self.call(
                    pb.createCollisionShape,
                    pb.GEOM_MESH,
                    vertices=(np.asarray(mesh.vertices) * s).tolist(),
                    indices=np.asarray(mesh.faces).reshape(-1).tolist(),
                    flags=pb.GEOM_FORCE_CONCAVE_TRIMESH,
                )
            self.static.append(self.call(pb.createMultiBody, 0, shape, self._visual(mesh, GREY) if visuals else -1))
        decomposition = cache.get(moving)
        self.com = decomposition.centroid  # canonical units
        self.mass = max(decomposition.volume * s**3 * cfg.density_kg_m3, 1e-6)
        offset = (-self.com * s).tolist()
        shape = self.call(
            pb.createCollisionShape,
            pb.GEOM_MESH,
            fileName=str(decomposition.path),
            meshScale=[s] * 3,
            collisionFramePosition=offset,
        )
        visual = self._visual(moving, BLUE, offset) if visuals else -1
        self.moving = self.call(pb.createMultiBody, self.mass, shape, visual)
        for body in (self.ground, *self.static, self.moving):
            self.call(pb.changeDynamics, body, -1, lateralFriction=cfg.friction, collisionMargin=cfg.collision_margin_m)
        self._state = self.call(pb.saveState)

    def reset(self) -> None:
        """Back to the state just after building (bodies, contacts, solver caches), so that
        each placement's checks start alike whatever ran before."""
        self.call(pb.restoreState, self._state)

    def _visual(self, mesh: trimesh.Trimesh, rgba, offset=(0.0, 0.0, 0.0)) -> int:
        return self.call(
            pb.createVisualShape,
            pb.GEOM_MESH,
            vertices=(np.asarray(mesh.vertices) * self.scale).tolist(),
            indices=np.asarray(mesh.faces).reshape(-1).tolist(),
            rgbaColor=list(rgba),
            visualFramePosition=list(offset),
        )

    # ------------------------------------------------------------------ poses (metres)
    def placement(self, Q: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, list[float]]:
        """World position (m) of the moving part's centre of mass and its quaternion when its
        canonical mesh is moved by ``P -> P @ Q.T + c``."""
        return (np.asarray(Q) @ self.com + np.asarray(c)) * self.scale, quaternion_xyzw(Q)

    def put(self, position: Sequence[float], quaternion: Sequence[float]) -> None:
        """Move the part there and stop it."""
        self.call(pb.resetBasePositionAndOrientation, self.moving, list(position), list(quaternion))
        self.call(pb.resetBaseVelocity, self.moving, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])

    def pose(self) -> tuple[np.ndarray, list[float]]:
        position, quaternion = self.call(pb.getBasePositionAndOrientation, self.moving)
        return np.asarray(position), list(quaternion)

    def step(self, count: int) -> None:
        for _ in range(count):
            self.call(pb.stepSimulation)

    # ------------------------------------------------------------------ queries (metres)
    def distances(self, search_m: float) -> tuple[float, float]:
        """``(ground, fixed)``: the smallest signed distance (m; negative: overlap) from the
        moving part to the ground and to any assembled part, each ``inf`` when nothing is
        within ``search_m``."""

        return self._nearest(self.ground, search_m), self.fixed_distance(search_m)

    def fixed_distance(self, search_m: float) -> float:
        """The smallest signed distance (m) from the moving part to any assembled part (``inf``
        when none is within ``search_m``)."""
        return min((self._nearest(body, search_m) for body in self.static), default=np.inf)

    def _nearest(self, body: int, search_m: float) -> float:
        """The smallest signed distance (m) to ``body`` within ``search_m`` (``inf`` beyond).

        pybullet returns every pair of child shapes (hulls, triangles) within the query
        radius: a cap of 250 prisms on a bottle's triangle mesh gives 15,000 pairs within
        3 mm, and within 10 mm enough to crash pybullet. So the radius starts at
        :data:`NEAREST_START_M` and grows fourfold; the first radius that holds any pair holds
        the nearest one, so the distance is the one the full radius gives."""
        radius = min(NEAREST_START_M, search_m)
        while True:
            points = self.call(pb.getClosestPoints, self.moving, body, radius)
            if points or radius >= search_m:
                return min((p[8] for p in points), default=np.inf)
            radius = min(4 * radius, search_m)

    def closest(self, body: int, search_m: float) -> list[tuple[float, np.ndarray]]:
        """``(distance m, normal)`` of each closest point pair between the moving part and
        ``body`` within ``search_m``; the normal points from ``body`` to the moving part."""
        points = self.call(pb.getClosestPoints, self.moving, body, search_m)
        return [(p[8], np.asarray(p[7])) for p in points]

    def contact_normal(self, within_m: float) -> np.ndarray | None:
        """Unit mean of the normals (from the ground and the assembled parts to the moving
        part) of the point pairs closer than ``within_m``; None when there are none."""
        normals = [n for b in (self.ground, *self.static) for d, n in self.closest(b, within_m) if d <= within_m]
        if not normals:
            return None
        mean = np.mean(normals, axis=0)
        norm = np.linalg.norm(mean)
        # Normals that mostly cancel (a part held between faces) name no direction.
        return mean / norm if norm > CONSISTENT_NORMALS else None

    def contact_surface(self, Q: np.ndarray, c: np.ndarray, within_m: float) -> tuple[np.ndarray, np.ndarray]:
        """The moving part's surface where it touches the assembled parts when placed by
        ``P -> P @ Q.T + c``, from the exact meshes (not the hulls): its vertices (m, world)
        within ``within_m`` of an assembled part's vertex, and their unit normals, (n, 3) each.
        Nearest vertices stand in for nearest surface points: the meshes a thread is modelled
        with are dense."""
        if not self._fixed_meshes:
            return np.empty((0, 3)), np.empty((0, 3))
        if self._fixed_tree is None:
            self._fixed_tree = cKDTree(np.concatenate([np.asarray(m.vertices) for m in self._fixed_meshes]))
        Q = np.asarray(Q, dtype=np.float64)
        points = np.asarray(self._moving_mesh.vertices) @ Q.T + np.asarray(c)
        distance, _ = self._fixed_tree.query(points, distance_upper_bound=within_m / self.scale)
        near = np.isfinite(distance)
        return points[near] * self.scale, np.asarray(self._moving_mesh.vertex_normals)[near] @ Q.T

    def set_gravity(self, direction: np.ndarray) -> None:
        """Gravity of 9.81 m/s² along the unit vector ``direction``."""
        self.call(pb.setGravity, *(9.81 * np.asarray(direction, dtype=np.float64)).tolist())

    def collide_with_ground(self, enabled: bool) -> None:
        """Whether the moving part collides with the ground plane."""
        self.call(pb.setCollisionFilterPair, self.moving, self.ground, -1, -1, int(enabled))

    def set_friction(self, friction: float) -> None:
        for body in (self.ground, *self.static, self.moving):
            self.call(pb.changeDynamics, body, -1, lateralFriction=friction)

    def touching(self) -> list[int]:
        """Indices (in ``fixed``) of the assembled parts the moving part touches after the last
        simulation step."""
        return sorted(
            {self.static.index(p[2]) for p in self.call(pb.getContactPoints, self.moving) if p[2] in self.static}
        )
