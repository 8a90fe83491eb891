"""An agent's snapshot: a fresh agent restored from it answers every later observation as the original does; a
snapshot of another robot or controller is refused."""
from __future__ import annotations

import pickle

import numpy as np
import pytest

from robot_agent.agent import Agent, make_policy
from robot_agent.checkpoint import AgentSnapshotError, agent_snapshot, restore_agent
from tests.robot_agent.test_agent import SCENARIO, blocked_laser, clear_laser, observation
from world import protocol as wire


def fresh(controller: str, robot_id: str = "r0", seed: int = 0) -> Agent:
    policy = make_policy(controller, SCENARIO, np.random.default_rng(seed), circuit=2)
    return Agent(robot_id, SCENARIO, policy, np.random.default_rng(seed + 1))


def observations(ticks: range, rng: np.random.Generator) -> list[wire.Observation]:
    """Observations that make an agent decide, avoid, escape and steer round the block: arrivals every 40 ticks,
    walls ahead now and then, stalls in runs long enough to escape, a pose that wanders on."""
    out = []
    x, y, heading = 1.0, 7.0, 0.0   # the top corridor
    for tick in ticks:
        carrying = bool((tick // 40) % 2)
        arrival = (1.0, 1.0, 1.0) if tick % 40 == 0 and tick else None
        laser = blocked_laser(float(rng.uniform(0.2, 0.9))) if tick % 17 < 3 else clear_laser()
        x = min(11.0, max(1.0, x + float(rng.uniform(-0.1, 0.2))))
        y = min(7.5, max(6.6, y + float(rng.normal(0, 0.05))))
        heading += float(rng.normal(0, 0.1))
        out.append(observation(tick, carrying, arrival, laser, blobs=[(0.0, 0.8, 30.0)] if tick % 23 < 2 else (),
                               pose=(x, y, heading), stalled=tick % 29 < 7))
    return out


def answers(agent: Agent, seen: list[wire.Observation]) -> list:
    return [agent.step(obs) for obs in seen]


@pytest.mark.parametrize("controller", ["vc", "random", "static"])
def test_a_restored_agent_answers_as_the_original(controller):
    rng = np.random.default_rng(4)
    original = fresh(controller)
    answers(original, observations(range(0, 150), rng))
    restored = fresh(controller, seed=99)   # other streams, other tables: all of it comes from the snapshot
    restore_agent(restored, pickle.loads(pickle.dumps(agent_snapshot(original))))
    later = observations(range(150, 400), rng)
    assert answers(restored, later) == answers(original, later)
    assert restored.policy.q.tolist() == original.policy.q.tolist()
    assert restored.tally == original.tally and restored.motor == original.motor


def test_a_snapshot_of_another_robot_or_controller_is_refused():
    snapshot = agent_snapshot(fresh("vc"))
    with pytest.raises(AgentSnapshotError, match="r0"):
        restore_agent(fresh("vc", robot_id="r1"), snapshot)
    with pytest.raises(AgentSnapshotError, match="random"):
        restore_agent(fresh("random"), snapshot)


def test_a_restored_pickup_route_agent_keeps_the_source_it_loaded_at():
    from tests.robot_agent.test_agent import ends_agent, heading_for_sink_2

    original = ends_agent("pickup")
    source_2 = next(b.id for b in original.scenario.beacons if b.circuit == 2 and b.role == "source")
    heading_for_sink_2(original, source_2)
    restored = ends_agent("pickup")
    restore_agent(restored, pickle.loads(pickle.dumps(agent_snapshot(original))))
    assert restored.last_source == original.last_source == source_2
