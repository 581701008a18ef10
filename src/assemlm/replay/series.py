"""One streaming pass over a recording (:func:`assemlm.logs.reader.open_recording`) into its
episodes, each with the time series a replay needs (DESIGN 8 topics, matched by suffix): joint
angles, the driver's robot states (joint angles with the flange pose), TCP poses, the wrench in
the TCP frame, the gripper's width, and per step the model's logged inputs (clouds, manuals)
and its predicted pose.

Episode events come from the episode topic in the same pass, or, for a recording without them,
from its sidecar annotations, fed in as the stream's time passes theirs. An episode is handed
on as soon as it ends and its series are dropped: memory holds one episode, whatever the
recording's length. Messages outside every trial are read and not kept; joint states are not
read where the driver's robot states (which carry the joint angles) are there.
"""

from __future__ import annotations

import functools
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from assemlm.logs import schema
from assemlm.logs.events import Event, episode_events, parse_event
from assemlm.logs.reader import open_recording
from assemlm.replay.episodes import Episode, EpisodeBuilder

TOPICS = (
    schema.JOINT_STATES,
    schema.ROBOT_STATES,
    schema.TCP_POSE,
    schema.WRENCH_IN_TCP,
    schema.GRIPPER_JOINT_STATES,
    schema.PREDICTED_POSE,
    schema.FIXED_CLOUD,
    schema.MOVING_CLOUD,
    schema.MANUAL_BEFORE,
    schema.MANUAL_AFTER,
    schema.EPISODE,
)


def _pose7(pose) -> tuple[float, ...]:
    """(x, y, z, qx, qy, qz, qw) of a geometry_msgs Pose."""
    p, o = pose.position, pose.orientation
    return p.x, p.y, p.z, o.x, o.y, o.z, o.w


def pose_matrices(poses) -> np.ndarray:
    """(N, 4, 4) of (N, 7) positions and quaternions (x, y, z, w)."""
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 7)
    T = np.tile(np.eye(4), (len(poses), 1, 1))
    if len(poses):
        T[:, :3, :3] = Rotation.from_quat(poses[:, 3:]).as_matrix()
        T[:, :3, 3] = poses[:, :3]
    return T


def cloud_points(msg) -> np.ndarray:
    """(N, 3) float64 of a PointCloud2 with float32 x, y, z first (as the project writes them)."""
    rows = np.asarray(msg.data, dtype=np.uint8).reshape(-1, msg.point_step)[:, :12]
    return np.frombuffer(rows.tobytes(), dtype="<f4").reshape(-1, 3).astype(np.float64)


@functools.cache
def _joint_order(names: tuple[str, ...]) -> list[int]:
    return schema.joint_order(list(names))


