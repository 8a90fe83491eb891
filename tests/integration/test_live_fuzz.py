"""A live fuzz: a running lockstep world gets over 10,000 malformed, truncated, oversized and wrong-typed payloads on
its command keys and its config and set-values queryables. It keeps stepping, counts every rejection by reason,
logs them, and the honest agents' run is byte for byte the run of the same seed without any fuzz.

The run without fuzz is the in-process run of the same seed, which test_zenoh_run shows to be identical to a
Zenoh run.
"""
from __future__ import annotations

import random
import signal
import time
from collections import Counter

import msgpack
import pytest
import zenoh

from tools.run.inproc import default_agents, run_inproc
from tools.recording.reader import read_recording
from world import protocol as wire
from world.loop import REJECT_REASONS
from world.protocol.scenario import load

from .conftest import start, wait_until
from .watch import TimedListener, json_report

pytestmark = pytest.mark.integration

SEED = 5
SIM_SECONDS = 200
HONEST = ("r0", "r1")
COMMAND_PAYLOADS = 9000
SET_VALUES_QUERIES = 1200
CONFIG_QUERIES = 300
PUTS_ON_QUERYABLE_KEYS = 200
STALE_TICK = 10 ** 12          # never the current tick: a well-formed command that must not count


def _command(robot_id: str, tick: int = STALE_TICK, **fields) -> wire.Command:
    values = dict(tick=tick, stamp_ns=0, robot_id=robot_id, linear=0.1, angular=0.0, target=-1, behaviour="fuzz")
    values.update(fields)
    return wire.Command(**values)


def _pack(body) -> bytes:
    return msgpack.packb(body, use_bin_type=True)


def _wrong_typed_bodies(rng: random.Random) -> bytes:
    """A command with one field of the wrong type or out of range (a string over 256 characters is too long)."""
    body = msgpack.unpackb(wire.encode(_command("r0")), raw=False)
    field = rng.choice(sorted(body))
    body[field] = rng.choice([None, "x" * rng.randint(257, 400), float("nan"), float("inf"), -float("inf"), 1e300,
                              (1 << 64) - 1, -(1 << 63), [1.0, 2.0], {"a": 1}, b"\x00" * 10, True])
    return _pack(body)


def command_fuzz(rng: random.Random, keys: wire.Keys) -> list[tuple[str, bytes, str]]:
    """(key, payload, the reason the world must give) for every payload sent onto command keys."""
    valid = wire.encode(_command("r0"))
    other_types = [wire.encode(wire.RemovalEvent(1, "r0", "x")), wire.encode(wire.SetValues((1.0, 2.0))),
                   wire.encode(wire.Progress(1, 1, 1, 1, "running", 0.1))]
    makers = [
        lambda: (rng.choice(HONEST), rng.randbytes(rng.randint(0, 3000)), "undecodable"),
        lambda: (rng.choice(HONEST), valid[:rng.randrange(len(valid))], "undecodable"),
        lambda: (rng.choice(HONEST), _wrong_typed_bodies(rng), "undecodable"),
        lambda: (rng.choice(HONEST), rng.choice(other_types), "undecodable"),
        lambda: (rng.choice(HONEST), _pack(rng.choice([[1, 2], "Command", 7, None, {"v": 1, "type": "Command"}])),
                 "undecodable"),
        lambda: ("r0", wire.encode(_command("r1")), "wrong_robot"),
        lambda: ("r1", wire.encode(_command("r0", tick=rng.randint(0, 5000))), "wrong_robot"),
        lambda: ("r7", wire.encode(_command("r7")), "unknown_robot"),
        lambda: ("r0", wire.encode(_command("r0")), "stale"),
    ]
    out = []
    for i in range(COMMAND_PAYLOADS):
        robot, payload, reason = makers[i % len(makers)]()
        out.append((keys.cmd(robot), payload, reason))
    for _ in range(20):   # oversized: over the protocol's 1 MiB limit
        out.append((keys.cmd("r1"), b"\x92" + rng.randbytes(wire.MAX_PAYLOAD_BYTES + 10), "undecodable"))
    rng.shuffle(out)
    return out


def set_values_fuzz(rng: random.Random) -> list[bytes]:
    choices = [
        lambda: rng.randbytes(rng.randint(0, 500)),
        lambda: wire.encode(wire.SetValues((1.0,))),
        lambda: wire.encode(wire.SetValues((1.0, 2.0, 3.0))),
        lambda: _pack({"v": 1, "type": "SetValues", "values": [float("nan"), 1.0]}),
        lambda: _pack({"v": 1, "type": "SetValues", "values": [1e12, 1.0]}),
        lambda: _pack({"v": 1, "type": "SetValues", "values": "17,14"}),
        lambda: wire.encode(_command("r0")),
        lambda: wire.encode(wire.SetValues((17.0, 14.0)))[:-3],
        lambda: b"",
    ]
    return [choices[i % len(choices)]() for i in range(SET_VALUES_QUERIES)]


