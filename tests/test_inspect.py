"""inspect_mcap: third-party fixtures (facts from shared/fixtures/mcap/README.md) and a log we write ourselves."""

from __future__ import annotations

from pathlib import Path

import pytest

from rwmu_data.demo import DemoLogConfig, write_demo_log
from rwmu_data.errors import IngestError
from rwmu_data.inspect_mcap import McapInspection, format_inspection, inspect_mcap

# The repo is checked out next to shared/ (here and in CI).
FIXTURES = Path(__file__).resolve().parents[2] / "shared" / "fixtures" / "mcap"
FIXTURE_FILES = [p.relative_to(FIXTURES).as_posix() for p in sorted(FIXTURES.rglob("*.mcap"))]  # [] if absent


def fixture(rel: str) -> McapInspection:
    path = FIXTURES / rel
    if not path.is_file():
        pytest.skip(f"MCAP fixture {path} not present")
    return inspect_mcap(path)


def test_fixture_folder_has_all_eight_files():
    if not FIXTURES.is_dir():
        pytest.skip(f"no fixture folder at {FIXTURES}")
    assert len(FIXTURE_FILES) == 8, FIXTURE_FILES


@pytest.mark.parametrize("rel", FIXTURE_FILES)
def test_every_fixture_inspects_and_formats(rel):
    insp = fixture(rel)
    assert not insp.truncated and insp.profile is not None and insp.library
    assert insp.size_bytes == (FIXTURES / rel).stat().st_size
    for c in insp.channels:
        assert (c.decodes is False) == bool(c.decode_error), c
        if c.message_count:
            assert c.decodes is not None and c.first_log_time_ns <= c.last_log_time_ns
    table = format_inspection(insp)
    assert all(c.topic in table for c in insp.channels)
    assert f"{insp.message_count:,} on" in table


# (file, topic, message count, decodes) from the fixtures README and from running inspect_mcap.
KNOWN = [
    ("rosbag2/talker.mcap", "/rosout", 10, True),
    ("rosbag2/talker.mcap", "/topic", 10, True),
    ("rosbag2/talker.mcap", "/parameter_events", 0, None),
    ("rosbag2/cdr_test_0.mcap", "/test_topic", 3, True),
    ("rosbag2/cdr_test_0.mcap", "/array_topic", 4, True),
    ("rosbag2/wrong_rmw_test_0.mcap", "/test_topic", 3, False),
    ("rosbag2/wrong_rmw_test_0.mcap", "/array_topic", 4, False),
    ("rosbag2/only_services.mcap", "/add_two_ints/_service_event", 12, False),
    ("rosbag2/topics_and_services.mcap", "/parameter_events", 7, True),
    ("rosbag2/topics_and_services.mcap", "/add_two_ints/_service_event", 6, False),
    ("rosbag2/topics_and_services.mcap", "/add_two_ints2/_service_event", 0, False),  # its .srv schema fails to parse
    ("rosbag2/rewriter_a_0.mcap", "a_empty", 100, True),
    ("rosbag2/rewriter_a_0.mcap", "b_basictypes", 50, True),
    ("rosbag2/test_bag_for_seek_0.mcap", "topic1", 5, True),  # old-style type name: the ROS 2 decoder copes
    ("lichtblick/example_logs.mcap", "/rosout", 1000, True),
    ("lichtblick/example_logs.mcap", "mouse", 111, True),
]


@pytest.mark.parametrize(("rel", "topic", "count", "decodes"), KNOWN)
def test_known_fixture_facts(rel, topic, count, decodes):
    c = fixture(rel).channel(topic)
    assert (c.message_count, c.decodes) == (count, decodes), c


def test_wrong_encoding_reason_names_the_encoding():
    for c in fixture("rosbag2/wrong_rmw_test_0.mcap").channels:
        assert c.message_encoding == "wrong_format" and "wrong_format" in c.decode_error


def test_service_schema_reason_is_the_srv_separator():
    c = fixture("rosbag2/only_services.mcap").channel("/add_two_ints/_service_event")
    assert c.schema_name == "example_interfaces/srv/AddTwoInts_Event" and "---" in c.decode_error
    # Both ROS 2 decoders were tried, and the reason says why each refused.
    text = format_inspection(fixture("rosbag2/only_services.mcap"))
    assert "NO: rosbags: TypesysError" in text and "mcap_ros2: InvalidFieldDefinition: ---" in text


