"""The wire contract: round trips, pinned bytes, rejection of malformed payloads, key expressions."""
from __future__ import annotations

import math
from dataclasses import fields

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from world import protocol as wire
from world.protocol import (MAX_PAYLOAD_BYTES, MAX_SPEED_ABS, PROTOCOL_VERSION, ArrivalEvent, Command, Keys,
                            Observation, ProtocolError, check_namespace, decode, encode, message_types)

LASER = np.linspace(0.05, 8.0, 181, dtype=np.float32)
LASER[3] = np.float32(1.0e-40)     # a subnormal must survive too
LASER[4] = np.float32(-0.0)

SAMPLES = {
    "Observation": Observation(
        tick=12, stamp_ns=1_200_000_000, robot_id="r2", pose=(1.5, -2.25, 0.75), laser_ranges=LASER,
        beacons=((1.0, 1.2, -0.3), (-1.0, 3.5, 0.9)), blobs=((0.1, 1.0, 20.0),), stalled=False, carrying=True,
        arrival=(1.0, 1.0, 17.0), final=False),
    "Command": Command(tick=12, stamp_ns=1_200_000_000, robot_id="r2", linear=0.4, angular=-1.2, target=3,
                       behaviour="approach sink 2: target-location"),
    "AgentStatus": wire.AgentStatus(stamp_ns=5, robot_id="r0", controller="vc", carrying=False, target=0,
                                    q_values=(0.1, -0.05, 3.0, 2.5, 0.0, 1.0, -1.0, 7.5), cumulative_reward=-3.0,
                                    avoidances=4, decisions=9),
    "JoinEvent": wire.JoinEvent(stamp_ns=0, robot_id="r11", pose=(4.0, 3.2, 0.0)),
    "RemovalEvent": wire.RemovalEvent(stamp_ns=99, robot_id="r4", reason="liveliness lost"),
    "ArrivalEvent": ArrivalEvent(stamp_ns=7, robot_id="r1", target=2, circuit=2, delivery=False, reward=14.0),
    "ValuesEvent": wire.ValuesEvent(stamp_ns=8, values=(14.0, 17.0)),
    "RunEvent": wire.RunEvent(stamp_ns=0, phase="start", robots=("r0", "r1", "r2"), seed=1234),
    "WorldState": wire.WorldState(stamp_ns=500_000_000, tick=5, robot_ids=("r0", "r1"),
                                  poses=((1.0, 2.0, 0.5), (3.0, 4.0, -0.5)), carrying=(True, False),
                                  targets=(1, -1), values=(17.0, 14.0)),
    "Progress": wire.Progress(tick=100, stamp_ns=10_000_000_000, end_ns=18_000_000_000_000, robots=6,
                              phase="running", wall_seconds=1.5),
    "WorldConfig": wire.WorldConfig(scenario={"name": "paper", "arena": {"width": 12.0, "height": 8.0}},
                                    values=(17.0, 14.0)),
    "SetValues": wire.SetValues(values=(10.0, 20.0)),
    "ValuesReply": wire.ValuesReply(accepted=False, values=(17.0, 14.0), error="need 2 values"),
}

GOLDEN_COMMAND = Command(tick=42, stamp_ns=4_200_000_000, robot_id="r3", linear=0.25, angular=-0.5, target=1,
                         behaviour="approach sink 1: avoid")
GOLDEN_COMMAND_HEX = (
    "89a17601a474797065a7436f6d6d616e64a47469636b2aa87374616d705f6e73cefa56ea00a8726f626f745f6964a27233"
    "a66c696e656172cb3fd0000000000000a7616e67756c6172cbbfe0000000000000a674617267657401a96265686176696f7572"
    "b6617070726f6163682073696e6b20313a2061766f6964")
GOLDEN_ARRIVAL = ArrivalEvent(stamp_ns=36_000_000_000, robot_id="r0", target=1, circuit=1, delivery=True,
                              reward=17.0)
