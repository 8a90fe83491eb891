"""The distributed system end to end: world, agents and recorder as real processes over real Zenoh."""
from __future__ import annotations

import json
import os
import signal
import threading

import msgpack
import pytest
import zenoh

from tools.analysis.states import summarize
from tools.recording.reader import read_events, read_recording
from world import protocol as wire

from .conftest import vchain, wait_until

pytestmark = pytest.mark.integration


class EventLog:
    def __init__(self):
        self.events: list = []
        self.progress: wire.Progress | None = None
        self.lock = threading.Lock()

    def on_event(self, sample):
        with self.lock:
            self.events.append(wire.decode(sample.payload.to_bytes()))

    def on_progress(self, sample):
        self.progress = wire.decode(sample.payload.to_bytes(), wire.Progress)

    def of(self, cls):
        with self.lock:
            return [e for e in self.events if isinstance(e, cls)]


def watch(session, net) -> EventLog:
    log = EventLog()
    session.declare_subscriber(net.keys.all_events, log.on_event)
    session.declare_subscriber(net.keys.progress, log.on_progress)
    return log


def test_run_prints_summary_and_records_what_it_summarises(tmp_path):
    result = vchain("run", "--robots", "3", "--sim-seconds", "120", "--out", str(tmp_path), "--seed", "3",
                    "--namespace", "test_run_main", check=True)
    assert "state (3 robots)" in result.stdout and "performance:" in result.stdout
    for robot_id in ("r0", "r1", "r2"):
        assert f"robot {robot_id} pid " in result.stderr
    (run_dir,) = tmp_path.iterdir()
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["duration_s"] == pytest.approx(120.0)
    assert sum(summary["deliveries"].values()) > 0
    from_recording = summarize(read_events(run_dir / "run.mcap")).to_json()
    assert json.loads(json.dumps(from_recording)) == summary
    assert sorted(p.name for p in (run_dir / "qtables").iterdir()) == ["r0.json", "r1.json", "r2.json"]


def test_kill_9_of_an_agent_removes_it_and_the_run_goes_on(net, processes):
    processes.append(world := net.world("--robots", "3", "--sim-seconds", "300"))
    with net.session() as session:
        log = watch(session, net)
        for robot_id in ("r0", "r1", "r2"):
            processes.append(net.agent(robot_id))
        victim = processes[2]
        wait_until(lambda: log.progress and log.progress.tick > 300, 60, "the run to get going")
        os.kill(victim.pid, signal.SIGKILL)
        removal = wait_until(lambda: log.of(wire.RemovalEvent), 10, "the removal of r1")
        assert [r.robot_id for r in removal] == ["r1"]
        assert world.wait(120) == 0
        finish = [e for e in log.of(wire.RunEvent) if e.phase == "finish"]
    assert finish and finish[0].robots == ("r0", "r2")
    assert finish[0].stamp_ns == 300 * 10 ** 9
    arrivals_after = [a for a in log.of(wire.ArrivalEvent) if a.stamp_ns > removal[0].stamp_ns]
    assert arrivals_after and {a.robot_id for a in arrivals_after} <= {"r0", "r2"}


def _run(tmp_path, name: str, seed: int, *extra: str):
    out = tmp_path / name
    vchain("run", "--robots", "3", "--sim-seconds", "120", "--out", str(out), "--seed", str(seed),
           "--namespace", "test_det", *extra, check=True)
    (run_dir,) = out.iterdir()
    return json.loads((run_dir / "summary.json").read_text()), run_dir


def _payloads_by_key(recording) -> dict[str, list[bytes]]:
    by_key: dict[str, list[bytes]] = {}
    for topic, _, payload in read_recording(recording):
        # Progress carries wall-clock time. The Foxglove channels (/scene, ...) are derived by the recorder in
        # arrival order, and a robot's status may arrive before or after the world state of its tick over Zenoh.
        if topic.startswith("test_det/") and not topic.endswith("/progress"):
            by_key.setdefault(topic, []).append(payload)
    return by_key


