"""Tests of tools.recording.foxglove: Foxglove messages from a real in-process run, validated against the published
schemas."""
from __future__ import annotations

import json
import math

import jsonschema
import numpy as np
import pytest

from tools.analysis.states import summarize
from tools.recording import foxglove
from tools.recording.foxglove import FoxgloveChannels, circuit_colour, schema, to_json_bytes
from tools.recording.reader import RECORDING_EPOCH_NS
from tools.recording.recorder import world_config_payload
from tools.run.inproc import default_agents, run_inproc
from world import protocol as wire
from world.protocol.scenario import Scenario

KEYS = wire.Keys()


@pytest.fixture(scope="module")
def run():
    """(key, payload) of a real 3-robot run of 60 simulated seconds, the world's config first."""
    scenario = Scenario()
    messages = [(KEYS.config, world_config_payload(scenario))]
    run_inproc(scenario, default_agents(3, seed=2), 2, 60.0, sink=lambda key, payload: messages.append((key, payload)))
    return messages


@pytest.fixture(scope="module")
def produced(run):
    channels = FoxgloveChannels(RECORDING_EPOCH_NS)
    out = [message for key, payload in run for message in channels.feed(key, payload)]
    assert channels.rejected == 0, channels.last_error
    return out


def validator(name: str):
    published = schema(name)
    jsonschema.Draft202012Validator.check_schema(published)
    return jsonschema.Draft202012Validator(published)


def colour_of(rgba) -> dict:
    return dict(zip("rgba", rgba))


def test_every_message_of_a_real_run_validates_against_its_schema(produced):
    validators = {}
    for message in produced:
        document = json.loads(to_json_bytes(message.message))   # what a channel carries
        assert document == json.loads(json.dumps(message.message))   # plain JSON, the same with either encoder
        if message.schema not in validators:
            validators[message.schema] = validator(message.schema)
        validators[message.schema].validate(document)
    robots = ("r0", "r1", "r2")
    topics = {message.topic: message.schema for message in produced}
    assert topics == {"/arena": "foxglove.SceneUpdate", "/scene": "foxglove.SceneUpdate",
                      "/tf": "foxglove.FrameTransforms", "/group": "vchain.GroupState",
                      **{f"/robot/{r}/laser": "foxglove.LaserScan" for r in robots},
                      **{f"/robot/{r}/status": "vchain.RobotStatus" for r in robots}}
    assert {schema("foxglove.SceneUpdate")["title"], schema("foxglove.LaserScan")["title"]} == {
        "foxglove.SceneUpdate", "foxglove.LaserScan"}   # the vendored published files


def test_the_validator_is_not_vacuous(produced):
    scan = next(m.message for m in produced if m.schema == foxglove.LASER_SCAN)
    bad = dict(scan, timestamp={"sec": -1, "nsec": 0})
    with pytest.raises(jsonschema.ValidationError):
        validator(foxglove.LASER_SCAN).validate(bad)
    with pytest.raises(jsonschema.ValidationError):
        validator(foxglove.LASER_SCAN).validate({k: v for k, v in scan.items() if k != "ranges"})


def test_times_are_the_recording_epoch_plus_simulated_time_and_log_time_matches(run, produced):
    for message in produced:
        stamps = [message.message["timestamp"]] if "timestamp" in message.message else \
            [t["timestamp"] for t in message.message.get("transforms", [])] + \
            [e["timestamp"] for e in message.message.get("entities", [])]
        for stamp in stamps:
            assert stamp["sec"] * 10 ** 9 + stamp["nsec"] == message.log_time_ns
    states = [wire.decode(p) for k, p in run if k == KEYS.state]
    scenes = [m for m in produced if m.topic == "/scene"]
    assert [m.log_time_ns for m in scenes] == [RECORDING_EPOCH_NS + s.stamp_ns for s in states]


def test_laser_scans_follow_the_observations_at_the_laser_period(run, produced):
    observations = {(o.robot_id, o.stamp_ns): o for o in (wire.decode(p) for k, p in run if k.endswith("/obs"))}
    scans = [m for m in produced if m.topic == "/robot/r1/laser"]
    times = [m.log_time_ns for m in scans]
    assert all(b - a >= foxglove.LASER_PERIOD_S * 1e9 for a, b in zip(times, times[1:]))
    assert len(scans) >= 60 / foxglove.LASER_PERIOD_S - 1
    scan = scans[10].message
    obs = observations["r1", scans[10].log_time_ns - RECORDING_EPOCH_NS]
    assert scan["frame_id"] == "r1" and len(scan["ranges"]) == Scenario().laser.beams
    assert (scan["start_angle"], scan["end_angle"]) == pytest.approx((-math.pi / 2, math.pi / 2))
    assert np.allclose(scan["ranges"], obs.laser_ranges, atol=5e-4)


