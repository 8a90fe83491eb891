"""The codec's fast paths for observations and commands give exactly what the general path gives: the same bytes
from encode, and from decode the same message or the same ProtocolError."""
from __future__ import annotations

import math

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from world import protocol as wire
from world.protocol import Command, Observation, ProtocolError, codec

LASER = np.linspace(0.05, 8.0, 181, dtype=np.float32)

OBSERVATION = Observation(
    tick=12, stamp_ns=1_200_000_000, robot_id="r2", pose=(1.5, -2.25, 0.75), laser_ranges=LASER,
    beacons=((1.0, 1.2, -0.3), (-1.0, 3.5, 0.9)), blobs=((0.1, 1.0, 20.0),), stalled=False, carrying=True,
    arrival=(1.0, 1.0, 17.0), final=False)
COMMAND = Command(tick=12, stamp_ns=1_200_000_000, robot_id="r2", linear=0.4, angular=-1.2, target=3,
                  behaviour="approach sink 2: target-location")


def general_decode(payload, expected=None):
    fast, codec._FAST_DECODERS = codec._FAST_DECODERS, {}
    try:
        return wire.decode(payload, expected)
    finally:
        codec._FAST_DECODERS = fast


def outcome(decoder, payload, expected=None):
    try:
        msg = decoder(payload, expected)
    except ProtocolError as exc:
        return "error", str(exc)
    values = []
    for name in type(msg).CHECKS:
        value = getattr(msg, name)
        if isinstance(value, np.ndarray):
            value = (value.dtype.str, value.shape, value.tobytes())
        values.append((name, type(value), repr(value)))
    return type(msg), values


def assert_same_outcome(payload, expected=None):
    assert outcome(wire.decode, payload, expected) == outcome(general_decode, payload, expected)


def body_of(msg) -> dict:
    return msgpack.unpackb(wire.encode(msg), raw=False)


def pack(body) -> bytes:
    return msgpack.packb(body, use_bin_type=True)


values = st.recursive(
    st.none() | st.booleans() | st.integers(-(1 << 63), (1 << 64) - 1) | st.floats(allow_nan=True)
    | st.text(max_size=8) | st.binary(max_size=16) | st.sampled_from(["r0", "r2", "r01", "x"]),
    lambda children: st.lists(children, max_size=4), max_leaves=10)
floats = st.floats(allow_nan=True, allow_infinity=True) | st.integers(-5, 5) | st.booleans() | st.none()
rows = st.lists(st.lists(floats, min_size=2, max_size=4), max_size=3) | values


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(sorted(Observation.CHECKS) + ["v", "type"]), values | rows)
def test_observation_with_one_field_replaced(field, value):
    body = body_of(OBSERVATION)
    body[field] = value
    assert_same_outcome(pack(body), Observation)
    assert_same_outcome(pack(body))


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(["pose", "beacons", "blobs", "arrival"]), rows)
def test_observation_rows(field, value):
    body = body_of(OBSERVATION)
    body[field] = value
    assert_same_outcome(pack(body))


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(sorted(Command.CHECKS) + ["v", "type"]), values | floats)
def test_command_with_one_field_replaced(field, value):
    body = body_of(COMMAND)
    body[field] = value
    assert_same_outcome(pack(body), Command)
    assert_same_outcome(pack(body), Observation)


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=200), st.integers(0, 900))
def test_corrupted_observation_bytes(noise, at):
    good = wire.encode(OBSERVATION)
    assert_same_outcome(good[:at] + noise + good[at + len(noise):])


@pytest.mark.parametrize("field", sorted(Observation.CHECKS))
def test_observation_missing_field(field):
    body = body_of(OBSERVATION)
    del body[field]
    assert_same_outcome(pack(body))


INT_EDGES = [1 << 62, (1 << 62) + 1, -(1 << 62), -(1 << 62) - 1, (1 << 64) - 1, True, 0.0]


@pytest.mark.parametrize("value", INT_EDGES, ids=repr)
@pytest.mark.parametrize("sample,field", [(OBSERVATION, "tick"), (OBSERVATION, "stamp_ns"), (COMMAND, "tick"),
                                          (COMMAND, "stamp_ns"), (COMMAND, "target")])
