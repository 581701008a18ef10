"""The third-party ROS recordings in ``../shared/data/ros_samples`` (see its README) read in full:
their message counts match their metadata, and the stream matches rosbags reading the same
storage files."""

from __future__ import annotations

import pytest
import yaml
from rosbags.highlevel import AnyReader

from assemlm.logs.reader import open_recording
from assemlm.logs.schema import default_typestore
from tests.conftest import SHARED_DATA

pytestmark = pytest.mark.shared_data
SAMPLES = SHARED_DATA / "ros_samples"
ROSBAG2 = ["talker_mcap", "talker_sqlite3", "cdr_test_mcap"]


@pytest.fixture(autouse=True)
def _samples_present():
    if not SAMPLES.is_dir():
        pytest.skip(f"the shared ROS samples are absent: {SAMPLES} does not exist")


def _metadata_counts(directory) -> dict[str, int]:
    info = yaml.safe_load((directory / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    return {t["topic_metadata"]["name"]: t["message_count"] for t in info["topics_with_message_count"]}


def _read(path) -> tuple[list, object, dict]:
    with open_recording(path) as recording:
        return list(recording.messages()), recording.report, {n: i.count for n, i in recording.topics.items()}


def _rosbags_stream(paths) -> list[tuple[str, int]]:
    with AnyReader(paths, default_typestore=default_typestore(2)) as reader:
        return [(c.topic, stamp) for c, stamp, _ in reader.messages()]


@pytest.mark.parametrize("name", ROSBAG2)
def test_rosbag2_samples_read_their_metadata_counts(name):
    directory = SAMPLES / "rosbag2" / name
    counts = _metadata_counts(directory)
    messages, report, topics = _read(directory)
    assert topics == counts and report.error is None and report.skipped_unknown == {}
    assert report.counts == {topic: n for topic, n in counts.items() if n}
    assert sum(counts.values()) == len(messages) == {"cdr_test_mcap": 7}.get(name, 20)
    storage = [p for p in directory.iterdir() if p.suffix in (".mcap", ".db3")]
    if name != "talker_sqlite3":  # rosbags reads its stored (truncated) definitions, and fails
        assert [(m.topic, m.stamp_ns) for m in messages] == _rosbags_stream(storage)
    if name.startswith("talker"):  # the README's trap: rosbags yields nothing from the directory
        assert _rosbags_stream([directory]) == []
        assert any("metadata yields no messages for /topic, /rosout" in note for note in report.notes)
        assert [m.data.data for m in messages if m.topic == "/topic"] == [f"Hello, world! {k}" for k in range(10)]


def test_the_talker_database_definitions_give_way_to_the_typestore():
    messages, report, _ = _read(SAMPLES / "rosbag2" / "talker_sqlite3" / "talker.db3")
    assert any("stored definition of rcl_interfaces/msg/Log does not fit" in note for note in report.notes)
    logs = [m.data for m in messages if m.topic == "/rosout"]
    assert len(logs) == 10 and logs[0].msg == "Publishing: 'Hello, world! 0'" and logs[0].name == "minimal_publisher"


def test_cdr_edge_cases_decode_as_rosbags_decodes_them():
    directory = SAMPLES / "rosbag2" / "cdr_test_mcap"
    messages, _, _ = _read(directory)
    with AnyReader([directory / "cdr_test_0.mcap"]) as reader:
        expected = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages()]
    assert [repr(m.data) for m in messages] == [repr(e) for e in expected]


def test_the_ros1_example_bag_reads_its_8647_messages():
    path = SAMPLES / "ros1" / "example.bag"
    messages, report, topics = _read(path)
    assert len(messages) == sum(topics.values()) == 8647 and report.counts == topics
    assert [(m.topic, m.stamp_ns) for m in messages] == _rosbags_stream([path])
    with AnyReader([path]) as reader:
        first = {}
        for c, _, raw in reader.messages():
            first.setdefault(c.topic, repr(reader.deserialize(raw, c.msgtype)))
    assert {m.topic: repr(m.data) for m in reversed(messages)} == first


def test_the_ros1_bag_without_messages():
    messages, report, topics = _read(SAMPLES / "ros1" / "no-messages.bag")
    assert messages == [] and topics == {} and report.error is None