def test_same_seed_gives_same_run_over_zenoh_twice_and_in_process(tmp_path):
    first, first_dir = _run(tmp_path, "a", 11)
    second, _ = _run(tmp_path, "b", 11, "--no-record")
    inproc, inproc_dir = _run(tmp_path, "c", 11, "--transport", "inproc")
    other_seed, _ = _run(tmp_path, "d", 12, "--no-record", "--transport", "inproc")
    assert first == second == inproc
    assert other_seed != first
    zenoh_messages = _payloads_by_key(first_dir / "run.mcap")
    assert zenoh_messages == _payloads_by_key(inproc_dir / "run.mcap")
    assert len(zenoh_messages["test_det/robot/r0/obs"]) == 1201
    for robot_id in ("r0", "r1", "r2"):
        assert (first_dir / "qtables" / f"{robot_id}.json").read_text() == \
            (inproc_dir / "qtables" / f"{robot_id}.json").read_text()


def test_world_drops_bad_commands_and_keeps_stepping(net, processes):
    processes.append(world := net.world("--robots", "2", "--sim-seconds", "100000"))
    with net.session() as session:
        log = watch(session, net)
        processes += [net.agent("r0"), net.agent("r1")]
        wait_until(lambda: log.progress and log.progress.tick > 50, 60, "the run to start")
        nan_command = msgpack.packb({"v": 1, "type": "Command", "tick": 1, "stamp_ns": 0, "robot_id": "r0",
                                     "linear": float("nan"), "angular": 0.0, "target": 0, "behaviour": "x"})
        huge = msgpack.packb({"v": 1, "type": "Command", "tick": 1, "stamp_ns": 0, "robot_id": "r0",
                              "linear": 1e12, "angular": 0.0, "target": 0, "behaviour": "x"})
        garbage = [b"", b"\xff" * 10, b"not msgpack", msgpack.packb([1, 2, 3]), nan_command, huge,
                   msgpack.packb({"v": 99, "type": "Command"}), os.urandom(3000)]
        bad = 0
        for _ in range(50):
            for payload in garbage:
                session.put(net.keys.cmd("r0"), payload, congestion_control=zenoh.CongestionControl.BLOCK)
                bad += 1
        session.put(net.keys.cmd("r7"), wire.encode(wire.Command(1, 0, "r7", 0.1, 0.0, 0, "x")))
        bad += 1
        replies = list(session.get(net.keys.set_values, payload=b"\x00garbage", timeout=5.0))
        bad += 1
        assert replies and not wire.decode(replies[0].ok.payload.to_bytes(), wire.ValuesReply).accepted
        tick = log.progress.tick
        wait_until(lambda: log.progress.tick > tick + 200, 60, "the world to keep stepping")
        world.send_signal(signal.SIGINT)
        assert world.wait(30) == 0
    report = json.loads(world.stderr.read().decode().strip().splitlines()[-1])
    assert report["rejected"] >= bad


def test_set_values_changes_rewards_of_a_running_world(net, processes):
    processes.append(net.world("--robots", "1", "--sim-seconds", "100000"))
    with net.session() as session:
        log = watch(session, net)
        processes.append(net.agent("r0"))
        wait_until(lambda: log.progress and log.progress.tick > 10, 60, "the run to start")
        result = vchain("set-values", "circuit1=14", "circuit2=17", "--connect", net.endpoint,
                        "--namespace", net.namespace)
        assert result.returncode == 0, result.stderr
        changed = wait_until(lambda: [v for v in log.of(wire.ValuesEvent) if v.values == (14.0, 17.0)], 10,
                             "the value change")
        assert changed[0].stamp_ns > 0
        refused = vchain("set-values", "circuit1=14", "--connect", net.endpoint, "--namespace", net.namespace)
        assert refused.returncode == 2 and len(refused.stderr.strip().splitlines()) == 1
