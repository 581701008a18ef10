"""Rizon 4s kinematics: the numpy FK against DESIGN 8's table by hand, the URDF in pybullet
against the FK, and IK by FK."""

from __future__ import annotations

import numpy as np
import pybullet as pb
import pytest
from scipy.spatial.transform import Rotation

from assemlm.twin.rizon import (
    HOME_Q,
    JOINTS,
    LOWER,
    TCP_OFFSET,
    UPPER,
    flange_pose,
    jacobian,
    solve_ik,
    tcp_pose,
    urdf_text,
    within_limits,
)


def test_flange_at_zero_angles_by_hand():
    # z: the seven joint heights; x, y: joints 1 and 3 turn their children half a turn about
    # z (x, y flipped) until joint 4's half turn undoes it, joint 5's flips them again; joint
    # 7's pitch lays the flange's 0.124 m along +x
    x = 0.02 - 0.02 + 0.015 + 0.124  # joints 4 (flipped), 5, 7 (flipped), flange
    y = -0.03 - 0.035 + 0.03 + 0.025 - 0.03 - 0.073  # joints 2, 3, 4 (flipped), 5, 6, 7 (flipped)
    z = 0.155 + 0.21 + 0.205 + 0.19 + 0.195 + 0.19 + 0.11
    T = flange_pose(np.zeros(7))
    np.testing.assert_allclose(T[:3, 3], (x, y, z), atol=1e-12)
    np.testing.assert_allclose(T[:3, 3], (0.139, -0.113, 1.255), atol=1e-12)
    np.testing.assert_allclose(T[:3, 2], (1, 0, 0), atol=1e-12)  # the flange faces +x


def test_home_pose_points_the_tool_down():
    T = tcp_pose(HOME_Q)
    np.testing.assert_allclose(T[:3, 2], (0, 0, -1), atol=1e-5)
    np.testing.assert_allclose(flange_pose(HOME_Q)[:3, 3] - T[:3, 3], (0, 0, TCP_OFFSET), atol=1e-5)


@pytest.fixture(scope="module")
def robot(tmp_path_factory):
    path = tmp_path_factory.mktemp("urdf") / "rizon4s.urdf"
    path.write_text(urdf_text())
    client = pb.connect(pb.DIRECT)
    body = pb.loadURDF(str(path), useFixedBase=True, flags=pb.URDF_USE_INERTIA_FROM_FILE, physicsClientId=client)
    links = {
        pb.getJointInfo(body, i, physicsClientId=client)[12].decode(): i
        for i in range(pb.getNumJoints(body, physicsClientId=client))
    }
    yield client, body, links
    pb.disconnect(client)


def test_urdf_joints_carry_the_table(robot):
    client, body, links = robot
    for k, joint in enumerate(JOINTS):
        info = pb.getJointInfo(body, links[f"link{k + 1}"], physicsClientId=client)
        assert info[1].decode() == f"joint{k + 1}" and info[2] == pb.JOINT_REVOLUTE
        assert (info[8], info[9], info[10], info[11]) == pytest.approx(
            (joint.lower, joint.upper, joint.effort, joint.velocity)
        )
        dynamics = pb.getDynamicsInfo(body, links[f"link{k + 1}"], physicsClientId=client)
        assert dynamics[0] == pytest.approx((3.6, 2.7, 2.4, 2.4, 2.3, 2.2, 1.4)[k])
        # pybullet states the axis in the link's inertial frame
        np.testing.assert_allclose(Rotation.from_quat(dynamics[4]).apply(info[13]), np.eye(3)[joint.axis], atol=1e-6)


@pytest.mark.parametrize("seed", range(5))
def test_urdf_in_pybullet_matches_the_forward_kinematics(robot, seed):
    client, body, links = robot
    q = np.random.default_rng(seed).uniform(LOWER, UPPER)
    for k in range(7):
        pb.resetJointState(body, links[f"link{k + 1}"], q[k], physicsClientId=client)
    for link, expected in (("flange", flange_pose(q)), ("tcp", tcp_pose(q))):
        state = pb.getLinkState(body, links[link], computeForwardKinematics=True, physicsClientId=client)
        np.testing.assert_allclose(state[4], expected[:3, 3], atol=1e-6)
        np.testing.assert_allclose(Rotation.from_quat(state[5]).as_matrix(), expected[:3, :3], atol=1e-6)


def test_jacobian_matches_finite_differences():
    q = np.random.default_rng(3).uniform(LOWER, UPPER)
    J, eps = jacobian(q), 1e-6
    for i in range(7):
        dq = np.zeros(7)
        dq[i] = eps
        Ta, Tb = tcp_pose(q + dq), tcp_pose(q - dq)
        np.testing.assert_allclose((Ta[:3, 3] - Tb[:3, 3]) / (2 * eps), J[:3, i], atol=1e-6)
        rotvec = Rotation.from_matrix(Ta[:3, :3] @ Tb[:3, :3].T).as_rotvec() / (2 * eps)
        np.testing.assert_allclose(rotvec, J[3:, i], atol=1e-6)


@pytest.mark.parametrize("seed", range(10))
def test_ik_reaches_reachable_poses_within_a_millimetre(seed):
    target = tcp_pose(np.random.default_rng(100 + seed).uniform(LOWER, UPPER))
    q = solve_ik(target, seed=seed)
    assert q is not None and within_limits(q)
    T = tcp_pose(q)
    assert np.linalg.norm(T[:3, 3] - target[:3, 3]) < 1e-3
    assert np.degrees(Rotation.from_matrix(T[:3, :3].T @ target[:3, :3]).magnitude()) < 0.1


def test_ik_refuses_an_unreachable_pose():
    target = tcp_pose(HOME_Q)
    target[:3, 3] = (2.0, 0.0, 0.5)
    assert solve_ik(target, restarts=2) is None
