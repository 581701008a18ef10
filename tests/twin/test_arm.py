"""The arm in pybullet: it follows a trajectory to the commanded pose and carries a grasped part."""

from __future__ import annotations

import numpy as np
import pybullet as pb
import pytest

from assemlm.twin.arm import Arm, write_urdf
from assemlm.twin.rizon import HOME_Q, solve_ik, tcp_pose
from assemlm.twin.trajectory import joint_move, line_waypoints, through

DT = 1 / 240


@pytest.fixture()
def world(tmp_path):
    client = pb.connect(pb.DIRECT)
    pb.setGravity(0, 0, -9.81, physicsClientId=client)
    pb.setPhysicsEngineParameter(fixedTimeStep=DT, physicsClientId=client)
    yield client, Arm(client, write_urdf(tmp_path))
    pb.disconnect(client)


def test_the_arm_follows_a_move_to_the_commanded_pose(world):
    _, arm = world
    goal = tcp_pose(HOME_Q)
    goal[:3, 3] += (0.1, 0.15, 0.05)
    q = solve_ik(goal)
    arm.follow(joint_move(arm.q(), q, DT), settle_steps=240)
    assert np.linalg.norm(arm.tcp()[:3, 3] - goal[:3, 3]) < 1e-3


def test_a_grasped_part_rides_with_the_tcp(world):
    client, arm = world
    start = arm.tcp()
    box = pb.createMultiBody(
        0.2,
        pb.createCollisionShape(pb.GEOM_BOX, halfExtents=[0.02] * 3, physicsClientId=client),
        basePosition=(start[:3, 3] - (0, 0, 0.02)).tolist(),
        physicsClientId=client,
    )
    arm.grasp(box)
    relative = np.linalg.inv(arm.tcp()) @ _pose(client, box)
    goal = start.copy()
    goal[:3, 3] += (0.0, 0.0, 0.1)
    arm.follow(through(line_waypoints(arm.q(), start, goal), DT), settle_steps=120)
    np.testing.assert_allclose(np.linalg.inv(arm.tcp()) @ _pose(client, box), relative, atol=1e-3)
    assert arm.tcp()[2, 3] == pytest.approx(goal[2, 3], abs=1e-3)
    arm.release()
    arm.follow(np.array([arm.q()]), settle_steps=60)
    assert _pose(client, box)[2, 3] < goal[2, 3] - 0.03  # released: it falls


def _pose(client: int, body: int) -> np.ndarray:
    position, quaternion = pb.getBasePositionAndOrientation(body, physicsClientId=client)
    T = np.eye(4)
    T[:3, :3] = np.reshape(pb.getMatrixFromQuaternion(quaternion), (3, 3))
    T[:3, 3] = position
    return T
