"""`vchain export --ros2`: a real recording (with a value change and a breakdown) exported, and the bag read back with
rosbags' AnyReader, which knows no type but those the bag defines: every message decodes, and the counts, values and
stamps are the recording's (the ranges to the bit, the stamps to the nanosecond), as are metadata.yaml's counts."""
from __future__ import annotations

import math
from collections import defaultdict

import numpy as np
import pytest
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore
from ruamel.yaml import YAML

from tests.tools.recordings import make_recording
from tools.cli import main as vchain
from tools.recording.reader import read_recording
from world import protocol as wire

VALUES_TICK, BREAKDOWN_TICK = 150, 301   # the breakdown on an odd tick: the next scan is an extra one


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """(the recording's messages decoded, as (topic, log time, message); the bag's, as (topic, type, log time,
    message); the bag directory)."""
    root = tmp_path_factory.mktemp("ros2")

    def on_tick(loop):
        if loop.world.tick == VALUES_TICK:
            loop.on_set_values((20.0, 14.0))
        if loop.world.tick == BREAKDOWN_TICK:
            return loop.on_leave("r1", "breakdown")
        return None

    make_recording(root / "run.mcap", robots=3, sim_seconds=45.0, seed=2, on_tick=on_tick)
    assert vchain(["export", "--ros2", str(root / "run.mcap"), "-o", str(root / "bag")]) == 0
    source = [(topic, t, wire.decode(payload)) for topic, t, payload in read_recording(root / "run.mcap")
              if not topic.startswith("/")]   # the raw channels, not the recorder's Foxglove ones
    with AnyReader([root / "bag"], default_typestore=get_typestore(Stores.EMPTY)) as reader:
        bag = [(c.topic, c.msgtype, t, reader.deserialize(raw, c.msgtype)) for c, t, raw in reader.messages()]
    return source, bag, root / "bag"


def of_type(source, cls, robot=None):
    return [(t, m) for _, t, m in source if isinstance(m, cls) and (robot is None or m.robot_id == robot)]


def on_topic(bag, topic):
    return [(t, m) for name, _, t, m in bag if name == topic]


def stamp_ns(header) -> int:
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


def test_every_message_decodes_from_the_bags_own_definitions_and_the_types_are_ros_2s(exported):
    _, bag, _ = exported
    types = {topic: msgtype for topic, msgtype, _, _ in bag}
    assert types["/r0/scan"] == "sensor_msgs/msg/LaserScan" and types["/r0/odom"] == "nav_msgs/msg/Odometry"
    assert types["/r0/cmd_vel"] == "geometry_msgs/msg/Twist" and types["/tf"] == "tf2_msgs/msg/TFMessage"
    assert types["/arena_markers"] == types["/robot_markers"] == "visualization_msgs/msg/MarkerArray"
    assert types["/vchain/arrivals"] == "vchain_msgs/msg/Arrival"
    assert types["/r2/status"] == "vchain_msgs/msg/RobotStatus"
    assert len(bag) > 3000


