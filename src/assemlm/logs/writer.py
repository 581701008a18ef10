"""Robot recordings in the log schema of DESIGN 8 (:mod:`assemlm.logs.schema`), written in any
of the formats the reader takes:

- ``rosbag2-mcap`` (the default, what the twin records): a rosbag2 directory with MCAP storage,
  ROS 2 Humble definitions, CDR, written with ``rosbags``;
- ``rosbag2-sqlite3``: the same with sqlite3 storage;
- ``mcap``: one ``.mcap`` file, ros2 profile, ``ros2msg`` schemas, CDR (``mcap``'s writer,
  messages serialized by ``rosbags``; zstd, lz4 or no chunk compression);
- ``ros1``: one ROS 1 bag (``rosbags.rosbag1``, ROS 1 Noetic definitions; bz2, lz4 or no
  chunk compression).

Topics: ``/joint_states`` (joint1..joint7: q, dq, tau), ``/<sn>/flexiv_robot_states`` (the
generation given to the writer), ``/<sn>/tcp_pose``, ``/<sn>/external_wrench_in_tcp``,
``/flexiv_gripper_node/gripper_joint_states`` (width m, force N), and the project's
``/assemlm/episode`` (one JSON event per trial start, step start, step end and trial end,
:mod:`assemlm.logs.events`), ``/assemlm/predicted_pose`` (per step), ``/assemlm/fixed_cloud`` and
``/assemlm/moving_cloud`` (the model's inputs, float32 x, y, z), ``/assemlm/manual/before|after``
(PNG pictures). Timestamps are nanoseconds of the recording's clock (simulated time for the
twin).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal

import numpy as np
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from pydantic import BaseModel
from rosbags.interfaces import Nodetype
from rosbags.rosbag1 import Writer as Ros1Writer
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys.store import Typestore
from scipy.spatial.transform import Rotation

from assemlm.logs.schema import (
    CURRENT_GENERATION,
    EPISODE,
    FIXED_CLOUD,
    GRIPPER_JOINT_STATES,
    JOINT_NAMES,
    JOINT_STATES,
    MANUAL_AFTER,
    MANUAL_BEFORE,
    MOVING_CLOUD,
    PREDICTED_POSE,
    ROBOT_STATES,
    ROBOT_STATES_TYPE,
    TCP_POSE,
    WRENCH_IN_TCP,
    ros1_typestore,
    serial_topic,
    typestore,
)

Format = Literal["rosbag2-mcap", "rosbag2-sqlite3", "mcap", "ros1"]
#: Chunk compressions per format (the first is the default).
COMPRESSIONS: dict[str, tuple[str, ...]] = {
    "rosbag2-mcap": ("none",),
    "rosbag2-sqlite3": ("none",),
    "mcap": ("zstd", "lz4", "none"),
    "ros1": ("none", "bz2", "lz4"),
}
_MCAP_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
# kept for the twin's imports
EPISODE_TOPIC, PREDICTED_TOPIC, GRIPPER_TOPIC = EPISODE, PREDICTED_POSE, GRIPPER_JOINT_STATES
__all__ = [
    "COMPRESSIONS",
    "EPISODE_TOPIC",
    "GRIPPER_TOPIC",
    "JOINT_NAMES",
    "PREDICTED_TOPIC",
    "RobotLogWriter",
    "serial_topic",
]


# ---------------------------------------------------------------------------- the containers
class _RosbagsSink:
    """A rosbags writer (rosbag2 or ROS 1): connections defined by the store, or undefined."""

    _undefined: dict[str, str]  # add_connection's arguments for a connection without definition

    def connect(self, topic: str, msgtype: str, store: Typestore | None):
        if store is not None:
            return self._writer.add_connection(topic, msgtype, typestore=store)
        return self._writer.add_connection(topic, msgtype, **self._undefined)

    def write(self, connection, stamp_ns: int, payload: bytes) -> None:
        self._writer.write(connection, stamp_ns, payload)

    def close(self) -> None:
        self._writer.close()


class _Rosbag2Sink(_RosbagsSink):
    _undefined = {"msgdef": "", "rihs01": "RIHS01_unknown"}

    def __init__(self, path: Path, plugin: StoragePlugin):
        self._writer = Writer(path, version=9, storage_plugin=plugin)
        self._writer.open()


class _Ros1Sink(_RosbagsSink):
    _undefined = {"msgdef": "", "md5sum": "*"}

    def __init__(self, path: Path, compression: str, chunk_bytes: int | None):
        self._writer = Ros1Writer(path)
        if compression != "none":
            self._writer.set_compression(getattr(Ros1Writer.CompressionFormat, compression.upper()))
        if chunk_bytes:
            self._writer.chunk_threshold = chunk_bytes
        self._writer.open()


class _McapSink:
    def __init__(self, path: Path, compression: str, chunk_bytes: int | None):
        self._file = path.open("xb")
        self._writer = McapWriter(
            self._file, chunk_size=chunk_bytes or 1 << 20, compression=_MCAP_COMPRESSION[compression]
        )
        self._writer.start(profile="ros2", library="assemlm")
        self._schemas: dict[str, int] = {}

    def connect(self, topic: str, msgtype: str, store: Typestore | None) -> int:
        if msgtype not in self._schemas:  # without a store: the type's name, no definition (as rosbag2 does)
            text = "" if store is None else store.generate_msgdef(msgtype, ros_version=2)[0]
            self._schemas[msgtype] = self._writer.register_schema(msgtype, "ros2msg", text.encode())
        return self._writer.register_channel(topic, "cdr", self._schemas[msgtype])

    def write(self, channel: int, stamp_ns: int, payload: bytes) -> None:
        self._writer.add_message(channel, log_time=stamp_ns, data=payload, publish_time=stamp_ns)

    def close(self) -> None:
        self._writer.finish()
        self._file.close()


# ---------------------------------------------------------------------------- the writer
class RobotLogWriter:
    """A context manager writing one recording to ``path`` (which must not exist): a directory
    for the rosbag2 formats, a file otherwise.

    ``robot_states_generation``: the ``RobotStates`` generation written (and defined in the
    file); ``compression``: one of :data:`COMPRESSIONS` for the format; ``chunk_bytes``: the
    uncompressed chunk size for ``mcap`` and ``ros1`` (rosbags' rosbag2 writer has a fixed 1 MiB);
    ``definitions=False`` leaves the message definitions out (readers then need a typestore).
    """

    def __init__(
        self,
        path: Path,
        serial: str,
        format: Format = "rosbag2-mcap",
        *,
        robot_states_generation: int = CURRENT_GENERATION,
        compression: str | None = None,
        chunk_bytes: int | None = None,
        definitions: bool = True,
    ):
        if format not in COMPRESSIONS:
            raise ValueError(f"format {format!r} is not one of {sorted(COMPRESSIONS)}")
        compression = compression or COMPRESSIONS[format][0]
        if compression not in COMPRESSIONS[format]:
            raise ValueError(f"{format} takes compression {' or '.join(COMPRESSIONS[format])}, not {compression!r}")
        if chunk_bytes is not None and format.startswith("rosbag2"):
            raise ValueError(f"{format} has a fixed chunk size: chunk_bytes is for mcap and ros1")
        self.path, self.serial, self.format = Path(path), serial, format
        if self.path.exists():
            raise FileExistsError(f"{self.path} exists already")
        self._ros1 = format == "ros1"
        self.typestore = (ros1_typestore if self._ros1 else typestore)(robot_states_generation)
        self.types = self.typestore.types
        self._options = compression, chunk_bytes
        self._definitions = definitions
        self._sink = None
        self._connections: dict[str, tuple[Any, str]] = {}

    def __enter__(self) -> RobotLogWriter:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        compression, chunk_bytes = self._options
        if self.format == "mcap":
            self._sink = _McapSink(self.path, compression, chunk_bytes)
        elif self._ros1:
            self._sink = _Ros1Sink(self.path, compression, chunk_bytes)
        else:
            plugin = StoragePlugin.MCAP if self.format == "rosbag2-mcap" else StoragePlugin.SQLITE3
            self._sink = _Rosbag2Sink(self.path, plugin)
        return self

    def __exit__(self, *exc) -> None:
        self._sink.close()

    def write(self, topic: str, msgtype: str, msg: object | bytes, stamp_ns: int) -> None:
        """One message: a message object of :attr:`types` (serialized for the format) or its
        serialized bytes (CDR, or ROS 1 for ``ros1``; a type the writer's typestore does not know
        is written without definition)."""
        if topic not in self._connections:
            known = self._definitions and msgtype in self.typestore.fielddefs
            self._connections[topic] = self._sink.connect(topic, msgtype, self.typestore if known else None), msgtype
        connection, written = self._connections[topic]
        if written != msgtype:
            raise ValueError(f"{topic} carries {written}, not {msgtype}")
        if not isinstance(msg, bytes | bytearray | memoryview):
            serialize = self.typestore.serialize_ros1 if self._ros1 else self.typestore.serialize_cdr
            msg = serialize(msg, msgtype)
        self._sink.write(connection, stamp_ns, msg)

    def _write(self, topic: str, msg, stamp_ns: int) -> None:
        self.write(topic, msg.__msgtype__, msg, stamp_ns)

    # ------------------------------------------------------------------ message parts
    def _header(self, stamp_ns: int, frame: str):
        T = self.types
        stamp = T["builtin_interfaces/msg/Time"](sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9)
        seq = {"seq": 0} if self._ros1 else {}  # ROS 1 headers carry a sequence number
        return T["std_msgs/msg/Header"](**seq, stamp=stamp, frame_id=frame)

    def _pose(self, matrix):
        T, matrix = self.types, np.asarray(matrix, dtype=np.float64)
        x, y, z, w = Rotation.from_matrix(matrix[:3, :3]).as_quat()
        return T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](*map(float, matrix[:3, 3])),
            orientation=T["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w),
        )

    def _vectors(self, msgtype: str, six) -> object:
        """A ``Twist`` (linear, angular) or ``Wrench`` (force, torque) from ``six`` (6,)."""
        vector, six = self.types["geometry_msgs/msg/Vector3"], np.asarray(six, dtype=np.float64)
        first, second = vector(*map(float, six[:3])), vector(*map(float, six[3:]))
        return self.types[msgtype](first, second)

    # ------------------------------------------------------------------ the robot
    def joint_states(self, stamp_ns: int, q, dq, tau) -> None:
        f64 = np.float64
        self._write(
            JOINT_STATES,
            self.types["sensor_msgs/msg/JointState"](
                header=self._header(stamp_ns, ""),
                name=list(JOINT_NAMES),
                position=np.asarray(q, f64),
                velocity=np.asarray(dq, f64),
                effort=np.asarray(tau, f64),
            ),
            stamp_ns,
        )

    def tcp_pose(self, stamp_ns: int, pose: np.ndarray) -> None:
        """``pose`` (4, 4) in the robot's base frame."""
        self._write(
            serial_topic(self.serial, TCP_POSE),
            self.types["geometry_msgs/msg/PoseStamped"](header=self._header(stamp_ns, "world"), pose=self._pose(pose)),
            stamp_ns,
        )

    def wrench_in_tcp(self, stamp_ns: int, force, torque) -> None:
        wrench = self._vectors("geometry_msgs/msg/Wrench", np.concatenate([force, torque]))
        self._write(
            serial_topic(self.serial, WRENCH_IN_TCP),
            self.types["geometry_msgs/msg/WrenchStamped"](header=self._header(stamp_ns, "tcp"), wrench=wrench),
            stamp_ns,
        )

    def gripper(self, stamp_ns: int, width_m: float, force_n: float) -> None:
        self._write(
            GRIPPER_JOINT_STATES,
            self.types["sensor_msgs/msg/JointState"](
                header=self._header(stamp_ns, ""),
                name=["gripper"],
                position=np.array([width_m]),
                velocity=np.zeros(1),
                effort=np.array([force_n]),
            ),
            stamp_ns,
        )

    def robot_states(self, stamp_ns: int, values: Mapping[str, Any] | None = None) -> None:
        """``/<sn>/flexiv_robot_states`` in the writer's generation. ``values`` by field name:
        joint arrays (7,) (rad, rad/s, N m), poses (4, 4) (m), twists (6,) (m/s, rad/s: linear,
        angular), wrenches (6,) (N, N m: force, torque), ``robot_timestamp`` (ns); fields left out
        are zeros (identity poses)."""
        values = dict(values or {})
        fields = self.typestore.fielddefs[ROBOT_STATES_TYPE][1]
        if unknown := values.keys() - {name for name, _ in fields}:
            raise ValueError(
                f"RobotStates (this generation) has no fields {sorted(unknown)}; it has {[name for name, _ in fields]}"
            )
        msg = self.types[ROBOT_STATES_TYPE](
            **{name: self._field(desc, values.get(name), stamp_ns) for name, desc in fields}
        )
        self._write(serial_topic(self.serial, ROBOT_STATES), msg, stamp_ns)

    def _field(self, desc, value, stamp_ns: int):
        """One ``RobotStates`` field of rosbags type description ``desc`` from ``value`` (None:
        zeros)."""
        kind, detail = desc
        if kind in (Nodetype.ARRAY, Nodetype.SEQUENCE):
            size = detail[1] if kind == Nodetype.ARRAY else len(JOINT_NAMES)
            return np.zeros(size) if value is None else np.asarray(value, dtype=np.float64)
        if kind == Nodetype.BASE:
            return int(value or 0) if detail[0].startswith("uint") else float(value or 0.0)
        if detail == "std_msgs/msg/Header":
            return self._header(stamp_ns, "base_link")
        unstamped = detail.removesuffix("Stamped")  # PoseStamped(header, pose) and the like
        if unstamped == "geometry_msgs/msg/Pose":
            part = self._pose(np.eye(4) if value is None else value)
        elif unstamped in ("geometry_msgs/msg/Twist", "geometry_msgs/msg/Wrench"):
            part = self._vectors(unstamped, np.zeros(6) if value is None else value)
        else:
            raise ValueError(f"RobotStates field of type {detail} has no builder")
        return part if unstamped == detail else self.types[detail](self._header(stamp_ns, "base_link"), part)

    # ------------------------------------------------------------------ the project's topics
    def episode(self, stamp_ns: int, event: dict[str, Any] | BaseModel) -> None:
        """One JSON event (``{"event": "trial_start" | "step_start" | "step_end" | "trial_end", ...}``,
        or its :mod:`assemlm.logs.events` model)."""
        if isinstance(event, BaseModel):
            event = event.model_dump(mode="json")
        self._write(EPISODE, self.types["std_msgs/msg/String"](data=json.dumps(event, sort_keys=True)), stamp_ns)

    def predicted_pose(self, stamp_ns: int, pose: np.ndarray, frame: str) -> None:
        self._write(
            PREDICTED_POSE,
            self.types["geometry_msgs/msg/PoseStamped"](header=self._header(stamp_ns, frame), pose=self._pose(pose)),
            stamp_ns,
        )

    def cloud(self, stamp_ns: int, which: str, points: np.ndarray, frame: str) -> None:
        """``/assemlm/<which>_cloud``: ``points`` (N, 3) as float32 x, y, z."""
        data = np.ascontiguousarray(points, dtype="<f4")
        field = self.types["sensor_msgs/msg/PointField"]
        fields = [field(name=n, offset=4 * k, datatype=7, count=1) for k, n in enumerate("xyz")]  # 7: FLOAT32
        topic = {"fixed": FIXED_CLOUD, "moving": MOVING_CLOUD}.get(which, f"/assemlm/{which}_cloud")
        self._write(
            topic,
            self.types["sensor_msgs/msg/PointCloud2"](
                header=self._header(stamp_ns, frame),
                height=1,
                width=len(data),
                fields=fields,
                is_bigendian=False,
                point_step=12,
                row_step=12 * len(data),
                data=data.view(np.uint8).reshape(-1),
                is_dense=True,
            ),
            stamp_ns,
        )

    def manual_image(self, stamp_ns: int, which: Literal["before", "after"], png: bytes, frame: str = "") -> None:
        """``/assemlm/manual/<which>``: one PNG picture (its file's bytes) as a CompressedImage."""
        topic = {"before": MANUAL_BEFORE, "after": MANUAL_AFTER}[which]
        self._write(
            topic,
            self.types["sensor_msgs/msg/CompressedImage"](
                header=self._header(stamp_ns, frame), format="png", data=np.frombuffer(png, dtype=np.uint8)
            ),
            stamp_ns,
        )
