"""One pass over a recording (:func:`assemlm.logs.reader.open_recording`) into the time series a
replay needs (DESIGN 8 topics, matched by suffix): joint angles, the driver's robot states
(joint angles with the flange pose), TCP poses, the wrench in the TCP frame, the gripper's
width, and per step the model's logged inputs (clouds, manuals) and its predicted pose.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from assemlm.logs import schema
from assemlm.logs.reader import open_recording

TOPICS = (schema.JOINT_STATES, schema.ROBOT_STATES, schema.TCP_POSE, schema.WRENCH_IN_TCP,
          schema.GRIPPER_JOINT_STATES, schema.PREDICTED_POSE, schema.FIXED_CLOUD, schema.MOVING_CLOUD,
          schema.MANUAL_BEFORE, schema.MANUAL_AFTER)


def pose_matrix(pose) -> np.ndarray:
    """(4, 4) of a geometry_msgs Pose."""
    p, o = pose.position, pose.orientation
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat([o.x, o.y, o.z, o.w]).as_matrix()
    T[:3, 3] = (p.x, p.y, p.z)
    return T


def _unstamped(pose):
    """A Pose from a PoseStamped or a Pose (the RobotStates generations differ)."""
    return getattr(pose, "pose", pose)


def cloud_points(msg) -> np.ndarray:
    """(N, 3) float64 of a PointCloud2 with float32 x, y, z first (as the project writes them)."""
    raw = np.asarray(msg.data, dtype=np.uint8).tobytes()
    rows = np.frombuffer(raw, dtype=np.uint8).reshape(-1, msg.point_step)[:, :12]
    return np.frombuffer(rows.tobytes(), dtype="<f4").reshape(-1, 3).astype(np.float64)


@dataclass
class Series:
    """``(stamps_ns (N,), values)`` per kind; the step inputs as ``(stamp_ns, value)`` lists."""

    joints: tuple[list[int], list[np.ndarray]] = field(default_factory=lambda: ([], []))  # q (7,)
    robot_states: tuple[list[int], list[np.ndarray], list[np.ndarray]] = field(
        default_factory=lambda: ([], [], []))  # q (7,), flange (4, 4)
    tcp: tuple[list[int], list[np.ndarray]] = field(default_factory=lambda: ([], []))  # (4, 4)
    wrench: tuple[list[int], list[np.ndarray]] = field(default_factory=lambda: ([], []))  # force, torque (6,)
    gripper: tuple[list[int], list[float]] = field(default_factory=lambda: ([], []))  # width (m)
    predicted: list[tuple[int, np.ndarray, str]] = field(default_factory=list)  # (4, 4), frame
    clouds: dict[str, list[tuple[int, np.ndarray]]] = field(default_factory=lambda: {"fixed": [], "moving": []})
    manuals: dict[str, list[tuple[int, bytes]]] = field(default_factory=lambda: {"before": [], "after": []})

    def window(self, start_ns: int, end_ns: int | None) -> Series:
        """The part of every series with ``start_ns <= stamp <= end_ns`` (None: to the end)."""
        end = np.inf if end_ns is None else end_ns

        def cut(stamps, *values):
            keep = [k for k, s in enumerate(stamps) if start_ns <= s <= end]
            return ([stamps[k] for k in keep], *([v[k] for k in keep] for v in values))

        def cut_pairs(pairs):
            return [p for p in pairs if start_ns <= p[0] <= end]

        return Series(cut(*self.joints), cut(*self.robot_states), cut(*self.tcp), cut(*self.wrench),
                      cut(*self.gripper), cut_pairs(self.predicted),
                      {k: cut_pairs(v) for k, v in self.clouds.items()},
                      {k: cut_pairs(v) for k, v in self.manuals.items()})


def read_series(path: Path) -> tuple[Series, dict]:
    """The series of the recording ``path`` and the reader's report (``counts``, ``skipped_unknown``,
    ``notes``, ``error``): a recording damaged part way is read up to the damage."""
    series = Series()
    with open_recording(path) as recording:
        kinds = {name: suffix for suffix in TOPICS for name in schema.match_topic(suffix, recording.topics)}
        for m in recording.messages(list(kinds), on_error="report"):
            _add(series, kinds[m.topic], m.stamp_ns, m.data)
        report = recording.report
    return series, {"counts": dict(report.counts), "skipped_unknown": dict(report.skipped_unknown),
                    "notes": list(report.notes), "error": report.error}


def _add(series: Series, kind: str, stamp: int, msg) -> None:
    """One message of topic ``kind`` (a :data:`TOPICS` suffix) into ``series``."""
    if kind == schema.JOINT_STATES:
        order = schema.joint_order(list(msg.name))
        series.joints[0].append(stamp)
        series.joints[1].append(np.asarray(msg.position, dtype=np.float64)[order])
    elif kind == schema.ROBOT_STATES:
        series.robot_states[0].append(stamp)
        series.robot_states[1].append(np.asarray(msg.q, dtype=np.float64)[:7])
        series.robot_states[2].append(pose_matrix(_unstamped(msg.flange_pose)))
    elif kind == schema.TCP_POSE:
        series.tcp[0].append(stamp)
        series.tcp[1].append(pose_matrix(msg.pose))
    elif kind == schema.WRENCH_IN_TCP:
        f, t = msg.wrench.force, msg.wrench.torque
        series.wrench[0].append(stamp)
        series.wrench[1].append(np.array([f.x, f.y, f.z, t.x, t.y, t.z]))
    elif kind == schema.GRIPPER_JOINT_STATES:
        series.gripper[0].append(stamp)
        series.gripper[1].append(float(msg.position[0]))
    elif kind == schema.PREDICTED_POSE:
        series.predicted.append((stamp, pose_matrix(msg.pose), msg.header.frame_id))
    elif kind in (schema.FIXED_CLOUD, schema.MOVING_CLOUD):
        series.clouds["fixed" if kind == schema.FIXED_CLOUD else "moving"].append((stamp, cloud_points(msg)))
    else:
        which = "before" if kind == schema.MANUAL_BEFORE else "after"
        series.manuals[which].append((stamp, np.asarray(msg.data, dtype=np.uint8).tobytes()))
