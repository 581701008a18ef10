"""Trajectories: end points exact, joint velocities within the limits, TCP lines straight."""

from __future__ import annotations

import numpy as np

from assemlm.twin.rizon import HOME_Q, LOWER, UPPER, VELOCITY, tcp_pose
from assemlm.twin.trajectory import joint_move, line_waypoints, through

DT = 1 / 240


def test_joint_move_ends_exactly_and_keeps_within_the_velocity_share():
    q1 = np.random.default_rng(0).uniform(LOWER, UPPER)
    path = joint_move(HOME_Q, q1, DT, speed=0.5)
    np.testing.assert_array_equal(path[0], HOME_Q)
    np.testing.assert_allclose(path[-1], q1, atol=1e-12)
    velocity = np.abs(np.diff(path, axis=0)) / DT
    assert np.all(velocity <= 0.5 * VELOCITY * (1 + 1e-6))
    assert (velocity.max(axis=0) / (0.5 * VELOCITY)).max() > 0.95  # the slowest joint sets the pace


def test_a_descent_is_a_straight_tcp_line_within_the_limits():
    start = tcp_pose(HOME_Q)
    goal = start.copy()
    goal[:3, 3] += (0.05, -0.03, -0.1)
    waypoints = line_waypoints(HOME_Q, start, goal, step_m=0.005)
    assert waypoints is not None and len(waypoints) >= 24
    path = through(waypoints, DT, speed=0.5)
    assert np.all(np.abs(np.diff(path, axis=0)) / DT <= 0.5 * VELOCITY * (1 + 1e-6))
    direction = (goal[:3, 3] - start[:3, 3]) / np.linalg.norm(goal[:3, 3] - start[:3, 3])
    for q in path[:: max(1, len(path) // 50)]:
        offset = tcp_pose(q)[:3, 3] - start[:3, 3]
        assert np.linalg.norm(offset - (offset @ direction) * direction) < 5e-4  # chords of a straight line
    np.testing.assert_allclose(tcp_pose(path[-1])[:3, 3], goal[:3, 3], atol=1e-4)


def test_a_line_out_of_reach_is_refused():
    start = tcp_pose(HOME_Q)
    goal = start.copy()
    goal[:3, 3] += (1.5, 0.0, 0.0)
    assert line_waypoints(HOME_Q, start, goal) is None
