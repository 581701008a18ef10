"""The log schema: the project's types in both typestores, the RobotStates generations told
apart, topic and joint names matched by suffix."""

from __future__ import annotations

import numpy as np
import pytest

from assemlm.logs import schema


def _fields(store, msgtype: str) -> list[str]:
    return [name for name, _ in store.fielddefs[msgtype][1]]


def test_the_typestores_hold_the_project_types():
    ros2, ros1 = schema.typestore(), schema.ros1_typestore()
    for store in (ros2, ros1):
        assert _fields(store, schema.GRIPPER_STATES_TYPE) == ["header", "width", "force", "max_width", "is_moving"]
        assert "tau_interact" in _fields(store, schema.ROBOT_STATES_TYPE)  # the current generation by default
        assert "sensor_msgs/msg/JointState" in store.fielddefs
    assert _fields(ros1, "std_msgs/msg/Header")[0] == "seq" and "seq" not in _fields(ros2, "std_msgs/msg/Header")
    assert "cam_pose" in _fields(schema.typestore(2), schema.ROBOT_STATES_TYPE)
    assert schema.default_typestore(2) is schema.default_typestore(2)
    assert schema.typestore() is not schema.typestore()  # fresh stores: registering into one changes no other
    with pytest.raises(ValueError, match="generation 4"):
        schema.project_types(4)


@pytest.mark.parametrize("generation", [1, 2, 3])
@pytest.mark.parametrize("ros_version", [1, 2])
def test_a_decoded_message_tells_its_generation(generation, ros_version):
    store = (schema.ros1_typestore if ros_version == 1 else schema.typestore)(generation)
    fields = dict(store.fielddefs[schema.ROBOT_STATES_TYPE][1])
    assert len(fields) == {1: 15, 2: 17, 3: 19}[generation]
    assert (fields["q"][0].name == "ARRAY") == (generation < 3)  # float64[7] before, float64[] now
    raw = {1: store.serialize_ros1, 2: store.serialize_cdr}[ros_version]
    decode = {1: store.deserialize_ros1, 2: store.deserialize_cdr}[ros_version]
    msg = _zeros(store, schema.ROBOT_STATES_TYPE)
    assert (
        schema.robot_states_generation(decode(raw(msg, schema.ROBOT_STATES_TYPE), schema.ROBOT_STATES_TYPE))
        == generation
    )


def _zeros(store, msgtype: str):
    """A message of ``msgtype`` with every field zero (arrays of 7)."""
    kwargs = {}
    for name, (kind, detail) in store.fielddefs[msgtype][1]:
        if kind.name in ("ARRAY", "SEQUENCE"):
            kwargs[name] = np.zeros(7)
        elif kind.name == "BASE":
            kwargs[name] = "" if detail[0] == "string" else 0
        else:
            kwargs[name] = _zeros(store, detail)
    return store.types[msgtype](**kwargs)


def test_fields_of_no_generation_are_refused():
    store = schema.typestore()
    not_robot_states = _zeros(store, "geometry_msgs/msg/Pose")
    with pytest.raises(ValueError, match="match no known generation; the nearest"):
        schema.robot_states_generation(not_robot_states)


def test_topics_match_by_suffix_at_a_slash():
    topics = [
        "/Rizon4s_123/tcp_pose",
        "/Rizon4s_456/tcp_pose",
        "/Rizon4s_123/my_tcp_pose",
        "/tcp_pose/raw",
        "/joint_states",
    ]
    assert schema.match_topic("/tcp_pose", topics) == ["/Rizon4s_123/tcp_pose", "/Rizon4s_456/tcp_pose"]
    assert schema.match_topic("tcp_pose", topics) == ["/Rizon4s_123/tcp_pose", "/Rizon4s_456/tcp_pose"]
    assert schema.match_topic("/Rizon4s_123/tcp_pose", topics) == ["/Rizon4s_123/tcp_pose"]
    assert schema.match_topic(schema.JOINT_STATES, topics) == ["/joint_states"]
    assert schema.match_topic("/pose", topics) == []
    assert schema.serial_topic("Rizon4s-062281", schema.TCP_POSE) == "/Rizon4s_062281/tcp_pose"
    assert schema.serial_topic("Rizon4s-062281", "tcp_pose") == "/Rizon4s_062281/tcp_pose"


def test_joints_match_by_suffix():
    names = [f"Rizon4s_123_joint{k}" for k in (7, 1, 2, 3, 4, 5, 6)]
    assert schema.joint_order(names) == [1, 2, 3, 4, 5, 6, 0]
    assert schema.joint_order(["arm/joint1", "joint11"], ["joint1"]) == [0]
    with pytest.raises(ValueError, match="'joint2' is missing"):
        schema.joint_order(["joint1", "xjoint2"], ["joint1", "joint2"])
    with pytest.raises(ValueError, match="'joint1' is ambiguous"):
        schema.joint_order(["a_joint1", "b_joint1"], ["joint1"])
