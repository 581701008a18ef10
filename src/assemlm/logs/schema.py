"""The robot-log schema of DESIGN 8: topic names, the Flexiv message types and the typestores
that decode recordings without message definitions.

Topics are published by the Flexiv ROS 2 driver under the robot's serial number (``-`` turned
into ``_``: ``/Rizon4s_123/tcp_pose``) and joint names may carry a prefix, so readers match
both by suffix (:func:`match_topic`, :func:`joint_order`).

``flexiv_msgs/msg/RobotStates`` exists in three generations that share the type name. The
definitions below (and ``flexiv_msgs/msg/GripperStates``) are **the project's reconstruction
from the public description of the driver's messages**, not copies of the driver's files: the
current generation (3) has ``float64[]`` joint arrays and stamped poses, twists and wrenches;
generations 2 and 1 have ``float64[7]`` arrays and unstamped ``Pose``/``Twist``/``Wrench``
fields (1 without ``cam_pose`` and ``ext_wrench_in_tcp``). A recording that carries its own
definitions is always decoded with those (:mod:`assemlm.logs.reader`); :func:`typestore`
registers the current generation only, for recordings without definitions, and
:func:`robot_states_generation` tells a decoded message's generation from its fields.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Iterable, Sequence

from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

# ---------------------------------------------------------------------------- topics
JOINT_STATES = "/joint_states"
#: The driver's topics below ``/<sn>`` (see :func:`serial_topic`); also their match suffixes.
ROBOT_STATES = "/flexiv_robot_states"
TCP_POSE = "/tcp_pose"
WRENCH_IN_TCP = "/external_wrench_in_tcp"
WRENCH_IN_WORLD = "/external_wrench_in_world"
GRIPPER_JOINT_STATES = "/flexiv_gripper_node/gripper_joint_states"
EPISODE = "/assemlm/episode"
PREDICTED_POSE = "/assemlm/predicted_pose"
FIXED_CLOUD = "/assemlm/fixed_cloud"
MOVING_CLOUD = "/assemlm/moving_cloud"
MANUAL_BEFORE = "/assemlm/manual/before"
MANUAL_AFTER = "/assemlm/manual/after"
#: ``/joint_states`` names, matched by suffix (:func:`joint_order`).
JOINT_NAMES = tuple(f"joint{k}" for k in range(1, 8))


def serial_topic(serial: str, name: str) -> str:
    """``/<sn><name>`` with the serial's ``-`` turned into ``_`` (the Flexiv driver's names);
    ``name`` with or without its leading ``/``."""
    return f"/{serial.replace('-', '_')}/{name.lstrip('/')}"


def _ends_with(name: str, suffix: str, separators: str) -> bool:
    """Whether ``name`` is ``suffix`` or ends with it right after one of ``separators``."""
    if not name.endswith(suffix):
        return False
    rest = name[: len(name) - len(suffix)]
    return not rest or rest[-1] in separators or suffix[0] in separators


def match_topic(suffix: str, topics: Iterable[str]) -> list[str]:
    """The names in ``topics`` that are ``suffix`` or end with it at a ``/``: ``/tcp_pose``
    (or ``tcp_pose``) matches ``/Rizon4s_123/tcp_pose``, not ``/Rizon4s_123/my_tcp_pose``."""
    suffix = "/" + suffix.lstrip("/")
    return sorted(t for t in topics if _ends_with(t, suffix, "/"))


def joint_order(names: Sequence[str], wanted: Sequence[str] = JOINT_NAMES) -> list[int]:
    """For each of ``wanted``, the index of the one joint in ``names`` that is it or ends with it
    after a ``_``, ``/``, ``-``, ``.`` or ``:`` (``Rizon4s_123_joint1`` is ``joint1``, ``joint11`` is
    not). Raises ValueError naming a joint that is missing or matched twice."""
    order = []
    for joint in wanted:
        hits = [k for k, name in enumerate(names) if _ends_with(name, joint, "_/-.:")]
        if len(hits) != 1:
            raise ValueError(f"joint {joint!r} is {'missing from' if not hits else 'ambiguous in'} {list(names)}")
        order.append(hits[0])
    return order


# ---------------------------------------------------------------------------- Flexiv messages
ROBOT_STATES_TYPE = "flexiv_msgs/msg/RobotStates"
GRIPPER_STATES_TYPE = "flexiv_msgs/msg/GripperStates"
CURRENT_GENERATION = 3

_GENERATION_1 = """\
# Generation 1 (the project's reconstruction): fixed-size arrays of the 7 joints, unstamped.
std_msgs/Header header
float64[7] q              # link-side joint positions (rad)
float64[7] theta          # motor-side joint positions (rad)
float64[7] dq             # link-side joint velocities (rad/s)
float64[7] dtheta         # motor-side joint velocities (rad/s)
float64[7] tau            # measured joint torques (N m)
float64[7] tau_des        # desired joint torques (N m)
float64[7] tau_dot        # torque derivatives (N m/s)
float64[7] tau_ext        # estimated external joint torques (N m)
geometry_msgs/Pose tcp_pose       # in the base frame (m)
geometry_msgs/Pose tcp_pose_des
geometry_msgs/Twist tcp_vel
geometry_msgs/Pose flange_pose
geometry_msgs/Wrench ft_sensor_raw        # N, N m
geometry_msgs/Wrench ext_wrench_in_base
"""

_GENERATION_2 = """\
# Generation 2 (the project's reconstruction): generation 1 with the camera pose and the
# external wrench in the TCP frame.
std_msgs/Header header
float64[7] q
float64[7] theta
float64[7] dq
float64[7] dtheta
float64[7] tau
float64[7] tau_des
float64[7] tau_dot
float64[7] tau_ext
geometry_msgs/Pose tcp_pose
geometry_msgs/Pose tcp_pose_des
geometry_msgs/Twist tcp_vel
geometry_msgs/Pose cam_pose
geometry_msgs/Pose flange_pose
geometry_msgs/Wrench ft_sensor_raw
geometry_msgs/Wrench ext_wrench_in_tcp
geometry_msgs/Wrench ext_wrench_in_base
"""

_GENERATION_3 = """\
# Generation 3, the current driver's (the project's reconstruction): arrays sized by the
# robot's joints, stamped poses, twist and wrenches.
std_msgs/Header header
uint64 robot_timestamp    # the controller's clock (ns)
float64[] q
float64[] theta
float64[] dq
float64[] dtheta
float64[] tau
float64[] tau_dot
float64[] tau_ext
float64[] tau_interact
float64[] temperature     # joint temperatures (degC)
geometry_msgs/PoseStamped tcp_pose
geometry_msgs/TwistStamped tcp_twist
geometry_msgs/PoseStamped flange_pose
geometry_msgs/WrenchStamped raw_ft_sensor
geometry_msgs/WrenchStamped tcp_wrench_local
geometry_msgs/WrenchStamped tcp_wrench
geometry_msgs/WrenchStamped raw_tcp_wrench_local
geometry_msgs/WrenchStamped raw_tcp_wrench
"""

#: ``.msg`` text of each generation of ``flexiv_msgs/msg/RobotStates``.
ROBOT_STATES_MSG = {1: _GENERATION_1, 2: _GENERATION_2, 3: _GENERATION_3}

#: ``.msg`` text of ``flexiv_msgs/msg/GripperStates`` (the project's reconstruction).
GRIPPER_STATES_MSG = """\
std_msgs/Header header
float64 width             # finger opening (m)
float64 force             # grasp force (N)
float64 max_width         # the gripper's stroke (m)
bool is_moving
"""

_GENERATION_FIELDS = {
    generation: frozenset(name for name, _ in get_types_from_msg(text, ROBOT_STATES_TYPE)[ROBOT_STATES_TYPE][1])
    for generation, text in ROBOT_STATES_MSG.items()
}


def robot_states_generation(msg: object) -> int:
    """The generation (1, 2 or 3) of a decoded ``RobotStates`` message, from its field names.
    Raises ValueError for fields that match no generation."""
    # rosbags messages are dataclasses, with their type name as the field __msgtype__
    fields = frozenset(f.name for f in dataclasses.fields(msg) if not f.name.startswith("__"))
    for generation, names in _GENERATION_FIELDS.items():
        if fields == names:
            return generation
    nearest = min(_GENERATION_FIELDS, key=lambda g: len(fields ^ _GENERATION_FIELDS[g]))
    known = _GENERATION_FIELDS[nearest]
    raise ValueError(
        f"RobotStates fields match no known generation; the nearest, generation {nearest}, has "
        f"{sorted(known - fields)} besides and not {sorted(fields - known)}"
    )


def project_types(generation: int = CURRENT_GENERATION) -> dict:
    """The project's types (``RobotStates`` of ``generation``, ``GripperStates``) as a rosbags
    types dict, for :meth:`Typestore.register`."""
    if generation not in ROBOT_STATES_MSG:
        raise ValueError(f"RobotStates generation {generation} is not one of {sorted(ROBOT_STATES_MSG)}")
    return get_types_from_msg(ROBOT_STATES_MSG[generation], ROBOT_STATES_TYPE) | get_types_from_msg(
        GRIPPER_STATES_MSG, GRIPPER_STATES_TYPE
    )


def _with_project_types(store: Typestore, generation: int) -> Typestore:
    store.register(project_types(generation))
    return store


def typestore(generation: int = CURRENT_GENERATION) -> Typestore:
    """A new ROS 2 Humble typestore with the project's types added."""
    return _with_project_types(get_typestore(Stores.ROS2_HUMBLE), generation)


def ros1_typestore(generation: int = CURRENT_GENERATION) -> Typestore:
    """A new ROS 1 Noetic typestore with the project's types added (their ``Header`` has ``seq``)."""
    return _with_project_types(get_typestore(Stores.ROS1_NOETIC), generation)


@functools.cache
def default_typestore(ros_version: int) -> Typestore:
    """The shared, read-only store for recordings without definitions (``ros_version`` 1 or 2)."""
    return ros1_typestore() if ros_version == 1 else typestore()
