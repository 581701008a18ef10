"""The reader's cases: definitions in the file or from the typestore, topics by suffix, rosbag2
metadata that hides messages, split recordings, compressed and unsorted chunks, unknown types,
service events, and empty, truncated, unclosed and corrupt files."""

from __future__ import annotations

import random
import re
import shutil
import sqlite3
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.writer import Writer as McapWriter
from rosbags.highlevel import AnyReader
from rosbags.rosbag1 import Reader as Ros1Reader
from rosbags.rosbag1 import Writer as Ros1Writer

from assemlm.logs import schema
from assemlm.logs.reader import RecordingError, open_recording
from assemlm.logs.writer import RobotLogWriter
from tests.logs import (
    PERIOD_NS,
    SERIAL,
    SUFFIXES,
    assert_read_back,
    pose,
    recording_path,
    storage_file,
    tick,
    write_trial,
)

FORMATS = list(SUFFIXES)
#: Offered QoS profiles as real recorders store them in metadata.yaml (a YAML text).
RECORDER_QOS = (
    "- history: 3\n  depth: 0\n  reliability: 1\n  durability: 2\n  deadline:\n    sec: 0\n"
    "    nsec: 0\n  lifespan:\n    sec: 0\n    nsec: 0\n  liveliness: 1\n"
    "  liveliness_lease_duration:\n    sec: 0\n    nsec: 0\n  avoid_ros_namespace_conventions: false"
)


def read(path, **options) -> tuple[list, object]:
    with open_recording(path) as recording:
        return list(recording.messages(**options)), recording.report


@pytest.mark.parametrize("fmt", FORMATS)
def test_without_definitions_the_typestore_decodes(tmp_path, fmt):
    path = recording_path(tmp_path, fmt)
    written = write_trial(path, fmt, definitions=False)
    messages, report = read(path)
    assert_read_back(written, messages)
    states = next(m.data for m in messages if m.topic.endswith(schema.ROBOT_STATES))
    assert schema.robot_states_generation(states) == schema.CURRENT_GENERATION
    assert report.skipped_unknown == {} and report.error is None


def test_without_definitions_an_older_generation_does_not_decode(tmp_path):
    """The typestore holds the current generation only: older ones need their definitions."""
    path = tmp_path / "old.mcap"
    with RobotLogWriter(path, SERIAL, "mcap", robot_states_generation=1, definitions=False) as w:
        w.tcp_pose(1, pose(0))
        w.robot_states(2)
    with pytest.raises(RecordingError, match=r"message 2 of this read .* cannot be decoded as flexiv_msgs") as error:
        read(path)
    assert str(path) in str(error.value) and error.value.messages_read == 1


