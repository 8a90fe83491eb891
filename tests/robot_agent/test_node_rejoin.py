"""An agent moved onto another world's map keeps what it learnt and drives by the new map; while it does not know
which world it serves, it answers none."""
from __future__ import annotations

from dataclasses import replace
from types import SimpleNamespace

import numpy as np

from robot_agent.node import AgentOptions, ObservationServer, agent_for, on_new_map
from world import protocol as wire
from world.protocol.scenario import Scenario


def test_on_a_new_map_the_policy_and_tally_carry_over_and_the_beacon_positions_are_the_new_ones():
    paper = Scenario()
    moved_beacons = tuple(replace(b, y=b.y - 0.5 if b.y > paper.arena.height / 2 else b.y + 0.5)
                          for b in paper.beacons)
    other = replace(paper, beacons=moved_beacons)
    agent = agent_for(AgentOptions("r3", seed=5), paper)
    agent.policy.q[:] = np.arange(agent.policy.q.size).reshape(agent.policy.q.shape)
    agent.tally.cumulative_reward = 42.0

    moved = on_new_map(agent, other)

    assert moved.policy is agent.policy and moved.rng is agent.rng and moved.tally is agent.tally
    assert moved.actions == agent.actions
    assert moved._positions == {b.id: (b.x, b.y) for b in moved_beacons} != agent._positions
    assert moved.scenario is other and moved.robot_id == "r3"


class _Payload:
    def __init__(self, data: bytes):
        self.data = data

    def to_bytes(self) -> bytes:
        return self.data


class _Sent(list):
    def put(self, payload: bytes) -> None:
        self.append(wire.decode(payload))


def _observation(tick: int) -> SimpleNamespace:
    from tests.robot_agent.test_agent import observation

    return SimpleNamespace(payload=_Payload(wire.encode(replace(observation(tick), robot_id="r3"))))


def test_while_the_map_is_in_doubt_observations_are_held_and_the_latest_is_answered_on_the_new_map():
    paper = Scenario()
    agent = agent_for(AgentOptions("r3", seed=5), paper)
    commands = _Sent()
    server = ObservationServer(agent, commands, _Sent(), AgentOptions("r3"))
    server.on_observation(_observation(1))
    assert [c.tick for c in commands] == [1]

    server.doubt_map()
    server.on_observation(_observation(2))
    server.on_observation(_observation(3))
    assert [c.tick for c in commands] == [1]          # nothing answered while in doubt

    moved = on_new_map(agent, paper)
    server.trust_map(moved)
    assert [c.tick for c in commands] == [1, 3] and server.agent is moved
    server.on_observation(_observation(4))
    server.trust_map(moved)                           # nothing held: nothing answered again
    assert [c.tick for c in commands] == [1, 3, 4]


def test_a_final_observation_while_the_map_is_in_doubt_ends_the_run():
    server = ObservationServer(agent_for(AgentOptions("r3"), Scenario()), _Sent(), _Sent(), AgentOptions("r3"))
    server.doubt_map()
    final = replace(wire.decode(_observation(7).payload.to_bytes(), wire.Observation), final=True)
    server.on_observation(SimpleNamespace(payload=_Payload(wire.encode(final))))
    assert server.ends.get_nowait() == 0 and server.held is None
