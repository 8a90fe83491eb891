"""Fuzzing every decoder of the wire contract: whatever the bytes, decode returns a valid message or raises
ProtocolError (and the scenario decoder ScenarioError), never anything else.

tests/world/test_protocol.py fuzzes arbitrary bytes and Command fields; this covers every message type.
"""
from __future__ import annotations

import math

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from world import protocol as wire
from world.protocol import ProtocolError, decode, encode, message_types, peek
from world.protocol.scenario import Scenario, ScenarioError, from_dict

from .test_protocol import SAMPLES

TYPES = sorted(message_types())
FUZZ = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])

# Values a hostile or broken peer could put in a field: every msgpack type, NaN and infinities, huge and tiny
# numbers, long strings and blobs, nested containers.
special_numbers = st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -1e308, 5e-324, 1e9 + 1, -(1 << 63),
                                   (1 << 64) - 1, (1 << 62) + 1, 0, -1, True, False])
scalars = (st.none() | st.booleans() | st.integers(-(1 << 63), (1 << 64) - 1) | st.floats() | special_numbers
           | st.text(max_size=300) | st.binary(max_size=300))
# 40 examples per message type and test: 14 types x 4 tests; the whole file stays within seconds.
values = st.recursive(scalars, lambda children: st.lists(children, max_size=6)
                      | st.dictionaries(st.text(max_size=8), children, max_size=4), max_leaves=20)


def body_of(msg) -> dict:
    return msgpack.unpackb(encode(msg), raw=False)


def pack(body) -> bytes:
    return msgpack.packb(body, use_bin_type=True)


def decodes_or_refuses(payload: bytes, expected: type | None = None):
    """The property under test; a decoded message must also survive a round trip of its own."""
    try:
        msg = decode(payload, expected)
    except ProtocolError:
        return None
    assert type(msg) in message_types().values()
    assert expected is None or type(msg) is expected
    again = decode(encode(msg), type(msg))
    assert encode(again) == encode(msg)
    return msg


@pytest.mark.parametrize("name", TYPES)
@FUZZ
@given(data=st.data())
def test_every_field_of_every_type_replaced_by_anything(name, data):
    body = body_of(SAMPLES[name])
    field = data.draw(st.sampled_from(sorted(body)), label="field")
    body[field] = data.draw(values, label="value")
    decodes_or_refuses(pack(body), message_types()[name])
    decodes_or_refuses(pack(body))


@pytest.mark.parametrize("name", TYPES)
def test_every_truncation_of_every_type_is_refused(name):
    payload = encode(SAMPLES[name])
    for cut in range(len(payload)):
        with pytest.raises(ProtocolError):
            decode(payload[:cut])
        with pytest.raises(ProtocolError):
            peek(payload[:cut])


@pytest.mark.parametrize("name", TYPES)
def test_every_missing_field_of_every_type_is_refused(name):
    body = body_of(SAMPLES[name])
    for field in body:
        partial = {k: v for k, v in body.items() if k != field}
        with pytest.raises(ProtocolError):
            decode(pack(partial), message_types()[name])


@pytest.mark.parametrize("name", TYPES)
@FUZZ
@given(data=st.data())
def test_every_type_under_another_name_or_with_extra_fields(name, data):
    body = body_of(SAMPLES[name])
    body["type"] = data.draw(st.sampled_from(TYPES) | st.text(max_size=20), label="type")
    body.update(data.draw(st.dictionaries(st.text(max_size=8), values, max_size=3), label="extra"))
    decodes_or_refuses(pack(body))


@pytest.mark.parametrize("name", TYPES)
@FUZZ
@given(noise=st.binary(min_size=1, max_size=64), at=st.integers(0, 4000))
def test_every_type_with_bytes_overwritten(name, noise, at):
    good = encode(SAMPLES[name])
    at %= len(good)
    decodes_or_refuses(good[:at] + noise + good[at + len(noise):])


@FUZZ
@given(payload=st.binary(max_size=2000), expected=st.sampled_from([None, *message_types().values()]))
def test_arbitrary_bytes_for_every_expected_type(payload, expected):
    decodes_or_refuses(payload, expected)
    try:
        cls, stamp = peek(payload)
    except ProtocolError:
        return
    assert cls in message_types().values() and (stamp is None or type(stamp) is int)


@FUZZ
@given(value=values)
def test_any_msgpack_document_decodes_or_refuses(value):
    decodes_or_refuses(pack(value))


def test_huge_and_deep_payloads_are_refused():
    deep = b"\x91" * 100_000 + b"\xc0"                      # a list inside a list ... 100,000 deep
    huge_laser = body_of(SAMPLES["Observation"])
    huge_laser["laser_ranges"] = bytes(64 * 1024 + 4)
    many_rows = body_of(SAMPLES["WorldState"])
    many_rows["poses"] = [[0.0, 0.0, 0.0]] * 200_000
    nan_laser = body_of(SAMPLES["Observation"])
    nan_laser["laser_ranges"] = np.array([1.0, np.nan], dtype="<f4").tobytes()
    for payload in (deep, pack(huge_laser), pack(many_rows), pack(nan_laser), b"\xdd\xff\xff\xff\xff",
                    b"\xc6\xff\xff\xff\xff", bytes(wire.MAX_PAYLOAD_BYTES + 1)):
        with pytest.raises(ProtocolError):
            decode(payload)


# The agent builds its world from the config's scenario mapping, which arrives over the wire.
SCENARIO = Scenario().to_dict()


def _paths(table: dict, prefix: tuple = ()) -> list[tuple]:
    out = []
    for key, value in table.items():
        out.append(prefix + (key,))
        if isinstance(value, dict):
            out += _paths(value, prefix + (key,))
    return out


SCENARIO_PATHS = _paths(SCENARIO)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(path=st.sampled_from(SCENARIO_PATHS), value=values)
def test_scenario_mapping_with_any_field_replaced_builds_or_raises_scenario_error(path, value):
    table = msgpack.unpackb(pack(SCENARIO), raw=False)   # a deep copy, as it comes off the wire
    node = table
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    try:
        from_dict(table)
    except ScenarioError:
        pass