GOLDEN_ARRIVAL_HEX = (
    "88a17601a474797065ac4172726976616c4576656e74a87374616d705f6e73cf0000000861c46800a8726f626f745f6964"
    "a27230a674617267657401a76369726375697401a864656c6976657279c3a6726577617264cb4031000000000000")


def body_of(msg) -> dict:
    return msgpack.unpackb(encode(msg), raw=False)


def pack(body: dict) -> bytes:
    return msgpack.packb(body, use_bin_type=True)


def command_body(**changes) -> dict:
    body = body_of(SAMPLES["Command"])
    body.update(changes)
    return body


def rejects(payload, expected=None) -> ProtocolError:
    with pytest.raises(ProtocolError) as info:
        decode(payload, expected)
    return info.value


def assert_same_message(decoded, original) -> None:
    assert type(decoded) is type(original)
    for f in fields(original):
        got, want = getattr(decoded, f.name), getattr(original, f.name)
        if isinstance(want, np.ndarray):
            assert isinstance(got, np.ndarray) and got.dtype == np.float32
            assert got.tobytes() == want.astype("<f4").tobytes(), f.name
        else:
            assert got == want, f.name


# ---------------------------------------------------------------- round trips
def test_samples_cover_every_registered_message_type():
    assert set(SAMPLES) == set(message_types())


@pytest.mark.parametrize("name", sorted(SAMPLES))
def test_round_trip_keeps_every_field(name):
    original = SAMPLES[name]
    assert_same_message(decode(encode(original)), original)


@pytest.mark.parametrize("name", sorted(SAMPLES))
def test_round_trip_with_expected_type(name):
    original = SAMPLES[name]
    assert type(decode(encode(original), type(original))) is type(original)


def test_laser_ranges_round_trip_bit_exactly():
    decoded = decode(encode(SAMPLES["Observation"]), Observation)
    assert decoded.laser_ranges.shape == (181,)
    assert decoded.laser_ranges.tobytes() == LASER.tobytes()
    assert math.copysign(1.0, decoded.laser_ranges[4]) == -1.0


def test_observation_without_arrival_round_trips_none():
    obs = Observation(tick=0, stamp_ns=0, robot_id="r0", pose=(0.0, 0.0, 0.0),
                      laser_ranges=np.full(181, 8.0, np.float32), beacons=(), blobs=(), stalled=True,
                      carrying=False, arrival=None, final=True)
    decoded = decode(encode(obs))
    assert decoded.arrival is None and decoded.beacons == () and decoded.stalled and decoded.final


def test_encode_refuses_non_messages():
    with pytest.raises(TypeError):
        encode({"v": 1, "type": "Command"})


# ---------------------------------------------------------------- golden bytes
def test_command_wire_bytes_are_pinned():
    assert encode(GOLDEN_COMMAND).hex() == GOLDEN_COMMAND_HEX


def test_arrival_event_wire_bytes_are_pinned():
    assert encode(GOLDEN_ARRIVAL).hex() == GOLDEN_ARRIVAL_HEX


def test_golden_command_bytes_decode_to_expected_fields():
    msg = decode(bytes.fromhex(GOLDEN_COMMAND_HEX), Command)
    assert (msg.tick, msg.stamp_ns, msg.robot_id, msg.linear, msg.angular, msg.target, msg.behaviour) == (
        42, 4_200_000_000, "r3", 0.25, -0.5, 1, "approach sink 1: avoid")


def test_golden_arrival_bytes_decode_to_expected_fields():
    msg = decode(bytes.fromhex(GOLDEN_ARRIVAL_HEX), ArrivalEvent)
    assert (msg.stamp_ns, msg.robot_id, msg.target, msg.circuit, msg.delivery, msg.reward) == (
        36_000_000_000, "r0", 1, 1, True, 17.0)


