"""Robot recordings in the log schema of DESIGN 8, as rosbag2 directories with MCAP storage
(ROS 2 Humble message definitions, CDR), written with ``rosbags``.

Topics: ``/joint_states`` (joint1..joint7: q, dq, tau), ``/<sn>/tcp_pose``,
``/<sn>/external_wrench_in_tcp``, ``/flexiv_gripper_node/gripper_joint_states`` (width m,
force N), and the project's ``/assemlm/episode`` (one JSON event per trial start, step start,
step end and trial end), ``/assemlm/predicted_pose`` (per step), ``/assemlm/fixed_cloud`` and
``/assemlm/moving_cloud`` (the model's inputs, float32 x, y, z). Timestamps are nanoseconds of
the recording's clock (simulated time for the twin).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore
from scipy.spatial.transform import Rotation

TYPESTORE = get_typestore(Stores.ROS2_HUMBLE)
T = TYPESTORE.types
JOINT_NAMES = [f"joint{k}" for k in range(1, 8)]
EPISODE_TOPIC = "/assemlm/episode"
PREDICTED_TOPIC = "/assemlm/predicted_pose"
GRIPPER_TOPIC = "/flexiv_gripper_node/gripper_joint_states"


def serial_topic(serial: str, name: str) -> str:
    """``/<sn>/<name>`` with the serial's ``-`` turned into ``_`` (the Flexiv driver's names)."""
    return f"/{serial.replace('-', '_')}/{name}"


def _header(stamp_ns: int, frame: str):
    return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=stamp_ns // 10**9,
                                                                             nanosec=stamp_ns % 10**9),
                                    frame_id=frame)


def _pose(matrix: np.ndarray):
    x, y, z, w = Rotation.from_matrix(np.asarray(matrix)[:3, :3]).as_quat()
    return T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](*map(float, matrix[:3, 3])),
                                       orientation=T["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w))


class RobotLogWriter:
    """A context manager writing one recording to the rosbag2 directory ``path`` (which must
    not exist)."""

    def __init__(self, path: Path, serial: str):
        self.path, self.serial = Path(path), serial
        self._writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        self._connections: dict[str, Any] = {}

    def __enter__(self) -> RobotLogWriter:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._writer.open()
        return self

    def __exit__(self, *exc) -> None:
        self._writer.close()

    def _write(self, topic: str, msg, stamp_ns: int) -> None:
        msgtype = msg.__msgtype__
        if topic not in self._connections:
            self._connections[topic] = self._writer.add_connection(topic, msgtype, typestore=TYPESTORE)
        self._writer.write(self._connections[topic], stamp_ns, TYPESTORE.serialize_cdr(msg, msgtype))

    # ------------------------------------------------------------------ the robot
    def joint_states(self, stamp_ns: int, q, dq, tau) -> None:
        f64 = np.float64
        self._write("/joint_states", T["sensor_msgs/msg/JointState"](
            header=_header(stamp_ns, ""), name=JOINT_NAMES, position=np.asarray(q, f64),
            velocity=np.asarray(dq, f64), effort=np.asarray(tau, f64)), stamp_ns)

    def tcp_pose(self, stamp_ns: int, pose: np.ndarray) -> None:
        """``pose`` (4, 4) in the robot's base frame."""
        self._write(serial_topic(self.serial, "tcp_pose"),
                    T["geometry_msgs/msg/PoseStamped"](header=_header(stamp_ns, "world"), pose=_pose(pose)), stamp_ns)

    def wrench_in_tcp(self, stamp_ns: int, force, torque) -> None:
        vector = T["geometry_msgs/msg/Vector3"]
        wrench = T["geometry_msgs/msg/Wrench"](force=vector(*map(float, force)), torque=vector(*map(float, torque)))
        self._write(serial_topic(self.serial, "external_wrench_in_tcp"),
                    T["geometry_msgs/msg/WrenchStamped"](header=_header(stamp_ns, "tcp"), wrench=wrench), stamp_ns)

    def gripper(self, stamp_ns: int, width_m: float, force_n: float) -> None:
        self._write(GRIPPER_TOPIC, T["sensor_msgs/msg/JointState"](
            header=_header(stamp_ns, ""), name=["gripper"], position=np.array([width_m]),
            velocity=np.zeros(1), effort=np.array([force_n])), stamp_ns)

    # ------------------------------------------------------------------ the project's topics
    def episode(self, stamp_ns: int, event: dict[str, Any]) -> None:
        """One JSON event (``{"event": "trial_start" | "step_start" | "step_end" | "trial_end", ...}``)."""
        self._write(EPISODE_TOPIC, T["std_msgs/msg/String"](data=json.dumps(event, sort_keys=True)), stamp_ns)

    def predicted_pose(self, stamp_ns: int, pose: np.ndarray, frame: str) -> None:
        self._write(PREDICTED_TOPIC,
                    T["geometry_msgs/msg/PoseStamped"](header=_header(stamp_ns, frame), pose=_pose(pose)), stamp_ns)

    def cloud(self, stamp_ns: int, which: str, points: np.ndarray, frame: str) -> None:
        """``/assemlm/<which>_cloud``: ``points`` (N, 3) as float32 x, y, z."""
        data = np.ascontiguousarray(points, dtype="<f4")
        field = T["sensor_msgs/msg/PointField"]
        fields = [field(name=n, offset=4 * k, datatype=7, count=1) for k, n in enumerate("xyz")]  # 7: FLOAT32
        self._write(f"/assemlm/{which}_cloud", T["sensor_msgs/msg/PointCloud2"](
            header=_header(stamp_ns, frame), height=1, width=len(data), fields=fields, is_bigendian=False,
            point_step=12, row_step=12 * len(data), data=data.view(np.uint8).reshape(-1), is_dense=True), stamp_ns)
