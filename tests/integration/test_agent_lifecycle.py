"""Agents joining, hanging, stopping and resuming from saved Q-tables, as real processes over Zenoh."""
from __future__ import annotations

import json
import os
import signal
import threading

import numpy as np
import pytest

from robot_agent.agent import actions_of
from robot_agent.policies import load_qtable, save_qtable
from world import protocol as wire
from world.protocol.scenario import Scenario

from .conftest import wait_until

pytestmark = pytest.mark.integration


class Listener:
    def __init__(self, session, keys: wire.Keys):
        self.messages: list = []
        self.lock = threading.Lock()
        for key in (keys.all_events, keys.progress, keys.state, keys.all_robot_status):
            session.declare_subscriber(key, self.on_sample)

    def on_sample(self, sample):
        with self.lock:
            self.messages.append(wire.decode(sample.payload.to_bytes()))

    def of(self, cls):
        with self.lock:
            return [m for m in self.messages if isinstance(m, cls)]

    def tick(self) -> int:
        progress = self.of(wire.Progress)
        return progress[-1].tick if progress else -1


def test_sigterm_saves_the_qtable_and_the_world_removes_the_robot(net, processes, tmp_path):
    path = tmp_path / "r0.json"
    processes.append(net.world("--robots", "1", "--sim-seconds", "100000"))
    with net.session() as session:
        listener = Listener(session, net.keys)
        processes.append(agent := net.agent("r0", "--save-qtable", str(path)))
        wait_until(lambda: listener.tick() > 100, 60, "the run to start")
        agent.send_signal(signal.SIGTERM)
        assert agent.wait(20) == 0
        wait_until(lambda: listener.of(wire.RemovalEvent), 10, "the removal")
    q = load_qtable(path, actions_of(Scenario()))
    assert q.shape == (2, 4)
    assert json.loads(path.read_text())["decisions"] >= 1


def test_an_agent_starts_from_the_qtable_it_is_given(net, processes, tmp_path):
    actions = actions_of(Scenario())
    q = np.array([[5.0, -1.0, 2.0, -1.0], [-1.0, 7.0, -1.0, 3.0]])
    path = tmp_path / "start.json"
    save_qtable(path, "r0", actions, q, 0)
    processes.append(net.world("--robots", "1", "--sim-seconds", "100000"))
    with net.session() as session:
        listener = Listener(session, net.keys)
        processes.append(net.agent("r0", "--qtable", str(path)))
        first = wait_until(lambda: listener.of(wire.AgentStatus), 60, "the first decision")[0]
    assert first.q_values == tuple(q.ravel())


def test_a_hung_agent_is_removed_at_its_lease_and_never_leaves_two_bodies(net, processes):
    processes.append(net.world("--robots", "2", "--sim-seconds", "100000"))
    with net.session() as session:
        listener = Listener(session, net.keys)
        processes += [net.agent("r0"), hung := net.agent("r1")]
        wait_until(lambda: listener.tick() > 50, 60, "the run to start")
        os.kill(hung.pid, signal.SIGSTOP)
        removal = wait_until(lambda: listener.of(wire.RemovalEvent), 15, "removal at the lease")
        assert [r.robot_id for r in removal] == ["r1"]
        tick = listener.tick()
        wait_until(lambda: listener.tick() > tick + 100, 30, "the rest to go on")
        os.kill(hung.pid, signal.SIGCONT)
        tick = listener.tick()
        wait_until(lambda: listener.tick() > tick + 100, 30, "the run to go on after SIGCONT")
        states = listener.of(wire.WorldState)
    assert all(len(set(s.robot_ids)) == len(s.robot_ids) for s in states)
    assert all(s.robot_ids.count("r1") <= 1 for s in states)


def test_realtime_clock_runs_to_the_end(net, processes):
    processes.append(world := net.world("--robots", "1", "--sim-seconds", "20", "--clock", "realtime",
                                        "--speed", "20"))
    with net.session() as session:
        listener = Listener(session, net.keys)
        processes.append(net.agent("r0"))
        assert world.wait(60) == 0
        finish = [e for e in listener.of(wire.RunEvent) if e.phase == "finish"]
    assert finish and finish[0].stamp_ns == 20 * 10 ** 9