def test_transforms_put_each_robot_frame_at_its_true_pose(run, produced):
    state = [wire.decode(p) for k, p in run if k == KEYS.state][-1]
    transforms = [m for m in produced if m.topic == "/tf"][-1].message["transforms"]
    assert [t["child_frame_id"] for t in transforms] == list(state.robot_ids)
    for t, (x, y, theta) in zip(transforms, state.poses):
        assert t["parent_frame_id"] == "world"
        assert (t["translation"]["x"], t["translation"]["y"]) == (x, y)
        assert (t["rotation"]["z"], t["rotation"]["w"]) == pytest.approx((math.sin(theta / 2), math.cos(theta / 2)))


def test_the_arena_shows_walls_the_block_and_beacons_coloured_by_circuit(produced):
    arena = next(m.message for m in produced if m.topic == "/arena")
    entities = {e["id"]: e for e in arena["entities"]}
    scenario = Scenario()
    walls = entities["arena/walls"]["cubes"]
    assert len(walls) == 4 + len(scenario.arena.walls) + 1   # border, inner walls, the solid block
    block = walls[-1]
    assert (block["size"]["x"], block["size"]["y"]) == pytest.approx((9.0, 4.6))
    for beacon in scenario.beacons:
        entity = entities[f"arena/beacon/{beacon.id}"]
        assert entity["cubes"][0]["color"] == colour_of(circuit_colour(beacon.circuit))
        value = scenario.referee.circuit_values[beacon.circuit - 1]
        assert entity["texts"][0]["text"] == f"{beacon.role} {beacon.circuit} (r={value:g})"
    assert circuit_colour(1) != circuit_colour(2) and circuit_colour(None) == foxglove.NO_CIRCUIT_COLOUR


def state_payload(stamp_s: float, robots: tuple[str, ...], carrying=None) -> bytes:
    return wire.encode(wire.WorldState(
        stamp_ns=int(stamp_s * 1e9), tick=int(stamp_s * 10), robot_ids=robots,
        poses=tuple((1.0 + i, 2.0, 0.5) for i in range(len(robots))),
        carrying=tuple(carrying or [False] * len(robots)), targets=tuple(-1 for _ in robots), values=(17.0, 14.0)))


def scripted(*payloads: tuple[str, bytes]) -> tuple[FoxgloveChannels, list]:
    channels = FoxgloveChannels(RECORDING_EPOCH_NS)
    out = [m for key, payload in [(KEYS.config, world_config_payload(Scenario()))] + list(payloads)
           for m in channels.feed(key, payload)]
    return channels, out


def arrival(stamp_s: float, robot: str, circuit: int, delivery: bool) -> tuple[str, bytes]:
    target = {(1, False): 0, (1, True): 1, (2, False): 2, (2, True): 3}[circuit, delivery]
    return KEYS.event("arrival"), wire.encode(wire.ArrivalEvent(int(stamp_s * 1e9), robot, target, circuit, delivery,
                                                               17.0 if circuit == 1 else 14.0))


def join(robot: str) -> tuple[str, bytes]:
    return KEYS.event("join"), wire.encode(wire.JoinEvent(0, robot, (1.0, 1.0, 0.0)))


def test_robots_are_coloured_by_the_circuit_of_their_last_target_and_grey_without_one():
    robots = ("r0", "r1", "r2")
    command = wire.Command(5, 500_000_000, "r1", 0.3, 0.0, 3, "approach sink 2: avoid obstacle")
    channels, out = scripted(*map(join, robots), arrival(0.2, "r0", 1, False), arrival(0.3, "r1", 1, False),
                             arrival(0.4, "r1", 2, True), (KEYS.cmd("r1"), wire.encode(command)),
                             (KEYS.state, state_payload(0.5, robots, carrying=[True, False, False])))
    scene = next(m.message for m in out if m.topic == "/scene")
    validator(foxglove.SCENE_UPDATE).validate(scene)
    robot = {e["id"]: e for e in scene["entities"]}
    assert robot["robot/r0"]["cubes"][0]["color"] == colour_of(circuit_colour(1))
    assert robot["robot/r1"]["cubes"][0]["color"] == colour_of(circuit_colour(2))   # its last target, not its first
    assert robot["robot/r2"]["cubes"][0]["color"] == colour_of(foxglove.NO_CIRCUIT_COLOUR)
    assert robot["robot/r1"]["texts"][0]["text"] == "r1: approach sink 2: avoid obstacle"
    assert robot["robot/r0"]["texts"][0]["text"] == "r0 (carrying)" and len(robot["robot/r0"]["cubes"]) == 2
    group = next(m.message for m in out if m.topic == "/group")
    assert (group["state"], group["high"], group["low"], group["unassigned"]) == ("unassigned", 1, 1, 1)
    assert group["deliveries"] == {"circuit2": 1.0}


