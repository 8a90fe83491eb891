"""Faults as real processes: agents killed and hung, the world killed and restarted, the recorder killed.

Latencies: from the signal, taken here, to the world's own log line of the removal (wall clock, one machine), and
to the receipt here of the world's removal event (time.monotonic()).
"""
from __future__ import annotations

import json
import os
import random
import re
import signal
import statistics
import subprocess
import time
from dataclasses import replace
from datetime import datetime

import pytest

from robot_agent.agent import actions_of
from robot_agent.node import AGENT_LEASE_MS
from robot_agent.policies import load_qtable
from tools.bench.scaling import recorded_counts, scenario_toml
from tools.recording.reader import RECORDING_EPOCH_NS, read_recording
from tools.recording.recover import recover
from world import protocol as wire
from world.protocol.scenario import Scenario

from .conftest import start, wait_until
from .watch import TimedListener, cpu_seconds, last_json_line

pytestmark = pytest.mark.integration

# The requirement for a killed agent, measured at the world: the median kill must meet it; every kill must
# meet four times it, since on a machine shared with higher-priority work one wake-up of the world can come late.
REMOVAL_LIMIT_S = 0.050
REMOVAL_EVERY_LIMIT_S = 4 * REMOVAL_LIMIT_S
END_TO_END_LIMIT_S = 0.250   # kill to the removal event in this process: two more processes' scheduling
LEASE_LIMIT_S = 1.5          # the requirement for a hung agent
KILLS = 5


def _wait_ticks(listener: TimedListener, ticks: int, what: str, timeout: float = 60) -> None:
    tick = listener.tick()
    wait_until(lambda: listener.tick() > tick + ticks, timeout, what)


def _removals_logged(world_log: str) -> dict[str, list[float]]:
    """Wall times at which the world logged each robot's removal ("robot r1 left at tick N", --log-level INFO)."""
    removed: dict[str, list[float]] = {}
    for line in world_log.splitlines():
        match = re.match(r"(\S+ \S+),(\d{3}) vchain.world INFO robot (r\d+) left at tick", line)
        if match:
            stamp = datetime.strptime(match[1], "%Y-%m-%d %H:%M:%S").timestamp() + int(match[2]) / 1000
            removed.setdefault(match[3], []).append(stamp)
    return removed


def _ms(seconds: list[float]) -> str:
    return (", ".join(f"{s * 1000:.1f}" for s in seconds)
            + f" ms (median {statistics.median(seconds) * 1000:.1f}, max {max(seconds) * 1000:.1f})")


def _saved_q(path) -> tuple[float, ...]:
    return tuple(load_qtable(path, actions_of(Scenario())).ravel())