# ---------------------------------------------------------------- rejections
@pytest.mark.parametrize("payload", [b"", b"\xc1", b"hello world", b"\xff\xfe\xfd", b"\x92\x01"],
                         ids=["empty", "never-used-byte", "text", "garbage", "truncated-array"])
def test_decode_rejects_non_msgpack(payload):
    rejects(payload)


@pytest.mark.parametrize("cut", [1, 5, 20, -1])
def test_decode_rejects_truncated_payload(cut):
    rejects(encode(SAMPLES["Command"])[:cut])


def test_decode_rejects_trailing_bytes():
    rejects(encode(SAMPLES["Command"]) + b"\x00")


@pytest.mark.parametrize("value", [7, [1, 2], "Command", None, 1.5, b"bin"])
def test_decode_rejects_top_level_non_map(value):
    rejects(pack(value))


@pytest.mark.parametrize("version", [0, 2, PROTOCOL_VERSION + 1, "1", None])
def test_decode_rejects_wrong_version(version):
    assert "version" in str(rejects(pack(command_body(v=version))))


def test_decode_rejects_missing_version():
    body = command_body()
    del body["v"]
    rejects(pack(body))


@pytest.mark.parametrize("version", [True, 1.0])
def test_decode_rejects_non_integer_version_equal_to_one(version):
    rejects(pack(command_body(v=version)))


@pytest.mark.parametrize("name", ["Nope", "", "command", "CHECKS", None, 3])
def test_decode_rejects_unknown_type(name):
    rejects(pack(command_body(type=name)))


@pytest.mark.parametrize("name", [["Command"], {"a": 1}])
def test_decode_rejects_unhashable_type_with_protocol_error(name):
    rejects(pack(command_body(type=name)))


def test_decode_rejects_expected_type_mismatch():
    message = str(rejects(encode(SAMPLES["Command"]), Observation))
    assert "Observation" in message and "Command" in message


@pytest.mark.parametrize("field", ["tick", "stamp_ns", "robot_id", "linear", "angular", "target", "behaviour"])
def test_decode_rejects_missing_field(field):
    body = command_body()
    del body[field]
    assert field in str(rejects(pack(body)))


@pytest.mark.parametrize("field,value", [
    ("linear", "0.5"), ("angular", "fast"), ("tick", True), ("target", False), ("tick", 1.0), ("target", 2.5),
    ("stamp_ns", "1"), ("robot_id", 1), ("behaviour", 3), ("behaviour", "x" * 257), ("linear", None),
    ("linear", [0.1]), ("linear", True), ("tick", 1 << 63),
])
def test_decode_rejects_wrong_typed_command_field(field, value):
    assert field in str(rejects(pack(command_body(**{field: value}))))


@pytest.mark.parametrize("field", ["linear", "angular"])
@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_decode_rejects_non_finite_speed(field, value):
    rejects(pack(command_body(**{field: value})))


@pytest.mark.parametrize("value", [MAX_SPEED_ABS * 1.001, -MAX_SPEED_ABS * 1.001, 1e300])
def test_decode_rejects_linear_speed_beyond_limit(value):
    rejects(pack(command_body(linear=value)))


def test_decode_accepts_speed_at_the_limit():
    assert decode(pack(command_body(linear=MAX_SPEED_ABS, angular=-MAX_SPEED_ABS))).linear == MAX_SPEED_ABS


@pytest.mark.parametrize("robot_id", ["", "r", "R1", "robot1", "r01", "r-1", "r1234567", "1", "r1/x", "r 1", "*"])
def test_decode_rejects_bad_robot_id(robot_id):
    rejects(pack(command_body(robot_id=robot_id)))


def test_decode_rejects_robot_id_with_trailing_newline():
    rejects(pack(command_body(robot_id="r1\n")))


def observation_body(**changes) -> dict:
    body = body_of(SAMPLES["Observation"])
    body.update(changes)
    return body