def test_a_robot_that_leaves_is_deleted_from_the_scene():
    _, out = scripted((KEYS.state, state_payload(0.5, ("r0", "r1"))), (KEYS.state, state_payload(1.0, ("r0",))))
    first, second = [m.message for m in out if m.topic == "/scene"]
    assert first["deletions"] == [] and [e["id"] for e in second["entities"]] == ["robot/r0"]
    assert [(d["id"], d["type"]) for d in second["deletions"]] == [("robot/r1", 0)]
    validator(foxglove.SCENE_UPDATE).validate(second)


def test_group_values_agree_with_the_analysis_of_the_same_events(run, produced):
    events = [wire.decode(p) for k, p in run if "/world/event/" in k]
    summary = summarize(events)
    last = [m.message for m in produced if m.topic == "/group"][-1]
    assert last["deliveries"] == {f"circuit{c}": float(n) for c, n in sorted(summary.deliveries.items())}
    assert last["robots"] == 3 and last["high"] + last["low"] + last["unassigned"] == 3
    assert last["values"] == {"circuit1": 17.0, "circuit2": 14.0} and last["high_circuit"] == 1
    weighted = sum(10.0 if c == 1 else 1.0 for c, n in summary.deliveries.items() for _ in range(n))
    assert last["performance_per_min"] == pytest.approx(weighted / (60.0 / 60.0), rel=0.02)


def test_robot_status_names_the_applicable_q_values(run, produced):
    statuses = [wire.decode(p) for k, p in run if k == KEYS.status("r2")]
    message = [m.message for m in produced if m.topic == "/robot/r2/status"][-1]
    status = statuses[-1]
    q = status.q_values   # [carrying][action], actions source1, sink1, source2, sink2
    assert message["q"] == {"empty": {"source1": q[0], "source2": q[2]}, "carrying": {"sink1": q[5], "sink2": q[7]}}
    assert (message["cumulative_reward"], message["avoidances"], message["carrying"]) == (
        status.cumulative_reward, status.avoidances, status.carrying)
    assert message["target_circuit"] == Scenario().beacon(status.target).circuit


def test_a_bad_message_is_counted_and_skipped_not_raised():
    channels = FoxgloveChannels(RECORDING_EPOCH_NS)
    mismatched = wire.encode(wire.WorldState(0, 0, ("r0", "r1"), ((0.0, 0.0, 0.0),), (False,), (-1,), (17.0, 14.0)))
    not_a_scenario = wire.encode(wire.WorldConfig({"arena": {"width": -3}}, (17.0, 14.0)))
    assert channels.feed(KEYS.state, mismatched) == [] and channels.rejected == 1
    assert channels.feed(KEYS.config, not_a_scenario) == [] and channels.rejected == 2
    assert channels.feed(KEYS.state, b"\xc1 not msgpack") == [] and channels.rejected == 3
    assert "arena" in channels.last_error or "msgpack" in channels.last_error
    # without the world's config there is no laser geometry: no scans, but robots, poses and values still
    obs = wire.Observation(0, 0, "r0", (1.0, 1.0, 0.0), np.ones(181, "<f4"), (), (), False, False, None, False)
    assert channels.feed(KEYS.obs("r0"), wire.encode(obs)) == []
    assert {m.topic for m in channels.feed(KEYS.state, state_payload(0.5, ("r0",)))} == {"/tf", "/scene", "/group"}


def test_a_circuit_has_the_same_colour_in_foxglove_as_in_the_pngs():
    from matplotlib.colors import to_rgba

    from tools.analysis import render
    for circuit in range(1, 8):
        assert foxglove.circuit_colour(circuit) == pytest.approx(to_rgba(render.circuit_colour(circuit))), circuit
    assert foxglove.circuit_colour(None) == pytest.approx(to_rgba(render.NO_CIRCUIT_COLOUR))


