"""Tests of the robot-log schema, writers and reader (:mod:`assemlm.logs`), and the recordings
they share: a twin-like trial with values that follow from each tick, so that every message
read back can be checked against what was written."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from assemlm.logs import schema
from assemlm.logs.writer import RobotLogWriter

SERIAL = "Rizon4s-062281"
#: The name suffix of a recording per format (the rosbag2 formats are directories).
SUFFIXES = {"rosbag2-mcap": "", "rosbag2-sqlite3": "", "mcap": ".mcap", "ros1": ".bag"}
PERIOD_NS = 16_666_667  # 60 Hz
TRIAL_START = {
    "event": "trial_start",
    "task": "insert_plug",
    "seed": 3,
    "method": "oracle",
    "steps": 1,
    "simulated": True,
}


def recording_path(directory: Path, fmt: str, name: str = "rec") -> Path:
    return directory / f"{name}{SUFFIXES[fmt]}"


def storage_file(path: Path) -> Path:
    """The file that holds a recording's messages (the rosbag2 directory's storage file)."""
    return path if path.is_file() else next(p for p in sorted(path.iterdir()) if p.suffix in (".mcap", ".db3"))


def pose(k: int) -> np.ndarray:
    """A rigid transform (4, 4) that changes with tick ``k``."""
    matrix = np.eye(4)
    matrix[:3, :3] = Rotation.from_rotvec([0.01 * k, 0.3, -0.2]).as_matrix()
    matrix[:3, 3] = [0.4 + 1e-3 * k, -0.1, 0.25]
    return matrix


def tick(k: int) -> dict[str, np.ndarray]:
    """The robot's values at tick ``k``: joints (7,), wrench (6,), gripper (2,)."""
    joints = np.arange(7.0)
    return {
        "q": np.sin(0.1 * k + joints),
        "dq": np.cos(0.1 * k + joints),
        "tau": 0.5 * k - joints,
        "wrench": np.array([k, -k, 0.5, 0.1, 0.2, 0.01 * k]),
        "gripper": np.array([1e-3 * (k % 80), 0.5 * k]),
    }


def write_trial(
    path: Path, fmt: str, ticks: int = 30, start_ns: int = 0, every: int = 1, offset: int = 0, **options
) -> list[tuple[str, int, object]]:
    """A trial of the twin's kind at 60 Hz (ticks ``offset, offset + every, ...`` below ``ticks``):
    joint states, TCP pose, wrench, gripper and robot states per tick; episode events, the input
    clouds, the predicted pose and the manual pictures around them. Returns what was written,
    ``(topic, stamp_ns, value)`` with values as :func:`value_of` gives them back."""
    written: list[tuple[str, int, object]] = []
    with RobotLogWriter(path, SERIAL, fmt, **options) as w:

        def event(stamp: int, data: dict) -> None:
            w.episode(stamp, data)
            written.append((schema.EPISODE, stamp, data))

        if offset == 0:
            event(start_ns, TRIAL_START)
            event(start_ns + 1, {"event": "step_start", "step": 0, "part": "plug", "perturbation": pose(1).tolist()})
            cloud = np.random.default_rng(0).normal(size=(64, 3)).astype(np.float32)
            w.cloud(start_ns + 2, "moving", cloud, "world")
            w.predicted_pose(start_ns + 3, pose(2), "fixed_input")
            w.manual_image(start_ns + 4, "before", b"\x89PNG\r\n\x1a\n-before-")
            written += [
                (schema.MOVING_CLOUD, start_ns + 2, cloud),
                (schema.PREDICTED_POSE, start_ns + 3, pose(2)),
                (schema.MANUAL_BEFORE, start_ns + 4, b"\x89PNG\r\n\x1a\n-before-"),
            ]
        for k in range(offset, ticks, every):
            stamp, values = start_ns + (k + 1) * PERIOD_NS, tick(k)
            w.joint_states(stamp, values["q"], values["dq"], values["tau"])
            w.tcp_pose(stamp, pose(k))
            w.wrench_in_tcp(stamp, values["wrench"][:3], values["wrench"][3:])
            w.gripper(stamp, *values["gripper"])
            w.robot_states(stamp, {"q": values["q"], "tcp_pose": pose(k)})
            written += [
                (schema.JOINT_STATES, stamp, np.stack([values["q"], values["dq"], values["tau"]])),
                (schema.serial_topic(SERIAL, schema.TCP_POSE), stamp, pose(k)),
                (schema.serial_topic(SERIAL, schema.WRENCH_IN_TCP), stamp, values["wrench"]),
                (schema.GRIPPER_JOINT_STATES, stamp, values["gripper"]),
                (schema.serial_topic(SERIAL, schema.ROBOT_STATES), stamp, (values["q"], pose(k))),
            ]
        if offset == 0:
            end = start_ns + (ticks + 1) * PERIOD_NS
            w.manual_image(end, "after", b"\x89PNG\r\n\x1a\n-after-")
            written.append((schema.MANUAL_AFTER, end, b"\x89PNG\r\n\x1a\n-after-"))
            event(
                end + 1,
                {
                    "event": "step_end",
                    "step": 0,
                    "part": "plug",
                    "success": True,
                    "reason": "",
                    "errors": {"position_mm": 0.4},
                },
            )
            event(end + 2, {"event": "trial_end", "success": True, "steps_done": 1})
    return written