def test_the_file_is_rosbag2s_mcap_with_ros2msg_schemas_and_cdr(exported):
    _, _, bagdir = exported
    with open(bagdir / "bag.mcap", "rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        assert reader.get_header().profile == "ros2"
    assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
    assert {c.message_encoding for c in summary.channels.values()} == {"cdr"}


def test_scans_are_each_new_scan_of_each_robot_to_the_bit(exported):
    source, bag, _ = exported
    for robot in ("r0", "r1", "r2"):
        observations = of_type(source, wire.Observation, robot)
        # the laser runs at 5 Hz (every second tick), and scans anew when a robot leaves the arena
        expected = [(t, o) for t, o in observations if o.tick % 2 == 0 or o.tick == BREAKDOWN_TICK + 1]
        scans = on_topic(bag, f"/{robot}/scan")
        assert len(scans) == len(expected) > 100
        for (t, obs), (bag_t, scan) in zip(expected, scans):
            assert bag_t == t == stamp_ns(scan.header) and scan.header.frame_id == robot
            assert scan.ranges.dtype == np.float32 and scan.ranges.tobytes() == obs.laser_ranges.tobytes()
        assert scans[0][1].angle_min == np.float32(-math.pi / 2) and scans[0][1].range_max == 8.0   # float32 fields
        assert len(scans[0][1].ranges) == 181


def test_odometry_commands_and_statuses_are_the_recordings(exported):
    source, bag, _ = exported
    for robot in ("r0", "r1", "r2"):
        observations, odoms = of_type(source, wire.Observation, robot), on_topic(bag, f"/{robot}/odom")
        assert len(odoms) == len(observations)
        for (t, obs), (bag_t, odom) in zip(observations, odoms):
            pose = odom.pose.pose
            assert bag_t == t == stamp_ns(odom.header) and odom.child_frame_id == robot
            assert (pose.position.x, pose.position.y) == obs.pose[:2]
            assert math.isclose(math.remainder(2 * math.atan2(pose.orientation.z, pose.orientation.w)
                                               - obs.pose[2], 2 * math.pi), 0.0, abs_tol=1e-12)
        commands, twists = of_type(source, wire.Command, robot), on_topic(bag, f"/{robot}/cmd_vel")
        assert len(twists) == len(commands) > 100
        assert [(t, c.linear, c.angular) for t, c in commands] == [(t, m.linear.x, m.angular.z) for t, m in twists]
        statuses, bag_statuses = of_type(source, wire.AgentStatus, robot), on_topic(bag, f"/{robot}/status")
        assert len(bag_statuses) == len(statuses) > 0
        for (t, status), (bag_t, m) in zip(statuses, bag_statuses):
            assert bag_t == t == stamp_ns(m.header)
            assert (m.robot_id, m.controller, m.carrying, m.target, tuple(m.q_values), m.cumulative_reward,
                    m.avoidances, m.decisions) == (status.robot_id, status.controller, status.carrying,
                                                   status.target, status.q_values, status.cumulative_reward,
                                                   status.avoidances, status.decisions)


def test_true_poses_and_markers_follow_the_world_states(exported):
    source, bag, _ = exported
    states, tfs, markers = of_type(source, wire.WorldState), on_topic(bag, "/tf"), on_topic(bag, "/robot_markers")
    assert len(tfs) == len(markers) == len(states) > 50
    for (t, state), (bag_t, tf) in zip(states, tfs):
        assert bag_t == t and [x.child_frame_id for x in tf.transforms] == list(state.robot_ids)
        assert [(x.transform.translation.x, x.transform.translation.y) for x in tf.transforms] == \
            [pose[:2] for pose in state.poses]
        assert {x.header.frame_id for x in tf.transforms} == {"world"}
    after = [m for t, m in markers if t > BREAKDOWN_TICK * 100_000_000 + 1_704_067_200_000_000_000]
    deleted = {(x.ns, x.id) for x in after[0].markers if x.action == 2}
    assert {("robot/r1", i) for i in range(4)} <= deleted   # the broken-down robot's markers go
    assert all(x.ns != "robot/r1" for m in after[1:] for x in m.markers)


def test_events_and_the_arena_are_the_recordings(exported):
    source, bag, _ = exported
    arrivals, bag_arrivals = of_type(source, wire.ArrivalEvent), on_topic(bag, "/vchain/arrivals")
    assert len(bag_arrivals) == len(arrivals) > 0
    assert [(t, e.robot_id, e.target, e.circuit, e.delivery, e.reward) for t, e in arrivals] == \
        [(stamp_ns(m.header), m.robot_id, m.target, m.circuit, m.delivery, m.reward) for _, m in bag_arrivals]
    values = on_topic(bag, "/vchain/values")
    assert [(t, tuple(m.values)) for t, m in values] == [(t, e.values) for t, e in of_type(source, wire.ValuesEvent)]
    assert [tuple(m.values) for _, m in values] == [(17.0, 14.0), (20.0, 14.0)]
    events = [(m.robot_id, m.event, m.reason) for _, m in on_topic(bag, "/vchain/robot_events")]
    assert events == [("r0", "join", ""), ("r1", "join", ""), ("r2", "join", ""), ("r1", "removal", "breakdown")]
    arenas = on_topic(bag, "/arena_markers")
    assert len(arenas) == 2   # the config, and again for the new values the labels show
    labels = [x.text for x in arenas[1][1].markers if x.type == 9]
    assert "source 1 (r=20)" in labels and "sink 2 (r=14)" in labels


def test_metadata_yaml_counts_are_true(exported):
    _, bag, bagdir = exported
    counted = defaultdict(int)
    for topic, _, _, _ in bag:
        counted[topic] += 1
    info = YAML(typ="safe").load((bagdir / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["storage_identifier"] == "mcap" and info["message_count"] == len(bag)
    assert {t["topic_metadata"]["name"]: t["message_count"] for t in info["topics_with_message_count"]} == counted
    assert sum(f["message_count"] for f in info["files"]) == len(bag)


def test_bad_input_is_one_line_and_exit_2(exported, tmp_path, capsys):
    _, _, bagdir = exported
    (tmp_path / "notes.mcap").write_text("not a recording")
    for args in (["nope.mcap", "-o", str(tmp_path / "a")], [str(tmp_path / "notes.mcap"), "-o", str(tmp_path / "b")],
                 [str(bagdir / "bag.mcap"), "-o", str(tmp_path / "c")],   # MCAP, but rosbags', not a recording
                 [str(tmp_path / "notes.mcap"), "-o", str(bagdir)]):
        capsys.readouterr()
        assert vchain(["export", "--ros2", *args]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("vchain export: error: ")
    assert not (tmp_path / "a").exists() and not (tmp_path / "c").exists()