def _by_key(pairs) -> dict[str, list[bytes]]:
    by_key: dict[str, list[bytes]] = {}
    for key, payload in pairs:
        by_key.setdefault(key, []).append(payload)
    return by_key


def _fuzz(session, keys: wire.Keys, rng: random.Random) -> tuple[Counter, int]:
    commands = command_fuzz(rng, keys)
    block = zenoh.CongestionControl.BLOCK
    for key, payload, _ in commands:
        session.put(key, payload, congestion_control=block)
    for _ in range(PUTS_ON_QUERYABLE_KEYS):   # nobody subscribes to these: harmless, but they must stay so
        session.put(rng.choice([keys.set_values, keys.config]), rng.randbytes(rng.randint(0, 200)),
                    congestion_control=block)
    pending = [session.get(keys.set_values, payload=p, timeout=30.0) for p in set_values_fuzz(rng)]
    pending += [session.get(keys.config, payload=rng.randbytes(rng.randint(0, 300)), timeout=30.0)
                for _ in range(CONFIG_QUERIES)]
    refused = configs = 0
    for replies in pending:
        for reply in replies:
            payload = reply.ok.payload.to_bytes()
            message = wire.decode(payload)
            if isinstance(message, wire.ValuesReply):
                assert not message.accepted
                refused += 1
            else:
                assert isinstance(message, wire.WorldConfig)
                configs += 1
    assert (refused, configs) == (SET_VALUES_QUERIES, CONFIG_QUERIES)
    expected = Counter(reason for _, _, reason in commands)
    expected["bad_values"] += SET_VALUES_QUERIES
    sent = len(commands) + PUTS_ON_QUERYABLE_KEYS + SET_VALUES_QUERIES + CONFIG_QUERIES
    return expected, sent


def test_a_world_under_a_live_fuzz_rejects_and_counts_it_all_and_the_honest_run_is_unchanged(net, processes,
                                                                                            tmp_path):
    recording = tmp_path / "fuzzed.mcap"
    processes.append(world := net.world("--robots", str(len(HONEST)), "--seed", str(SEED), "--sim-seconds",
                                        str(SIM_SECONDS), "--wait-recorder"))
    processes.append(recorder := start("record", "-o", str(recording), "--namespace", net.namespace,
                                       "--connect", net.endpoint))
    with net.session() as session:
        listener = TimedListener(session, net.keys)
        processes += (agents := [net.agent(rid, "--seed", str(SEED)) for rid in HONEST])
        wait_until(lambda: listener.tick() > 10, 60, "the run to start")
        fuzz_from = listener.tick()
        started = time.monotonic()
        expected, sent = _fuzz(session, net.keys, random.Random(SEED))
        fuzz_seconds = time.monotonic() - started
        during = listener.of(wire.Progress)[-1]
        assert during.phase == "running", f"the run ended during the fuzz; raise SIM_SECONDS above {SIM_SECONDS}"
        assert world.wait(120) == 0
    assert all(a.wait(30) == 0 for a in agents)
    recorder.send_signal(signal.SIGINT)
    assert recorder.wait(30) == 0
    world_log = world.stderr.read().decode()
    report = json_report(world_log)
    warnings = [line for line in world_log.splitlines() if "dropped message" in line]
    print(f"live fuzz: {sent} payloads in {fuzz_seconds:.1f} s while the world stepped from tick {fuzz_from} to "
          f"{during.tick}; rejected {report['rejected']}: {report['rejected_by_reason']}")
    print(f"the world logged {len(warnings)} rate-limited warnings, the last: {warnings[-1] if warnings else None}")
    assert sent >= 10_000
    assert warnings and all("dropped so far" in line for line in warnings)
    assert report["rejected_by_reason"] == {reason: expected.get(reason, 0) for reason in REJECT_REASONS}
    assert report["ticks"] == SIM_SECONDS * 10

    reference: list[tuple[str, bytes]] = []
    run_inproc(load(None), default_agents(len(HONEST), seed=SEED), SEED, SIM_SECONDS, net.namespace,
               sink=lambda key, payload: reference.append((key, payload)))
    expected_by_key = {k: v for k, v in _by_key(reference).items() if not k.endswith("/cmd")}   # fuzzed keys
    recorded = _by_key((topic, payload) for topic, _, payload in read_recording(recording))
    for key, payloads in expected_by_key.items():
        assert recorded.get(key) == payloads, f"{key}: {len(recorded.get(key, []))} vs {len(payloads)} messages"
    for robot_id in HONEST:   # the honest commands, in order, among the fuzz on the same key
        honest = _by_key(reference)[net.keys.cmd(robot_id)]
        assert [p for p in recorded[net.keys.cmd(robot_id)] if p in set(honest)] == honest