@pytest.mark.parametrize("size", [1, 3, 5, 723])
def test_decode_rejects_laser_bytes_not_multiple_of_four(size):
    assert "laser_ranges" in str(rejects(pack(observation_body(laser_ranges=b"\x00" * size))))


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_decode_rejects_non_finite_laser(bad):
    laser = np.full(181, 8.0, np.float32)
    laser[90] = bad
    rejects(pack(observation_body(laser_ranges=laser.tobytes())))


def test_decode_rejects_laser_as_list_of_floats():
    rejects(pack(observation_body(laser_ranges=[8.0] * 181)))


def test_decode_rejects_laser_larger_than_64_kib():
    rejects(pack(observation_body(laser_ranges=np.zeros(16 * 1024 + 1, np.float32).tobytes())))


@pytest.mark.parametrize("field,value", [
    ("pose", [1.0, 2.0]), ("pose", [1.0, 2.0, "x"]), ("beacons", [[1.0, 2.0]]), ("blobs", [1.0, 2.0, 3.0]),
    ("arrival", [1.0, 2.0]), ("arrival", [1.0, math.nan, 17.0]), ("stalled", 0), ("carrying", "yes"),
    ("final", None),
])
def test_decode_rejects_malformed_observation_field(field, value):
    assert field in str(rejects(pack(observation_body(**{field: value}))))


@pytest.mark.parametrize("robots", [5, None, 1.5, True])
def test_decode_rejects_non_list_robots_with_protocol_error(robots):
    body = body_of(SAMPLES["RunEvent"])
    body["robots"] = robots
    rejects(pack(body))


def test_decode_rejects_map_as_robot_list():
    body = body_of(SAMPLES["RunEvent"])
    body["robots"] = {"r0": 1}
    rejects(pack(body))


def padded_command(size: int) -> bytes:
    """A valid Command with an extra (ignored) binary field that makes the payload exactly `size` bytes."""
    base = len(pack(command_body(pad=b"")))        # the empty pad costs a 2-byte bin8 header
    return pack(command_body(pad=b"\x00" * (size - base + 2 - 5)))   # a large pad has a 5-byte bin32 header


def test_decode_rejects_payload_over_the_size_limit():
    payload = padded_command(MAX_PAYLOAD_BYTES + 1)
    assert len(payload) == MAX_PAYLOAD_BYTES + 1
    assert "too large" in str(rejects(payload))


def test_decode_accepts_payload_exactly_at_the_size_limit():
    payload = padded_command(MAX_PAYLOAD_BYTES)
    assert len(payload) == MAX_PAYLOAD_BYTES
    assert decode(payload, Command) == SAMPLES["Command"]


# ---------------------------------------------------------------- fuzzing
REGISTERED = tuple(message_types().values())

msgpack_values = st.recursive(
    st.none() | st.booleans() | st.integers(-(1 << 63), (1 << 64) - 1) | st.floats(allow_nan=True)
    | st.text(max_size=20) | st.binary(max_size=40),
    lambda children: st.lists(children, max_size=5) | st.dictionaries(st.text(max_size=8), children, max_size=5),
    max_leaves=12)


def assert_valid_command(msg: Command) -> None:
    assert type(msg) is Command
    assert type(msg.tick) is int and type(msg.stamp_ns) is int and type(msg.target) is int
    assert wire.valid_robot_id(msg.robot_id) and isinstance(msg.behaviour, str)
    for speed in (msg.linear, msg.angular):
        assert type(speed) is float and math.isfinite(speed) and abs(speed) <= MAX_SPEED_ABS


@settings(max_examples=400, deadline=None)
@given(st.binary(max_size=300))
def test_fuzz_arbitrary_bytes_decode_or_protocol_error(payload):
    try:
        msg = decode(payload)
    except ProtocolError:
        return
    assert isinstance(msg, REGISTERED)


