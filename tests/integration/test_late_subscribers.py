"""A recorder that joins a running lockstep run late holds, from its first message on each key, exactly what was
published there: compared message by message with a recorder present from the start (the world waited for it)."""
from __future__ import annotations

import signal

import pytest

from tools.recording.reader import read_recording
from world import protocol as wire

from .conftest import start, wait_until
from .watch import TimedListener, last_json_line

pytestmark = pytest.mark.integration

LATE_AFTER_TICKS = 300      # 30 simulated seconds at dt = 0.1 s
SIM_SECONDS = 200           # long enough that the late recorder, however slow to start, joins well before the end


def by_key(path, namespace: str) -> dict[str, list[bytes]]:
    """The run's own payloads per key, in the order recorded (not the Foxglove channels drawn from them)."""
    out: dict[str, list[bytes]] = {}
    for topic, _, payload in read_recording(path):
        if topic.startswith(namespace + "/"):
            out.setdefault(topic, []).append(payload)
    return out


def from_first(late: list[bytes], early: list[bytes]) -> list[bytes] | None:
    """What the early recorder holds from the late one's first message on (None if it never saw that message)."""
    try:
        return early[early.index(late[0]):]
    except ValueError:
        return None


def _stop(recorder) -> None:
    recorder.send_signal(signal.SIGINT)
    assert recorder.wait(30) == 0, recorder.stderr.read().decode()[-2000:]


def test_a_recorder_joining_30_simulated_seconds_in_misses_nothing_after_its_first_message(net, processes, tmp_path):
    early_path, late_path = tmp_path / "early.mcap", tmp_path / "late.mcap"
    processes.append(world := net.world("--robots", "3", "--sim-seconds", str(SIM_SECONDS), "--wait-recorder"))
    processes.append(early := start("record", "-o", early_path, "--namespace", net.namespace, "--connect",
                                    net.endpoint))
    assert "writing" in early.stderr.readline().decode()
    with net.session() as session:
        listener = TimedListener(session, net.keys)
        processes.extend(agents := [net.agent(r) for r in ("r0", "r1", "r2")])
        wait_until(lambda: listener.tick() >= LATE_AFTER_TICKS, 120, f"tick {LATE_AFTER_TICKS}")
        processes.append(late := start("record", "-o", late_path, "--namespace", net.namespace, "--connect",
                                       net.endpoint))
        assert "writing" in late.stderr.readline().decode()
        joined_at = listener.tick()
        assert world.wait(180) == 0
    assert all(agent.wait(30) == 0 for agent in agents)
    _stop(late)
    _stop(early)

    published = dict(last_json_line(world)["published_by_key"])
    for agent in agents:
        published.update(last_json_line(agent)["published"])
    early_keys, late_keys = by_key(early_path, net.namespace), by_key(late_path, net.namespace)
    assert late_keys.pop(net.keys.config) == early_keys.pop(net.keys.config)   # a query's answer, not a put
    # Progress is published before any recorder exists; everything else only once the early one is there.
    assert {k: len(p) for k, p in early_keys.items() if k != net.keys.progress} == published

    first_tick = min(wire.decode(p[0]).tick for k, p in late_keys.items() if k.endswith("/obs"))
    assert LATE_AFTER_TICKS <= first_tick < SIM_SECONDS * 10 - 300, "the late recorder did not join mid-run"
    missed = {key: len(early_keys[key]) - len(from_first(late, early_keys[key]) or [])
              for key, late in late_keys.items() if key != net.keys.progress}
    print(f"late recorder: asked at tick {joined_at}, first observation at tick {first_tick}; "
          f"{sum(map(len, late_keys.values()))} messages on {len(late_keys)} keys; before its first message per "
          f"key: {missed}")
    for key, late in late_keys.items():
        assert late == from_first(late, early_keys.get(key, [])), f"{key}: the late recorder lost or reordered"
    for key in ("world/state", "robot/r0/obs", "robot/r1/cmd", "robot/r2/cmd"):
        assert f"{net.namespace}/{key}" in late_keys, f"the late recorder heard nothing on {key}"
