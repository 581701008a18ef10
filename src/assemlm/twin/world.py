"""The twin's pybullet world: a table (the ground plane, z = 0), the Rizon 4s beside it and
a task's parts as dynamic bodies (convex pieces from :mod:`assemlm.sim.convex`: the task sets'
slabs, baskets, strips and pegs are axis-layered, so their pieces are exact and the paper's
clearances survive), in the task frame (metres; the assembled object stands at the origin).

A part's pose is the rigid motion of its assembled mesh (4, 4; the identity: assembled);
pybullet's body frame sits at the part's centre of mass, which :meth:`TwinWorld.pose` and
:meth:`TwinWorld.place` convert.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

from assemlm.bullet import pb
from assemlm.config import SimConfig
from assemlm.sim.convex import ConvexCache
from assemlm.sim.scene import PybulletWorld, quaternion_xyzw, rotation_matrix
from assemlm.twin.arm import Arm, write_urdf

#: The arm's base in the task frame (m): the home TCP lands a few centimetres from the object.
ARM_BASE = (-0.6, 0.1, 0.0)
COLOURS = (
    (0.62, 0.62, 0.62, 1.0),
    (0.2, 0.5, 0.9, 1.0),
    (0.9, 0.55, 0.2, 1.0),
    (0.3, 0.75, 0.4, 1.0),
    (0.8, 0.3, 0.6, 1.0),
)


class TwinWorld(PybulletWorld):
    """A context manager over one pybullet DIRECT client holding the table and the arm; parts
    (``meshes``: metres, assembled) enter with :meth:`add` (a step's moving part enters when
    the step starts)."""

    def __init__(self, meshes: list[trimesh.Trimesh], cache: ConvexCache, cfg: SimConfig, urdf_dir: Path):
        self.cfg, self.meshes, self.cache = cfg, meshes, cache
        self.bodies: dict[int, int] = {}
        self.coms: dict[int, np.ndarray] = {}
        self.client = pb.connect(pb.DIRECT)
        try:
            self.call(pb.setGravity, 0.0, 0.0, -9.81)
            self.call(
                pb.setPhysicsEngineParameter,
                fixedTimeStep=cfg.time_step_s,
                numSolverIterations=cfg.solver_iterations,
                deterministicOverlappingPairs=1,
                contactSlop=cfg.contact_slop_m,
            )
            self.table = self.call(pb.createMultiBody, 0, self.call(pb.createCollisionShape, pb.GEOM_PLANE))
            self.arm = Arm(self.client, write_urdf(urdf_dir), ARM_BASE)
        except BaseException:
            pb.disconnect(self.client)
            raise

    def add(self, part: int, T: np.ndarray | None = None) -> None:
        """Part ``part`` enters at pose ``T`` (default: assembled), at rest."""
        mesh = self.meshes[part]
        decomposition = self.cache.get(mesh)
        com = decomposition.centroid
        shape = self.call(
            pb.createCollisionShape,
            pb.GEOM_MESH,
            fileName=str(decomposition.path),
            collisionFramePosition=(-com).tolist(),
        )
        # the exact surface, drawn: the depth cameras and the pictures see it
        visual = self.call(
            pb.createVisualShape,
            pb.GEOM_MESH,
            vertices=np.asarray(mesh.vertices).tolist(),
            indices=np.asarray(mesh.faces).reshape(-1).tolist(),
            rgbaColor=list(COLOURS[part % len(COLOURS)]),
            visualFramePosition=(-com).tolist(),
        )
        mass = max(decomposition.volume * self.cfg.density_kg_m3, 1e-4)
        body = self.call(pb.createMultiBody, mass, shape, visual, com.tolist())
        self.call(
            pb.changeDynamics, body, -1, lateralFriction=self.cfg.friction, collisionMargin=self.cfg.collision_margin_m
        )
        self.bodies[part], self.coms[part] = body, com
        if T is not None:
            self.place(part, T)

    # ------------------------------------------------------------------ part poses
    def pose(self, part: int) -> np.ndarray:
        """(4, 4) the part's pose (the motion of its assembled mesh)."""
        position, quaternion = self.call(pb.getBasePositionAndOrientation, self.bodies[part])
        T = np.eye(4)
        T[:3, :3] = rotation_matrix(quaternion)
        T[:3, 3] = np.asarray(position) - T[:3, :3] @ self.coms[part]
        return T

    def place(self, part: int, T: np.ndarray) -> None:
        """Put the part at pose ``T`` (4, 4), at rest."""
        position = T[:3, :3] @ self.coms[part] + T[:3, 3]
        self.call(pb.resetBasePositionAndOrientation, self.bodies[part], position.tolist(), quaternion_xyzw(T[:3, :3]))
        self.call(pb.resetBaseVelocity, self.bodies[part], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])

    def hold(self, part: int, held: bool) -> None:
        """While held the part does not collide with the gripper (the grasp constraint holds it)."""
        for link in self.arm.gripper_links:
            self.call(pb.setCollisionFilterPair, self.arm.body, self.bodies[part], link, -1, int(not held))