def matrix_of(p) -> np.ndarray:
    """A decoded ``geometry_msgs/Pose`` as a matrix (4, 4)."""
    q = p.orientation
    matrix = np.eye(4)
    matrix[:3, :3] = Rotation.from_quat([q.x, q.y, q.z, q.w]).as_matrix()
    matrix[:3, 3] = [p.position.x, p.position.y, p.position.z]
    return matrix


def value_of(topic: str, msg) -> object:
    """A decoded message as :func:`write_trial` lists what it wrote."""
    if topic == schema.JOINT_STATES:
        assert schema.joint_order(msg.name) == list(range(7))
        return np.stack([msg.position, msg.velocity, msg.effort])
    if topic.endswith(schema.ROBOT_STATES):
        tcp = msg.tcp_pose.pose if hasattr(msg.tcp_pose, "pose") else msg.tcp_pose  # stamped from generation 3
        return msg.q, matrix_of(tcp)
    if topic.endswith(schema.WRENCH_IN_TCP):
        w = msg.wrench
        return np.array([w.force.x, w.force.y, w.force.z, w.torque.x, w.torque.y, w.torque.z])
    if topic == schema.GRIPPER_JOINT_STATES:
        return np.array([msg.position[0], msg.effort[0]])
    if topic == schema.EPISODE:
        return json.loads(msg.data)
    if topic == schema.MOVING_CLOUD:
        return np.frombuffer(msg.data.tobytes(), dtype="<f4").reshape(msg.width, 3)
    if topic in (schema.MANUAL_BEFORE, schema.MANUAL_AFTER):
        return msg.data.tobytes()
    return matrix_of(msg.pose)  # the TCP and predicted poses


def assert_same(expected: object, actual: object, where: str) -> None:
    if isinstance(expected, tuple):
        for e, a in zip(expected, actual, strict=True):
            assert_same(e, a, where)
    elif isinstance(expected, np.ndarray):
        assert np.allclose(expected, actual, atol=1e-9), where
    else:
        assert expected == actual, where


def assert_read_back(written: list[tuple[str, int, object]], messages: list) -> None:
    """``messages`` (read) are ``written`` in time order, value by value."""
    stamps = [m.stamp_ns for m in messages]
    assert stamps == sorted(stamps)
    expected = sorted(written, key=lambda w: (w[1], w[0]))
    actual = sorted(messages, key=lambda m: (m.stamp_ns, m.topic))
    assert [(t, s) for t, s, _ in expected] == [(m.topic, m.stamp_ns) for m in actual]
    for (topic, stamp, value), message in zip(expected, actual, strict=True):
        assert_same(value, value_of(topic, message.data), f"{topic} at {stamp}")