def test_agents_killed_9_again_and_again_are_removed_within_50_ms_and_come_back_with_their_qtables(
        net, processes, tmp_path):
    robots = ("r0", "r1", "r2")
    tables = {rid: tmp_path / f"{rid}.json" for rid in robots}

    def agent(rid: str, *extra: str) -> subprocess.Popen:
        proc = net.agent(rid, "--save-qtable", str(tables[rid]), "--save-every", "0.2", *extra)
        processes.append(proc)
        return proc

    processes.append(world := start("--log-level", "INFO", "world", "--listen", net.endpoint, "--namespace",
                                     net.namespace, "--robots", "3", "--sim-seconds", "100000"))
    rng = random.Random(6)
    latencies, kills = [], []    # kill to receipt here (monotonic); (robot, wall time of the kill)
    with net.session() as session:
        listener = TimedListener(session, net.keys)
        alive = {rid: agent(rid) for rid in robots}
        _wait_ticks(listener, 100, "the run to start")
        for _ in range(KILLS):
            victim = rng.choice(robots)
            wait_until(lambda: tables[victim].exists(), 30, f"a saved Q-table of {victim}")
            time.sleep(rng.uniform(0.1, 0.6))   # a random moment of the run
            kills.append((victim, time.time()))
            killed_at = time.monotonic()
            os.kill(alive[victim].pid, signal.SIGKILL)
            (removed_at, _), = wait_until(lambda: listener.timed(wire.RemovalEvent, victim, killed_at), 10,
                                                f"the removal of {victim}")
            latencies.append(removed_at - killed_at)
            alive[victim].wait(10)
            saved = _saved_q(tables[victim])       # what the killed process last saved
            _wait_ticks(listener, 20, "the others to go on without it")
            rejoin_from = time.monotonic()
            alive[victim] = agent(victim, "--qtable", str(tables[victim]))
            wait_until(lambda: listener.of(wire.JoinEvent, victim, rejoin_from), 60, f"{victim} to rejoin")
            first = wait_until(lambda: listener.of(wire.AgentStatus, victim, rejoin_from), 60,
                               f"{victim}'s first decision after the restart")[0]
            assert first.q_values == saved
        _wait_ticks(listener, 50, "the run to go on after the last rejoin")
        world.send_signal(signal.SIGINT)
        assert world.wait(30) == 0
        states = listener.of(wire.WorldState)
        finish = [e for e in listener.of(wire.RunEvent) if e.phase == "finish"]
    logged = _removals_logged(world.stderr.read().decode())
    at_world = [logged[rid].pop(0) - killed for rid, killed in kills]
    print(f"kill -9 to removal, {KILLS} kills: at the world {_ms(at_world)}; to the event here {_ms(latencies)}")
    assert statistics.median(at_world) <= REMOVAL_LIMIT_S, at_world
    assert max(at_world) <= REMOVAL_EVERY_LIMIT_S, at_world
    assert max(latencies) <= END_TO_END_LIMIT_S, latencies
    assert finish and sorted(finish[0].robots) == list(robots)
    assert all(len(set(s.robot_ids)) == len(s.robot_ids) for s in states)


def test_a_hung_agent_is_removed_within_its_lease_then_rejoins_or_exits_cleanly(net, processes):
    assert AGENT_LEASE_MS == 1000
    processes.append(world := net.world("--robots", "2", "--sim-seconds", "100000"))
    with net.session() as session:
        listener = TimedListener(session, net.keys)
        processes += [net.agent("r0"), hung := net.agent("r1")]
        _wait_ticks(listener, 50, "the run to start")
        stopped_at = time.monotonic()
        os.kill(hung.pid, signal.SIGSTOP)
        (removed_at, _), = wait_until(lambda: listener.timed(wire.RemovalEvent, "r1", stopped_at), 15,
                                      "the removal at the lease")
        _wait_ticks(listener, 100, "the lockstep to go on without r1")
        resumed_at = time.monotonic()
        os.kill(hung.pid, signal.SIGCONT)
        wait_until(lambda: listener.of(wire.JoinEvent, "r1", resumed_at) or hung.poll() is not None, 30,
                   "r1 to rejoin or exit")
        _wait_ticks(listener, 100, "the run to go on after SIGCONT")
        rejoined = bool(listener.of(wire.JoinEvent, "r1", resumed_at))
        world.send_signal(signal.SIGINT)
        assert world.wait(30) == 0
        states = listener.of(wire.WorldState)
    print(f"SIGSTOP to removal: {removed_at - stopped_at:.3f} s; after SIGCONT r1 "
          f"{'rejoined' if rejoined else f'exited with {hung.returncode}'}")
    assert removed_at - stopped_at <= LEASE_LIMIT_S
    assert rejoined or hung.wait(10) in (0, 3)
    assert all(s.robot_ids.count("r1") <= 1 and len(set(s.robot_ids)) == len(s.robot_ids) for s in states)


