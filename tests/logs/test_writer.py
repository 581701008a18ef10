"""Every format the writer writes reads back message by message, with the reader and with an
independent one (rosbags' AnyReader, mcap + mcap_ros2), in every compression and RobotStates
generation."""

from __future__ import annotations

import json

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader

from assemlm.logs import schema
from assemlm.logs.events import StepEnd, TrialStart, parse_event
from assemlm.logs.reader import open_recording
from assemlm.logs.writer import COMPRESSIONS, RobotLogWriter
from tests.logs import (
    SERIAL,
    SUFFIXES,
    assert_read_back,
    assert_same,
    matrix_of,
    pose,
    recording_path,
    tick,
    value_of,
    write_trial,
)

FORMATS = list(SUFFIXES)


@pytest.mark.parametrize("fmt,compression", [(f, c) for f in FORMATS for c in COMPRESSIONS[f]])
def test_every_format_and_compression_reads_back_message_by_message(tmp_path, fmt, compression):
    path = recording_path(tmp_path, fmt)
    written = write_trial(path, fmt, compression=compression)
    with open_recording(path) as recording:
        assert recording.format == {"mcap": "mcap", "ros1": "ros1"}.get(fmt, "rosbag2")
        counts = {topic: sum(t == topic for t, _, _ in written) for topic, _, _ in written}
        assert {name: info.count for name, info in recording.topics.items()} == counts
        messages = list(recording.messages())
        assert recording.report.counts == counts and recording.report.error is None
    assert_read_back(written, messages)


@pytest.mark.parametrize("fmt", ["rosbag2-mcap", "rosbag2-sqlite3", "ros1"])
def test_rosbags_reads_what_the_writer_wrote(tmp_path, fmt):
    path = recording_path(tmp_path, fmt)
    written = write_trial(path, fmt)
    with AnyReader([path]) as reader:  # the file's own definitions, no typestore
        read = [
            (c.topic, stamp, value_of(c.topic, reader.deserialize(raw, c.msgtype)))
            for c, stamp, raw in reader.messages()
        ]
    assert sorted((t, s) for t, s, _ in read) == sorted((t, s) for t, s, _ in written)
    by_key = {(t, s): v for t, s, v in read}
    for topic, stamp, value in written:
        assert_same(value, by_key[topic, stamp], f"{topic} at {stamp}")


def test_mcap_ros2_decodes_the_mcap_file(tmp_path):
    """The ``mcap`` format is standard: mcap_ros2 decodes it from its ros2msg schemas (into lists)."""
    path = tmp_path / "rec.mcap"
    written = write_trial(path, "mcap", ticks=5)
    with path.open("rb") as f:
        decoded = list(make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages())
    assert [(c.topic, m.log_time) for _, c, m, _ in decoded] == [(t, s) for t, s, _ in written]
    joints = next(d for _, c, _, d in decoded if c.topic == schema.JOINT_STATES)
    assert np.allclose(joints.position, tick(0)["q"]) and list(joints.name) == list(schema.JOINT_NAMES)
    states = next(d for _, c, _, d in decoded if c.topic.endswith(schema.ROBOT_STATES))
    assert states.tcp_pose.pose.position.x == pytest.approx(pose(0)[0, 3])


@pytest.mark.parametrize("fmt", FORMATS)
@pytest.mark.parametrize("generation", [1, 2, 3])
def test_robot_states_of_every_generation(tmp_path, fmt, generation):
    path = recording_path(tmp_path, fmt)
    wrench = [1.0, 2.0, 3.0, 0.1, 0.2, 0.3]
    values = {"q": np.linspace(0, 1, 7), "tcp_pose": pose(5), "flange_pose": pose(6)}
    values |= {"tcp_wrench": wrench} if generation == 3 else {"ext_wrench_in_base": wrench}
    with RobotLogWriter(path, SERIAL, fmt, robot_states_generation=generation) as w:
        w.robot_states(7, values)
        with pytest.raises(ValueError, match="has no fields"):
            w.robot_states(8, {"cam_pose" if generation != 2 else "tcp_twist": pose(0)})
    with open_recording(path) as recording:
        (message,) = recording.messages([schema.ROBOT_STATES])
    msg = message.data
    assert message.topic == "/Rizon4s_062281/flexiv_robot_states" and message.stamp_ns == 7
    assert schema.robot_states_generation(msg) == generation
    assert np.allclose(msg.q, values["q"])
    stamped = generation == 3
    assert np.allclose(matrix_of(msg.tcp_pose.pose if stamped else msg.tcp_pose), pose(5))
    assert np.allclose(matrix_of(msg.flange_pose.pose if stamped else msg.flange_pose), pose(6))
    force = (msg.tcp_wrench.wrench if stamped else msg.ext_wrench_in_base).force
    assert [force.x, force.y, force.z] == wrench[:3]
    assert np.allclose(msg.dq, 0) and len(msg.dq) == 7


