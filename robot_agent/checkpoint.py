"""Snapshots of one agent between ticks (after it answered tick k), and their restore into a fresh agent.

Plain data, like the world's side (world/checkpoint.py, which the agent may not import): the policy's table and RNG,
the agent's own RNG, its tally, motor state, current behaviour and state, and its route. What the agent only caches
(its laser's last clearance, its behaviour texts, the route map's plans) is rebuilt from the same inputs, so it is
left out.
"""
from __future__ import annotations

from dataclasses import asdict

import numpy as np

from robot_agent.agent import Agent
from robot_agent.behaviours import MotorState

AGENT_SNAPSHOT_VERSION = 1


class AgentSnapshotError(ValueError):
    """A snapshot that is not of this agent or not of this code."""


def agent_snapshot(agent: Agent) -> dict:
    policy = agent.policy
    rng = getattr(policy, "rng", None)   # the static policy draws nothing
    return {
        "version": AGENT_SNAPSHOT_VERSION,
        "robot_id": agent.robot_id,
        "controller": policy.name,
        "q": np.array(policy.q),
        "policy_rng": None if rng is None else rng.bit_generator.state,
        "rng": agent.rng.bit_generator.state,
        "tally": asdict(agent.tally),
        "motor": asdict(agent.motor),
        "action": None if agent.action is None else agent.action.index,
        "state": agent.state,
        "route": agent.route.snapshot(),
        "last_source": agent.last_source,
    }


def restore_agent(agent: Agent, snapshot: dict) -> None:
    """Make a fresh agent, built with the snapshot's options, the snapshot's agent."""
    _check(agent, snapshot)
    policy = agent.policy
    policy.q = np.array(snapshot["q"], dtype=float)
    if snapshot["policy_rng"] is not None:
        policy.rng.bit_generator.state = snapshot["policy_rng"]
    agent.rng.bit_generator.state = snapshot["rng"]
    for name, value in snapshot["tally"].items():
        setattr(agent.tally, name, value)
    agent.motor = MotorState(**snapshot["motor"])
    agent.action = None if snapshot["action"] is None else agent.actions[snapshot["action"]]
    agent.state = snapshot["state"]
    agent.route.restore(snapshot["route"])
    agent.last_source = snapshot.get("last_source")   # absent from the snapshots of code before the "pickup" route


def _check(agent: Agent, snapshot: dict) -> None:
    if snapshot.get("version") != AGENT_SNAPSHOT_VERSION:
        raise AgentSnapshotError(f"agent snapshot version {snapshot.get('version')!r}, this code reads "
                                 f"{AGENT_SNAPSHOT_VERSION}")
    if (snapshot["robot_id"], snapshot["controller"]) != (agent.robot_id, agent.policy.name):
        raise AgentSnapshotError(f"the snapshot is of {snapshot['robot_id']} ({snapshot['controller']}), not of "
                                 f"{agent.robot_id} ({agent.policy.name})")
    if np.shape(snapshot["q"]) != agent.policy.q.shape:
        raise AgentSnapshotError(f"the snapshot's Q-table is {np.shape(snapshot['q'])}, this agent's "
                                 f"{agent.policy.q.shape}")