def test_integer_fields_at_their_limits(sample, field, value):
    assert_same_outcome(pack({**body_of(sample), field: value}))


@pytest.mark.parametrize("laser", [
    np.full(181, 8.0, np.float32), np.zeros(0, np.float32), np.full(4, 3e38, np.float32),
    np.array([1.0, math.nan], np.float32), np.array([math.inf, 1.0], np.float32),
    np.array([-math.inf], np.float32), np.array([1e-45, -0.0], np.float32)])
def test_laser_edge_values(laser):
    body = body_of(OBSERVATION)
    body["laser_ranges"] = laser.tobytes()
    assert_same_outcome(pack(body))


@pytest.mark.filterwarnings("error")
def test_large_finite_laser_values_decode_without_warnings():
    body = body_of(OBSERVATION)
    body["laser_ranges"] = np.full(8, 3e38, np.float32).tobytes()
    assert wire.decode(pack(body), Observation).laser_ranges[0] == np.float32(3e38)


def test_int_speeds_and_pose_are_converted_like_the_general_path():
    assert_same_outcome(pack({**body_of(COMMAND), "linear": 1, "angular": -2}))
    assert_same_outcome(pack({**body_of(OBSERVATION), "pose": [1, 2.0, 3]}))
    assert wire.decode(pack({**body_of(COMMAND), "linear": 1})).linear.__class__ is float


def test_decoded_messages_are_ordinary_dataclass_instances():
    obs = wire.decode(wire.encode(OBSERVATION), Observation)
    cmd = wire.decode(wire.encode(COMMAND), Command)
    assert outcome(wire.decode, wire.encode(OBSERVATION)) == outcome(general_decode, wire.encode(OBSERVATION))
    assert cmd == COMMAND
    assert list(vars(cmd)) == list(Command.CHECKS)
    assert list(vars(obs)) == list(Observation.CHECKS)
    with pytest.raises(Exception):
        cmd.linear = 0.0   # still frozen


ARRAYISH = [np.float64(0.5), np.zeros(3), np.zeros(3, np.float32), {1, 2}, np.int64(3)]


@pytest.mark.parametrize("cls,field", [(Command, "linear"), (Command, "behaviour"), (Observation, "pose"),
                                       (Observation, "beacons"), (Observation, "laser_ranges")])
@pytest.mark.parametrize("value", ARRAYISH, ids=lambda v: type(v).__name__)
def test_fast_encode_matches_general_encode(cls, field, value):
    sample = OBSERVATION if cls is Observation else COMMAND
    msg = object.__new__(cls)
    object.__setattr__(msg, "__dict__", {**vars(sample), field: value})

    def run(encoder):
        try:
            return encoder(msg)
        except TypeError as exc:
            return "TypeError", str(exc)

    assert run(wire.encode) == run(lambda m: codec._encode_general(m, cls))


@pytest.mark.parametrize("msg", [OBSERVATION, COMMAND], ids=["observation", "command"])
def test_fast_encode_matches_general_encode_for_samples(msg):
    assert wire.encode(msg) == codec._encode_general(msg, type(msg))
    assert wire.encode(msg) == msgpack.packb(
        {"v": 1, "type": type(msg).__name__,
         **{k: (v.astype("<f4").tobytes() if isinstance(v, np.ndarray) else v) for k, v in vars(msg).items()}},
        use_bin_type=True)


@pytest.mark.parametrize("msg", [OBSERVATION, COMMAND,
                                 Observation(tick=0, stamp_ns=0, robot_id="r0", pose=(0.0, 0.0, 0.0),
                                             laser_ranges=LASER, beacons=(), blobs=(), stalled=True,
                                             carrying=False, arrival=None, final=True)],
                         ids=["observation", "command", "bare observation"])
def test_well_formed_messages_take_the_fast_path(msg):
    assert codec._FAST_DECODERS[type(msg).__name__][1](body_of(msg)) is not None