@pytest.mark.parametrize("fmt", FORMATS)
def test_raw_messages_and_gripper_states(tmp_path, fmt):
    """``write`` takes a message object of the writer's types or its serialized bytes."""
    path = recording_path(tmp_path, fmt)
    with RobotLogWriter(path, SERIAL, fmt) as w:
        T = w.types
        header = T["std_msgs/msg/Header"](
            **({"seq": 0} if fmt == "ros1" else {}),
            stamp=T["builtin_interfaces/msg/Time"](sec=1, nanosec=2),
            frame_id="g",
        )
        states = T[schema.GRIPPER_STATES_TYPE](header=header, width=0.05, force=12.5, max_width=0.1, is_moving=True)
        w.write("/flexiv_gripper_node/gripper_states", schema.GRIPPER_STATES_TYPE, states, 10)
        text = T["std_msgs/msg/String"](data="hello")
        serialize = w.typestore.serialize_ros1 if fmt == "ros1" else w.typestore.serialize_cdr
        w.write("/chatter", "std_msgs/msg/String", bytes(serialize(text, "std_msgs/msg/String")), 11)
        with pytest.raises(ValueError, match="carries"):
            w.write("/chatter", "std_msgs/msg/Int32", T["std_msgs/msg/Int32"](data=1), 12)
    with open_recording(path) as recording:
        gripper, chatter = recording.messages()
    assert (gripper.data.width, gripper.data.force, gripper.data.max_width, gripper.data.is_moving) == (
        0.05,
        12.5,
        0.1,
        True,
    )
    assert gripper.data.header.frame_id == "g" and chatter.data.data == "hello"


def test_episode_takes_the_event_models(tmp_path):
    path = tmp_path / "rec.mcap"
    events = [
        TrialStart(task="t", seed=1, method="m", steps=1, simulated=False, model_run_id="run-7"),
        StepEnd(step=0, part="p", success=False, reason="jammed", errors={"angle_deg": 3.0}),
    ]
    with RobotLogWriter(path, SERIAL, "mcap") as w:
        for k, event in enumerate(events):
            w.episode(k, event)
    with open_recording(path) as recording:
        texts = [m.data.data for m in recording.messages()]
    assert [parse_event(text, f"{path} event {k}") for k, text in enumerate(texts)] == events
    assert json.loads(texts[0])["model_run_id"] == "run-7"


def test_the_default_is_the_twins_rosbag2_mcap(tmp_path):
    """``RobotLogWriter(path, serial)`` as the twin calls it: a rosbag2 directory, MCAP storage."""
    with RobotLogWriter(tmp_path / "trial", "Rizon4s-SIM0001") as w:
        w.tcp_pose(5, pose(0))
    assert sorted(p.name for p in (tmp_path / "trial").iterdir()) == ["metadata.yaml", "trial.mcap"]
    with pytest.raises(FileExistsError):
        RobotLogWriter(tmp_path / "trial", "x")


def test_writer_options_are_checked(tmp_path):
    with pytest.raises(ValueError, match="format"):
        RobotLogWriter(tmp_path / "a", SERIAL, "rosbag3")
    with pytest.raises(ValueError, match="compression"):
        RobotLogWriter(tmp_path / "a.bag", SERIAL, "ros1", compression="zstd")
    with pytest.raises(ValueError, match="chunk size"):
        RobotLogWriter(tmp_path / "a", SERIAL, "rosbag2-mcap", chunk_bytes=1024)
    with pytest.raises(ValueError, match="generation"):
        RobotLogWriter(tmp_path / "a", SERIAL, robot_states_generation=4)
