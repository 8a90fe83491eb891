"""In-process messages pass as objects: each must be exactly what decoding its own bytes gives, types included."""
from __future__ import annotations

import math

import numpy as np
import pytest

from tools.run.inproc import default_agents, run_inproc
from world import protocol as wire
from world.protocol.scenario import Scenario


def differences(sent, received, path: str = "") -> list[str]:
    """Where `received` is not `sent` to the type and the bit; arrays must also be read-only, as decoded ones are."""
    if type(sent) is not type(received):
        return [f"{path}: {type(sent).__name__} sent, {type(received).__name__} decoded"]
    if isinstance(sent, np.ndarray):
        same = sent.dtype == received.dtype and sent.tobytes() == received.tobytes()
        return ([] if same else [f"{path}: array differs"]) + ([f"{path}: writable"] if sent.flags.writeable else [])
    if isinstance(sent, float):
        return [] if math.copysign(1, sent) == math.copysign(1, received) and sent == received else [f"{path}"]
    if isinstance(sent, (tuple, list)):
        if len(sent) != len(received):
            return [f"{path}: length {len(sent)} vs {len(received)}"]
        return [d for i, (a, b) in enumerate(zip(sent, received)) for d in differences(a, b, f"{path}[{i}]")]
    if isinstance(sent, dict):
        return [d for k in sent for d in differences(sent[k], received.get(k), f"{path}.{k}")]
    if type(sent) in wire.message_types().values():
        return [d for name in type(sent).CHECKS
                for d in differences(getattr(sent, name), getattr(received, name), f"{path}.{name}")]
    return [] if sent == received else [f"{path}: {sent!r} vs {received!r}"]


def roundtrip_differences(msg) -> list[str]:
    return differences(msg, wire.decode(wire.encode(msg), type(msg)), type(msg).__name__)


def run_checking_every_message(robots: int, seconds: float, seed: int) -> dict[str, int]:
    """An in-process run that checks each message the world and the agents hand over; counts by type."""
    counts: dict[str, int] = {}

    def check(key: str, msg) -> None:
        counts[type(msg).__name__] = counts.get(type(msg).__name__, 0) + 1
        assert roundtrip_differences(msg) == []

    def midway(loop) -> None:   # a value change and a breakdown half-way, so their events are checked too
        if loop.world.tick == 300:
            loop.on_set_values((3.0, 1.0))
            for key, msg in loop.on_leave("r1", "killed"):
                check(key, msg)

    run_inproc(Scenario(), default_agents(robots, seed=seed), seed, seconds, "t", on_tick=midway, on_message=check)
    return counts


@pytest.mark.parametrize("seed", [0, 5])
def test_every_message_of_a_run_is_what_its_bytes_decode_to(seed):
    counts = run_checking_every_message(robots=6, seconds=60, seed=seed)
    assert counts["Observation"] >= 5 * 600 and counts["Command"] >= 5 * 599
    for kind in ("AgentStatus", "ArrivalEvent", "JoinEvent", "RemovalEvent", "ValuesEvent", "RunEvent", "WorldState"):
        assert counts.get(kind, 0) >= 1, kind


def test_the_check_sees_a_type_a_bit_and_a_writable_array():
    obs = wire.Observation(1, 2, "r0", (0.0, 0.0, 0.0), np.zeros(3, np.float32), (), (), False, False, None, False)
    assert "Observation.laser_ranges: writable" in roundtrip_differences(obs)
    assert differences((1.0, 2), (1.0, 2.0)) == ["[1]: int sent, float decoded"]
    assert differences(np.float64(1.0), 1.0) == [": float64 sent, float decoded"]
    assert differences(-0.0, 0.0) == [""]