# ---------------------------------------------------------------- three circuits
def three_circuit_arrival(stamp_s: float, robot: str, circuit: int, delivery: bool) -> tuple[str, bytes]:
    target = 2 * (circuit - 1) + int(delivery)   # three-circuits.toml: source 2n - 2, sink 2n - 1
    return KEYS.event("arrival"), wire.encode(wire.ArrivalEvent(int(stamp_s * 1e9), robot, target, circuit, delivery,
                                                               1.0))


def test_the_group_over_three_circuits_counts_each_circuit_from_the_most_valuable_down():
    from world.protocol.scenario import load

    values = (14.0, 17.0, 15.5)   # circuit 2 the most valuable, then 3, then 1
    robots = ("r0", "r1", "r2", "r3", "r4")
    channels = FoxgloveChannels(RECORDING_EPOCH_NS)
    stream = [(KEYS.config, world_config_payload(load("three-circuits"))),
              (KEYS.event("values"), wire.encode(wire.ValuesEvent(0, values))), *map(join, robots),
              three_circuit_arrival(1.0, "r0", 2, False), three_circuit_arrival(1.1, "r1", 2, False),
              three_circuit_arrival(1.2, "r2", 3, False), three_circuit_arrival(1.3, "r3", 1, False),
              three_circuit_arrival(2.0, "r0", 2, True),
              (KEYS.state, wire.encode(wire.WorldState(int(2.5e9), 25, robots, tuple((1.0, 1.0, 0.0) for _ in robots),
                                                       (False,) * 5, (-1,) * 5, values))),
              three_circuit_arrival(3.0, "r4", 1, False), three_circuit_arrival(3.5, "r1", 3, True),
              (KEYS.state, wire.encode(wire.WorldState(int(4e9), 40, robots, tuple((1.0, 1.0, 0.0) for _ in robots),
                                                       (False,) * 5, (-1,) * 5, values)))]
    out = [m for key, payload in stream for m in channels.feed(key, payload)]
    first, second = [m for m in out if m.topic == "/group"]
    assert first.schema == second.schema == foxglove.GROUP_STATE_K
    # r4 has reached no target yet: unassigned, but the circuits' counts are there
    assert first.message["state"] == "unassigned" and first.message["unassigned"] == 1
    assert (first.message["order"], first.message["counts"]) == ([2, 3, 1], [2, 1, 1])
    assert (first.message["high"], first.message["low"], first.message["high_circuit"]) == (2, 2, 2)
    # r4 on circuit 1, r1 moved to circuit 3: 1 robot on circuit 2, 2 on 3, 2 on 1
    assert second.message["state"] == "1:2:2" and second.message["counts"] == [1, 2, 2]
    assert (second.message["high"], second.message["low"], second.message["unassigned"]) == (1, 4, 0)
    assert second.message["deliveries"] == {"circuit2": 1.0, "circuit3": 1.0}
    assert second.message["performance_per_min"] == pytest.approx((10.0 + 1.0) / (4.0 / 60.0))   # 10 high, 1 other
    check = validator(foxglove.GROUP_STATE_K)
    check.validate(json.loads(to_json_bytes(second.message)))
    with pytest.raises(jsonschema.ValidationError):
        check.validate({k: v for k, v in second.message.items() if k != "counts"})


def test_the_two_circuit_group_state_and_its_schema_stay_without_counts(produced):
    group = [m for m in produced if m.topic == "/group"]
    assert {m.schema for m in group} == {foxglove.GROUP_STATE}
    assert all("counts" not in m.message and "order" not in m.message for m in group)
    assert "counts" not in schema(foxglove.GROUP_STATE)["properties"]


def test_a_viewer_that_joins_after_the_values_event_takes_the_circuits_from_the_config():
    from world.protocol.scenario import load

    robots = ("r0", "r1", "r2")
    channels = FoxgloveChannels(RECORDING_EPOCH_NS)
    stream = [(KEYS.config, world_config_payload(load("three-circuits"))),   # values 17, 15.5, 14; no values event
              three_circuit_arrival(1.0, "r0", 3, False), three_circuit_arrival(1.1, "r1", 1, False),
              three_circuit_arrival(1.2, "r2", 3, False),
              (KEYS.state, wire.encode(wire.WorldState(int(2e9), 20, robots, tuple((1.0, 1.0, 0.0) for _ in robots),
                                                       (False,) * 3, (-1,) * 3, (17.0, 15.5, 14.0))))]
    group = [m for key, payload in stream for m in channels.feed(key, payload) if m.topic == "/group"]
    assert [m.schema for m in group] == [foxglove.GROUP_STATE_K]
    assert group[0].message["state"] == "1:0:2" and group[0].message["counts"] == [1, 0, 2]