def test_fixture_types_and_encodings():
    talker = fixture("rosbag2/talker.mcap")
    assert (talker.profile, talker.message_count) == ("ros2", 20)
    assert talker.channel("/rosout").schema_name == "rcl_interfaces/msg/Log"
    assert talker.channel("/topic").rate_hz == pytest.approx(2.0, rel=0.05)  # the talker publishes at 2 Hz
    assert fixture("rosbag2/test_bag_for_seek_0.mcap").channel("topic1").schema_name == "test_msgs/BasicTypes"
    mouse = fixture("lichtblick/example_logs.mcap").channel("mouse")
    assert (mouse.schema_name, mouse.schema_encoding, mouse.message_encoding) == ("MouseEvent", "jsonschema", "json")


@pytest.fixture(scope="module")
def demo_inspection(tmp_path_factory) -> McapInspection:
    path = write_demo_log(tmp_path_factory.mktemp("inspect") / "demo.mcap", "anymal_d",
                          DemoLogConfig(duration_s=2.0, habits="real"))
    return inspect_mcap(path)


# 2 s at `hz` is 2 * hz + 1 ticks; 1% are dropped at random (never the action), so rates and counts dip a little.
@pytest.mark.parametrize(("topic", "hz"), [("/joint_states", 400), ("/imu", 400), ("/odometry", 200),
                                          ("/contacts", 100), ("/cmd_vel", 50), ("/policy/action", 50)])
def test_demo_log_counts_and_rates(demo_inspection, topic, hz):
    c = demo_inspection.channel(topic)
    ticks = 2 * hz + 1
    assert 0.95 * ticks <= c.message_count <= ticks
    assert c.rate_hz == pytest.approx(hz, rel=0.03)
    if topic == "/policy/action":
        assert c.message_count == ticks


def test_demo_log_every_channel_decodes(demo_inspection):
    assert demo_inspection.channel("/episode").message_count == 2  # start and end markers
    assert all(c.decodes for c in demo_inspection.channels), [c for c in demo_inspection.channels if not c.decodes]
    assert not demo_inspection.truncated and demo_inspection.library.startswith("mcap-python")
    assert demo_inspection.duration_s == pytest.approx(2.01, abs=0.005)  # end marker 10 ms after the last tick
    table = format_inspection(demo_inspection)
    assert "sensor_msgs/msg/JointState" in table and "NO:" not in table


def test_not_mcap_raises_ingest_error(tmp_path):
    path = tmp_path / "notes.mcap"
    path.write_text("not a recording")
    with pytest.raises(IngestError, match="notes.mcap"):
        inspect_mcap(path)


def test_metadata_records_are_shown(tmp_path):
    """A log's MCAP metadata (how rwmu-data collect made it) reaches inspect's table and JSON; fixtures have none."""
    from rwmu_data.robot_log import RobotLogWriter

    with RobotLogWriter(tmp_path / "m.mcap") as w:
        w.metadata("rwmu.collect", {"tier": "perturbed", "action_noise": 0.8})
        w.array("/policy/action", 1_000, [0.0, 1.0])
    insp = inspect_mcap(tmp_path / "m.mcap")
    assert insp.metadata == {"rwmu.collect": {"tier": "perturbed", "action_noise": "0.8"}}
    assert "metadata:  rwmu.collect: tier=perturbed, action_noise=0.8" in format_inspection(insp)
    assert insp.to_json()["metadata"] == insp.metadata
    assert inspect_mcap(tmp_path / "m.mcap").channel("/policy/action").message_count == 1
    if FIXTURE_FILES:  # rosbag2 stores its bag description as one long YAML value: shown on one short line
        assert fixture("rosbag2/talker.mcap").metadata == {}
        bag = fixture("rosbag2/only_services.mcap")
        assert list(bag.metadata) == ["rosbag2"] and "storage_identifier: mcap" in \
            bag.metadata["rosbag2"]["serialized_metadata"]
        line = next(x for x in format_inspection(bag).splitlines() if x.startswith("metadata:"))
        assert line.startswith("metadata:  rosbag2: serialized_metadata=version: 8 storage_identifier: mcap") and \
            line.endswith(" chars)") and len(line) < 140