@settings(max_examples=400, deadline=None)
@given(st.binary(max_size=200), st.integers(0, 150))
def test_fuzz_corrupted_command_bytes_decode_or_protocol_error(noise, at):
    good = encode(SAMPLES["Command"])
    payload = good[:at] + noise + good[at + len(noise):]
    try:
        msg = decode(payload)
    except ProtocolError:
        return
    assert isinstance(msg, REGISTERED)


COMMAND_FIELDS = ["v", "tick", "stamp_ns", "robot_id", "linear", "angular", "target", "behaviour"]


@settings(max_examples=500, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(COMMAND_FIELDS), msgpack_values)
def test_fuzz_command_with_one_field_replaced(field, value):
    payload = pack(command_body(**{field: value}))
    try:
        msg = decode(payload, Command)
    except ProtocolError:
        return
    assert_valid_command(msg)
    assert getattr(msg, field, None) == value or field == "v"


@settings(max_examples=200, deadline=None)
@given(st.none() | st.booleans() | st.integers() .filter(lambda i: -(1 << 63) <= i < (1 << 64))
       | st.floats() | st.text(max_size=20) | st.binary(max_size=20))
def test_fuzz_scalar_type_name_decodes_or_protocol_error(name):
    try:
        msg = decode(pack(command_body(type=name)))
    except ProtocolError:
        return
    assert isinstance(msg, REGISTERED)


# ---------------------------------------------------------------- keys
def test_robot_key_builders():
    keys = Keys("lab")
    assert keys.obs("r3") == "lab/robot/r3/obs"
    assert keys.cmd("r3") == "lab/robot/r3/cmd"
    assert keys.status("r3") == "lab/robot/r3/status"
    assert keys.alive_robot("r3") == "lab/alive/robot/r3"
    assert keys.all_cmds == "lab/robot/*/cmd"
    assert keys.alive_robots == "lab/alive/robot/*"


def test_world_key_builders():
    keys = Keys("lab/run-1")
    assert keys.event("arrival") == "lab/run-1/world/event/arrival"
    assert keys.all_events == "lab/run-1/world/event/*"
    assert keys.alive_world == "lab/run-1/alive/world"
    assert keys.everything == "lab/run-1/**"


def test_default_namespace_is_vc():
    assert Keys().obs("r0") == "vc/robot/r0/obs"


@pytest.mark.parametrize("builder", ["obs", "cmd", "status", "alive_robot"])
@pytest.mark.parametrize("robot_id", ["r0", "r7", "r123456"])
def test_robot_of_parses_robot_keys(builder, robot_id):
    keys = Keys("vc/sub")
    assert keys.robot_of(getattr(keys, builder)(robot_id)) == robot_id


@pytest.mark.parametrize("key", [
    "vc/world/state", "vc/alive/world", "vc/alive/recorder", "vc/world/event/arrival", "vc/robot/*/cmd",
    "vc/robot/bad/obs", "vc/robot/r01/obs", "other/robot/r1/obs", "vcx/robot/r1/obs", "vc", "",
    "vc/alive/robot/r1/extra", "vc/alive/robot", "robot/r1/obs",
])
def test_robot_of_returns_none_for_other_keys(key):
    assert Keys("vc").robot_of(key) is None


@pytest.mark.parametrize("namespace", ["", " ", "v c", "*", "**", "vc/*", "vc/**", "/vc", "vc/", "a//b", "vc?",
                                       "vc#", "vc$", None, 3])
def test_check_namespace_rejects_invalid(namespace):
    with pytest.raises(ValueError):
        check_namespace(namespace)


def test_keys_constructor_rejects_invalid_namespace():
    with pytest.raises(ValueError):
        Keys("vc/**")


def test_check_namespace_rejects_trailing_newline():
    with pytest.raises(ValueError):
        check_namespace("vc\n")


@pytest.mark.parametrize("namespace", ["vc", "run-1", "lab/run_2/a-b", "X9"])
def test_check_namespace_accepts_valid(namespace):
    assert check_namespace(namespace) == namespace