def test_agents_wait_for_a_killed_world_without_spinning_and_rejoin_its_successor(net, processes):
    processes.append(world := net.world("--robots", "2", "--sim-seconds", "100000"))
    with net.session() as session:
        listener = TimedListener(session, net.keys)
        # This session loses the killed world too, and reconnects on the same back-off schedule as the agent
        # (1, 2, 4 s...). Were the agent back first, the successor would admit it and publish the join before this
        # session's subscribers were declared to it. So this session is the successor's recorder: declared after
        # the subscribers (and re-declared after them on reconnection), and the successor waits for it to start.
        observer = session.liveliness().declare_token(net.keys.alive_recorder)
        processes += [waiter := net.agent("r0"), quitter := net.agent("r1", "--exit-on-world-loss")]
        _wait_ticks(listener, 50, "the run to start")
        world.kill()
        world.wait(10)
        down_at, cpu_before = time.monotonic(), cpu_seconds(waiter.pid)
        assert quitter.wait(15) == 3
        time.sleep(max(0.0, 3.0 - (time.monotonic() - down_at)))
        cpu_while_down = cpu_seconds(waiter.pid) - cpu_before
        down_for = time.monotonic() - down_at
        assert waiter.poll() is None
        processes.append(successor := net.world("--robots", "1", "--sim-seconds", "100000", "--wait-recorder"))
        back_at = time.monotonic()
        wait_until(lambda: listener.of(wire.JoinEvent, "r0", back_at), 60, "r0 to join the new world")
        _wait_ticks(listener, 50, "the new world to step with r0")
        successor.send_signal(signal.SIGINT)
        assert successor.wait(30) == 0
        waiter.send_signal(signal.SIGINT)   # it may be exiting already, on the successor's final observation
        assert waiter.wait(15) == 0
        observer.undeclare()
    quit_lines = quitter.stderr.read().decode().strip().splitlines()
    print(f"r0 used {cpu_while_down:.3f} s of CPU in the {down_for:.1f} s without a world; r1 said: {quit_lines[0]}")
    assert cpu_while_down < 0.1 * down_for
    assert "the world went away; exiting as asked" in quit_lines[0] and "Traceback" not in "\n".join(quit_lines)
    assert "waiting for it to come back" in waiter.stderr.read().decode()


@pytest.fixture(scope="module")
def recorded_run(tmp_path_factory):
    """One lockstep run with three recorders: stopped with SIGINT and SIGTERM after the run, and one killed -9."""
    from .conftest import Net

    net, tmp, processes = Net(), tmp_path_factory.mktemp("recorded"), []
    paths = {name: tmp / f"{name}.mcap" for name in ("SIGINT", "SIGTERM", "killed")}
    try:
        processes.append(world := net.world("--robots", "2", "--sim-seconds", "150", "--wait-recorder"))
        recorders = {name: start("record", "-o", str(path), "--namespace", net.namespace, "--connect", net.endpoint)
                     for name, path in paths.items()}
        processes += recorders.values()
        for recorder in recorders.values():   # "writing ..." comes once its subscriber and token are declared
            assert "writing" in recorder.stderr.readline().decode()
        with net.session() as session:
            listener = TimedListener(session, net.keys, extra_keys=(net.keys.obs("r0"),))
            processes += (agents := [net.agent("r0"), net.agent("r1")])
            kill_tick = random.randint(300, 800)
            wait_until(lambda: listener.of(wire.Observation, "r0") and
                       listener.of(wire.Observation, "r0")[-1].tick >= kill_tick, 60, f"tick {kill_tick}")
            killed_at = time.monotonic()
            recorders["killed"].kill()
            assert world.wait(120) == 0
            heard = [(t, m) for t, m in listener.timed(wire.Observation, "r0")]
        assert all(a.wait(30) == 0 for a in agents)
        for name in ("SIGINT", "SIGTERM"):
            recorders[name].send_signal(getattr(signal, name))
            assert recorders[name].wait(30) == 0
        published = dict(last_json_line(world)["published_by_key"])
        for agent in agents:
            published.update(last_json_line(agent)["published"])
        yield dict(net=net, paths=paths, published=published, killed_at=killed_at, heard=heard, tmp=tmp)
    finally:
        for proc in processes:
            if proc.poll() is None:
                proc.kill()
            proc.wait(10)