@dataclass
class Series:
    """One episode's samples: ``(stamps_ns, values)`` lists per kind, poses as (x, y, z, qx, qy,
    qz, qw); the step inputs as ``(stamp_ns, value)`` lists."""

    joints: tuple[list, list] = field(default_factory=lambda: ([], []))  # q (7,)
    robot_states: tuple[list, list, list] = field(default_factory=lambda: ([], [], []))  # q (7,), flange pose
    tcp: tuple[list, list] = field(default_factory=lambda: ([], []))
    wrench: tuple[list, list] = field(default_factory=lambda: ([], []))  # force, torque (6,)
    gripper: tuple[list, list] = field(default_factory=lambda: ([], []))  # width (m)
    predicted: list[tuple[int, tuple, str]] = field(default_factory=list)  # pose, frame
    clouds: dict[str, list] = field(default_factory=lambda: {"fixed": [], "moving": []})
    manuals: dict[str, list] = field(default_factory=lambda: {"before": [], "after": []})

    def in_window(self, start_ns: int, end_ns: int | None) -> Series:
        """The step inputs logged with ``start_ns <= stamp <= end_ns`` (None: to the end)."""
        end = np.inf if end_ns is None else end_ns

        def cut(pairs):
            return [p for p in pairs if start_ns <= p[0] <= end]

        return Series(
            predicted=cut(self.predicted),
            clouds={k: cut(v) for k, v in self.clouds.items()},
            manuals={k: cut(v) for k, v in self.manuals.items()},
        )

    def add(self, kind: str, stamp: int, msg) -> None:
        """One message of topic ``kind`` (a :data:`TOPICS` suffix, not the episode's)."""
        if kind == schema.JOINT_STATES:
            self.joints[0].append(stamp)
            self.joints[1].append(np.asarray(msg.position, dtype=np.float64)[_joint_order(tuple(msg.name))])
        elif kind == schema.ROBOT_STATES:
            self.robot_states[0].append(stamp)
            self.robot_states[1].append(np.asarray(msg.q, dtype=np.float64)[:7])
            self.robot_states[2].append(_pose7(getattr(msg.flange_pose, "pose", msg.flange_pose)))
        elif kind == schema.TCP_POSE:
            self.tcp[0].append(stamp)
            self.tcp[1].append(_pose7(msg.pose))
        elif kind == schema.WRENCH_IN_TCP:
            f, t = msg.wrench.force, msg.wrench.torque
            self.wrench[0].append(stamp)
            self.wrench[1].append((f.x, f.y, f.z, t.x, t.y, t.z))
        elif kind == schema.GRIPPER_JOINT_STATES:
            self.gripper[0].append(stamp)
            self.gripper[1].append(float(msg.position[0]))
        elif kind == schema.PREDICTED_POSE:
            self.predicted.append((stamp, pose_matrices(_pose7(msg.pose))[0], msg.header.frame_id))
        elif kind in (schema.FIXED_CLOUD, schema.MOVING_CLOUD):
            self.clouds["fixed" if kind == schema.FIXED_CLOUD else "moving"].append((stamp, cloud_points(msg)))
        else:
            which = "before" if kind == schema.MANUAL_BEFORE else "after"
            self.manuals[which].append((stamp, np.asarray(msg.data, dtype=np.uint8).tobytes()))


class _Episodes:
    """The builder fed with events; the series of the episode open now."""

    def __init__(self, where: str):
        self.builder, self.series, self.done = EpisodeBuilder(where), None, []

    def feed(self, stamp: int, event: Event) -> None:
        finished = self.builder.add(stamp, event)
        if self.builder.open is not None and self.series is None:
            self.series = Series()
        if finished is not None:
            self.done.append((finished, self.series or Series()))
            self.series = None


class EpisodeStream:
    """The episodes of the recording ``path`` (named ``name`` in them), each with its series,
    as it ends; an episode the recording ends inside comes last. Iterating raises
    ``ValueError`` when the recording has no episode events and no sidecar; afterwards
    :attr:`report` holds the reader's report (counts, skipped types, notes, the damage)."""

    def __init__(self, path: Path, name: str):
        self.path, self.name, self.report = path, name, None

    def __iter__(self) -> Iterator[tuple[Episode, Series]]:
        with open_recording(self.path) as recording:
            kinds = {topic: suffix for suffix in TOPICS for topic in schema.match_topic(suffix, recording.topics)}
            if schema.ROBOT_STATES in kinds.values():  # they carry the joint angles too
                kinds = {topic: kind for topic, kind in kinds.items() if kind != schema.JOINT_STATES}
            evented = any(k == schema.EPISODE and recording.topics[t].count != 0 for t, k in kinds.items())
            pending = [] if evented else episode_events(recording)  # from the sidecar
            state = _Episodes(self.name)
            for m in recording.messages(list(kinds), on_error="report"):
                while pending and pending[0][0] <= m.stamp_ns:
                    state.feed(*pending.pop(0))
                kind = kinds[m.topic]
                if kind == schema.EPISODE:
                    if evented:
                        state.feed(m.stamp_ns, parse_event(m.data.data, f"{recording.path} at {m.stamp_ns} ns"))
                elif state.series is not None:
                    state.series.add(kind, m.stamp_ns, m.data)
                yield from state.done
                state.done.clear()
            for stamp, event in pending:
                state.feed(stamp, event)
            yield from state.done
            if state.builder.open is not None:
                yield state.builder.open, state.series or Series()
            self.report = recording.report
