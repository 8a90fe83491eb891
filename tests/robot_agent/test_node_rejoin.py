"""An agent moved onto another world's map keeps what it learnt and drives by the new map."""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from robot_agent.node import AgentOptions, agent_for, on_new_map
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