def test_a_recorder_killed_9_leaves_a_file_recoverable_to_within_a_second(recorded_run):
    net, killed_at, heard = recorded_run["net"], recorded_run["killed_at"], recorded_run["heard"]
    fixed = recorded_run["tmp"] / "fixed.mcap"
    result = recover(recorded_run["paths"]["killed"], fixed)
    assert not result.was_complete
    recorded = [wire.decode(p) for topic, _, p in read_recording(fixed) if topic == net.keys.obs("r0")]
    last_stamp = max(t for topic, t, _ in read_recording(fixed) if topic.startswith(net.namespace + "/")) \
        - RECORDING_EPOCH_NS
    before_kill = [m for t, m in heard if t <= killed_at]
    heard_at = {m.stamp_ns: t for t, m in heard}
    # The file holds exactly what was heard up to a point (a prefix), and that point is recent. The prefix is of
    # everything heard: the recorder may write a message that this listener hears only after killed_at, which is
    # taken just before the signal is sent.
    assert [m.stamp_ns for m in recorded] == [m.stamp_ns for _, m in heard[:len(recorded)]]
    lost_seconds = killed_at - heard_at[last_stamp]
    print(f"recorder kill -9: recovered {result.messages} messages; the last was heard {lost_seconds * 1000:.0f} "
          f"ms before the kill; {max(0, len(before_kill) - len(recorded))} of {len(before_kill)} r0 observations lost")
    assert lost_seconds <= 1.0


@pytest.mark.parametrize("stop_signal", ["SIGINT", "SIGTERM"])
def test_lockstep_recording_stopped_cleanly_holds_exactly_what_each_process_published(recorded_run, stop_signal):
    net, published = recorded_run["net"], recorded_run["published"]
    recorded = recorded_counts(recorded_run["paths"][stop_signal], net.keys)   # without the config: a query answer
    recorded.pop(net.keys.progress)   # progress starts before any recorder exists
    print(f"{stop_signal}: published and recorded {sum(published.values())} messages on {len(published)} keys: "
          + json.dumps(published))
    assert recorded == published


def _other_scenario(change: str) -> Scenario:
    """The paper's world with its beacons moved 0.3 m inward ("map"), or with the two circuits swapped ("tasks")."""
    paper = Scenario()
    if change == "map":
        middle = paper.arena.width / 2
        beacons = tuple(replace(b, x=b.x + (0.3 if b.x < middle else -0.3)) for b in paper.beacons)
    else:
        beacons = tuple(replace(b, circuit=3 - b.circuit) for b in paper.beacons)
    return replace(paper, beacons=beacons)


@pytest.mark.parametrize("change", ["map", "tasks"])
def test_an_agent_whose_world_comes_back_with_another_scenario_takes_its_map_or_exits(net, processes, tmp_path,
                                                                                    change):
    other = tmp_path / "other.toml"
    other.write_text(scenario_toml(_other_scenario(change)))
    processes.append(world := net.world("--robots", "1", "--sim-seconds", "100000"))
    with net.session() as session:
        listener = TimedListener(session, net.keys)
        observer = session.liveliness().declare_token(net.keys.alive_recorder)   # as in the restart test above
        processes.append(agent := net.agent("r0"))
        _wait_ticks(listener, 20, "the run to start")
        world.kill()
        world.wait(10)
        processes.append(successor := net.world("--robots", "1", "--sim-seconds", "100000", "--wait-recorder",
                                                "--scenario", str(other)))
        back_at = time.monotonic()
        if change == "tasks":
            assert agent.wait(60) == 4
        else:
            wait_until(lambda: listener.of(wire.JoinEvent, "r0", back_at), 60, "r0 to join the new world")
            _wait_ticks(listener, 20, "the new world to step with r0")
            successor.send_signal(signal.SIGINT)
            assert successor.wait(30) == 0
            assert agent.wait(15) == 0
        observer.undeclare()
    said = agent.stderr.read().decode()
    expected = "tasks differ from those this agent learnt" if change == "tasks" else "carrying on with its map"
    assert expected in said and "Traceback" not in said, said