def test_split_recordings_decode_each_file_with_its_definitions(tmp_path):
    """Three ROS 1 bags of one recording, interleaved in time, each with another RobotStates
    generation: one stream in time order, each message decoded as its file defines it."""
    written, paths = [], []
    for generation in (1, 2, 3):
        paths.append(tmp_path / "split" / f"rec_{generation}.bag")
        written += write_trial(paths[-1], "ros1", every=3, offset=generation - 1, robot_states_generation=generation)
    for source in (paths, tmp_path / "split"):
        with open_recording(source) as recording:
            assert recording.format == "ros1" and recording.files == paths
            assert recording.topics[schema.JOINT_STATES].count == 30
            messages = list(recording.messages())
        assert_read_back(written, messages)
        for m in messages:
            if m.topic.endswith(schema.ROBOT_STATES):
                assert schema.robot_states_generation(m.data) == (m.stamp_ns // PERIOD_NS - 1) % 3 + 1


def test_a_rosbag2_directory_of_several_storage_files(tmp_path):
    directory = tmp_path / "split"
    first = write_trial(directory / "split_0.mcap", "mcap", every=2, offset=0)
    written = first + write_trial(directory / "split_1.mcap", "mcap", every=2, offset=1)
    counts = {t: sum(w[0] == t for w in written) for t, _, _ in written}
    with open_recording(directory / "split_0.mcap") as recording:
        types = {name: info.msgtype for name, info in recording.topics.items()}
    metadata = {
        "rosbag2_bagfile_information": {
            "version": 9,
            "storage_identifier": "mcap",
            "relative_file_paths": ["split_0.mcap", "split_1.mcap"],
            "compression_format": "",
            "compression_mode": "",
            "message_count": len(written),
            "topics_with_message_count": [
                {
                    "message_count": n,
                    "topic_metadata": {
                        "name": t,
                        "type": types[t],
                        "serialization_format": "cdr",
                        "offered_qos_profiles": [],
                    },
                }
                for t, n in counts.items()
            ],
        }
    }
    (directory / "metadata.yaml").write_text(yaml.safe_dump(metadata))
    messages, report = read(directory)
    assert_read_back(written, messages)
    assert report.notes == []
    (directory / "split_1.mcap").unlink()
    with pytest.raises(RecordingError, match="split_1.mcap: listed in .*metadata.yaml but missing") as error:
        read(directory)
    assert error.value.messages_read == len(first)


@pytest.mark.parametrize("storage", ["rosbag2-mcap", "rosbag2-sqlite3"])
def test_rosbag2_metadata_that_hides_the_messages(tmp_path, storage):
    """Where metadata.yaml's QoS profiles differ from the storage's, rosbags' directory reader
    yields nothing (the shared talker samples are like this); the reader reads the storage."""
    path = tmp_path / "rec"
    written = write_trial(path, storage)
    metadata = yaml.safe_load((path / "metadata.yaml").read_text())
    for entry in metadata["rosbag2_bagfile_information"]["topics_with_message_count"]:
        entry["topic_metadata"]["offered_qos_profiles"] = RECORDER_QOS
    (path / "metadata.yaml").write_text(yaml.safe_dump(metadata))
    with AnyReader([path]) as reader:
        assert reader.message_count == len(written) and list(reader.messages()) == []
    messages, report = read(path)
    assert_read_back(written, messages)
    assert any(
        re.search(r"metadata yields no messages for .*/joint_states.*read the storage files directly", note)
        for note in report.notes
    )
    with open_recording(storage_file(path)) as recording:  # the storage file itself
        assert recording.format == ("mcap" if storage == "rosbag2-mcap" else "rosbag2")
        assert len(list(recording.messages())) == len(written) and recording.report.notes == []


def test_topics_are_matched_by_suffix(tmp_path):
    path = tmp_path / "rec.mcap"
    write_trial(path, "mcap")
    messages, report = read(path, topics=["tcp_pose", "/joint_states", "/nothing"])
    assert {m.topic for m in messages} == {"/Rizon4s_062281/tcp_pose", "/joint_states"}
    assert report.counts == {"/Rizon4s_062281/tcp_pose": 30, "/joint_states": 30}
    assert "no topic matches '/nothing'" in report.notes
    episode, _ = read(path, topics="episode")
    assert [m.topic for m in episode] == [schema.EPISODE] * 4


def _mcap_with_odd_channels(path: Path) -> None:
    """An MCAP file with a readable topic, one without schema, one whose definition names a
    type it does not define, one JSON encoded, and a service-event topic."""
    store = schema.typestore()
    with path.open("wb") as f:
        writer = McapWriter(f)
        writer.start(profile="ros2", library="test")
        text = writer.register_schema("std_msgs/msg/String", "ros2msg", b"string data")
        broken = writer.register_schema("vendor_msgs/msg/Broken", "ros2msg", b"vendor_msgs/Missing part")
        event = writer.register_schema("example_interfaces/srv/AddTwoInts_Event", "ros2msg", b"int64 a")
        channels = {
            "/chatter": writer.register_channel("/chatter", "cdr", text),
            "/vendor/secret": writer.register_channel("/vendor/secret", "cdr", 0),
            "/vendor/broken": writer.register_channel("/vendor/broken", "cdr", broken),
            "/json": writer.register_channel("/json", "json", 0),
            "/add_two_ints/_service_event": writer.register_channel("/add_two_ints/_service_event", "cdr", event),
        }
        hello = bytes(store.serialize_cdr(store.types["std_msgs/msg/String"](data="hello"), "std_msgs/msg/String"))
        for k, (topic, n) in enumerate(
            [
                ("/chatter", 2),
                ("/vendor/secret", 3),
                ("/vendor/broken", 2),
                ("/json", 1),
                ("/add_two_ints/_service_event", 2),
            ]
        ):
            for j in range(n):
                writer.add_message(channels[topic], log_time=10 * k + j, data=hello, publish_time=0)
        writer.finish()


def test_unknown_types_and_service_events_are_skipped_and_counted(tmp_path):
    path = tmp_path / "odd.mcap"
    _mcap_with_odd_channels(path)
    messages, report = read(path)
    assert [(m.topic, m.data.data) for m in messages] == [("/chatter", "hello")] * 2
    assert report.skipped_unknown == {"/vendor/secret": 3, "/vendor/broken": 2, "/json": 1}
    assert report.skipped_service == {"/add_two_ints/_service_event": 2}
    assert any("stored definition of vendor_msgs/msg/Broken is unusable" in note for note in report.notes)
    assert report.error is None
    with open_recording(path) as recording:
        assert recording.topics["/add_two_ints/_service_event"].msgtype == "example_interfaces/srv/AddTwoInts_Event"
        assert recording.topics["/vendor/secret"].count == 3
        assert len(list(recording.messages(["/chatter"]))) == 2 and recording.report.skipped_unknown == {}


def test_a_stored_definition_that_does_not_fit_gives_way_to_the_typestore(tmp_path):
    """Converted rosbag2 databases can hold truncated definitions (the shared talker does)."""
    path = tmp_path / "rec"
    written = write_trial(path, "rosbag2-sqlite3")
    with sqlite3.connect(storage_file(path)) as db:
        db.execute(
            "UPDATE message_definitions SET encoded_message_definition = 'string[] name' "
            "WHERE topic_type = 'sensor_msgs/msg/JointState'"
        )
    messages, report = read(path)
    assert_read_back(written, messages)
    assert sum("stored definition of sensor_msgs/msg/JointState does not fit" in note for note in report.notes) == 2


@pytest.mark.parametrize(
    "fmt,compression", [("ros1", "none"), ("ros1", "bz2"), ("ros1", "lz4"), ("mcap", "zstd"), ("mcap", "lz4")]
)
def test_compressed_chunks_out_of_time_order(tmp_path, fmt, compression):
    """Messages written out of time order: the chunks overlap in time; the reader still gives
    them in time order."""
    path = recording_path(tmp_path, fmt)
    written = []
    with RobotLogWriter(path, SERIAL, fmt, compression=compression, chunk_bytes=1024) as w:
        for k in random.Random(1).sample(range(60), 60):
            stamp, values = (k + 1) * PERIOD_NS, tick(k)
            w.joint_states(stamp, values["q"], values["dq"], values["tau"])
            w.tcp_pose(stamp, pose(k))
            written += [
                (schema.JOINT_STATES, stamp, np.stack([values["q"], values["dq"], values["tau"]])),
                (schema.serial_topic(SERIAL, schema.TCP_POSE), stamp, pose(k)),
            ]
    if fmt == "ros1":
        with Ros1Reader(path) as bag:
            ranges = [(c.start_time, c.end_time) for c in bag.chunk_infos]
        assert len(ranges) > 5 and any(b[0] < a[1] for a, b in zip(ranges, ranges[1:], strict=False))
    messages, _ = read(path)
    assert_read_back(written, messages)


def _copies(path: Path, tmp_path: Path, name: str) -> tuple[Path, Path]:
    """A copy of the recording ``path`` under ``tmp_path / name`` and its storage file."""
    copy = tmp_path / name / path.name
    copy.parent.mkdir()
    (shutil.copytree if path.is_dir() else shutil.copy)(path, copy)
    return copy, storage_file(copy)


def _read_both_ways(path: Path) -> tuple[list, RecordingError | None, list, object]:
    """(what messages() gave until it raised, the error or None, what on_error="report" kept,
    its report)."""
    got, error = [], None
    try:
        with open_recording(path) as recording:
            for m in recording.messages():
                got.append((m.topic, m.stamp_ns))
    except RecordingError as exc:
        error = exc
    with open_recording(path) as recording:
        kept = [(m.topic, m.stamp_ns) for m in recording.messages(on_error="report")]
        return got, error, kept, recording.report


@pytest.mark.parametrize("fmt", FORMATS)
def test_truncated_files_read_a_prefix_or_say_where(tmp_path, fmt):
    path = recording_path(tmp_path / "whole", fmt)
    write_trial(path, fmt, ticks=40, **({"chunk_bytes": 2048} if fmt in ("mcap", "ros1") else {}))
    full = [(m.topic, m.stamp_ns) for m in read(path)[0]]
    data = storage_file(path).read_bytes()
    size, partial_reads = len(data), 0
    for cut in sorted(
        {
            0,
            1,
            7,
            8,
            13,
            20,
            100,
            size // 5,
            size // 3,
            size // 2,
            2 * size // 3,
            size - 100,
            size - 37,
            size - 8,
            size - 1,
        }
    ):
        copy, storage = _copies(path, tmp_path, f"cut_{cut}")
        storage.write_bytes(data[:cut])
        got, error, kept, report = _read_both_ways(copy)
        assert got == full[: len(got)] and kept == got, cut
        if error is None:  # a cut in the index only: the scan reads everything
            assert got == full and report.error is None, cut
            continue
        assert str(storage) in str(error) and re.search(r"offset|chunk|message|empty|database", str(error)), error
        assert error.messages_read == len(got) and report.error == str(error)
        assert sum(report.counts.values()) == len(kept)
        partial_reads += 0 < len(got) < len(full)
    assert partial_reads >= (3 if fmt in ("mcap", "ros1") else 0)  # rosbags' 1 MiB chunks: one chunk here


@pytest.mark.parametrize("fmt", FORMATS)
def test_corrupt_bytes_read_a_prefix_or_say_where(tmp_path, fmt):
    path = recording_path(tmp_path / "whole", fmt)
    write_trial(path, fmt, ticks=40, **({"chunk_bytes": 2048} if fmt in ("mcap", "ros1") else {}))
    data = storage_file(path).read_bytes()
    rng, errors = random.Random(fmt), 0
    for trial in range(24):
        corrupt = bytearray(data)
        for offset in rng.sample(range(len(data)), 1 + trial % 3):
            corrupt[offset] ^= rng.randrange(1, 256)
        copy, storage = _copies(path, tmp_path, f"corrupt_{trial}")
        storage.write_bytes(bytes(corrupt))
        got, error, kept, report = _read_both_ways(copy)
        assert kept == got and report.error == (str(error) if error else None)
        if error is not None:
            errors += 1
            assert str(storage) in str(error) and error.messages_read == len(got)
    assert errors > 0


def test_a_corrupt_mcap_chunk_fails_its_checksum(tmp_path):
    path = tmp_path / "rec.mcap"
    write_trial(path, "mcap", compression="none", chunk_bytes=2048)
    data = bytearray(path.read_bytes())
    data[1000] ^= 0xFF  # inside the first chunk's records
    path.write_bytes(bytes(data))
    with pytest.raises(RecordingError, match=r"rec.mcap: chunk at offset \d+: checksum mismatch"):
        read(path)


@pytest.mark.parametrize("name", ["rec.mcap", "rec.bag", "rec.db3", "rosbag2"])
def test_empty_files(tmp_path, name):
    if name == "rosbag2":
        write_trial(tmp_path / name, "rosbag2-mcap", ticks=2)
        storage_file(tmp_path / name).write_bytes(b"")
    else:
        (tmp_path / name).write_bytes(b"")
    with open_recording(tmp_path / name) as recording:
        assert recording.damage is not None
        assert list(recording.messages(on_error="report")) == []
        assert re.search(r"empty|not a database|missing tables", recording.report.error)
    with pytest.raises(RecordingError, match=re.escape(str(tmp_path / name))):
        read(tmp_path / name)


def test_an_unclosed_ros1_bag_is_scanned(tmp_path):
    """A recorder killed before closing leaves no index: the chunks written are read."""
    path = tmp_path / "killed.bag"
    store = schema.ros1_typestore()
    writer = Ros1Writer(path)
    writer.chunk_threshold = 1024
    writer.open()
    connection = writer.add_connection("/chatter", "std_msgs/msg/String", typestore=store)
    for k in range(200):
        writer.write(
            connection,
            k,
            bytes(store.serialize_ros1(store.types["std_msgs/msg/String"](data=f"m{k}"), "std_msgs/msg/String")),
        )
    writer.abort()
    messages, report = read(path)
    assert 100 < len(messages) < 200 and [m.data.data for m in messages] == [f"m{k}" for k in range(len(messages))]
    assert any("not closed (no index): scanned the chunks" in note for note in report.notes)


def test_an_unfinished_mcap_file_is_scanned(tmp_path):
    path = tmp_path / "killed.mcap"
    store = schema.typestore()
    with path.open("wb") as f:
        writer = McapWriter(f, chunk_size=1024)
        writer.start(profile="ros2", library="test")
        schema_id = writer.register_schema("std_msgs/msg/String", "ros2msg", b"string data")
        channel = writer.register_channel("/chatter", "cdr", schema_id)
        for k in range(200):
            raw = store.serialize_cdr(store.types["std_msgs/msg/String"](data=f"m{k}"), "std_msgs/msg/String")
            writer.add_message(channel, log_time=k, data=bytes(raw), publish_time=k)
    got, error, kept, report = _read_both_ways(path)
    assert 100 < len(got) < 200 and kept == got
    assert re.search(r"killed.mcap: truncated: the file ends at offset \d+, before its data-end record", str(error))
    assert any("no footer" in note for note in report.notes)


@pytest.mark.parametrize("fmt", ["mcap", "ros1"])
def test_the_reader_holds_one_chunk_at_a_time(tmp_path, fmt):
    """The peak memory of a read does not grow with the file (4x the chunks: not 4x the peak)."""
    peaks = []
    for clouds in (40, 160):
        path = recording_path(tmp_path, fmt, f"clouds_{clouds}")
        with RobotLogWriter(path, SERIAL, fmt, chunk_bytes=1 << 16) as w:
            for k in range(clouds):
                w.cloud(k, "fixed", np.full((2000, 3), k, dtype=np.float32), "world")
        with open_recording(path) as recording:
            tracemalloc.start()
            for message in recording.messages():
                assert message.data.width == 2000
            peaks.append(tracemalloc.get_traced_memory()[1])
            tracemalloc.stop()
    assert peaks[1] < 1.5 * peaks[0] + (1 << 18), peaks


def test_what_is_not_a_recording_is_a_value_error(tmp_path):
    (tmp_path / "notes.txt").write_text("not a bag")
    (tmp_path / "empty").mkdir()
    write_trial(tmp_path / "a.bag", "ros1", ticks=1)
    write_trial(tmp_path / "b.mcap", "mcap", ticks=1)
    for path, problem in [
        (tmp_path / "missing.mcap", "missing.mcap is not a recording: no such file"),
        (tmp_path / "notes.txt", "notes.txt is not a recording"),
        (tmp_path / "empty", "empty is not a recording: a directory without"),
        ([tmp_path / "a.bag", tmp_path / "b.mcap"], "a.bag: one recording's files are of one kind"),
        ([tmp_path / "a.bag", tmp_path / "empty"], "empty is not a recording file"),
        ([], "needs at least one path"),
    ]:
        with pytest.raises(ValueError, match=problem):
            open_recording(path)
    with open_recording(tmp_path / "a.bag") as recording, pytest.raises(ValueError, match="on_error"):
        recording.messages(on_error="ignore")
