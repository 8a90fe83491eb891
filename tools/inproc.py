"""In-process transport: the same world loop and agent cores exchanging the same encoded bytes, without Zenoh.

Each agent still receives only its own observation; the order of messages is the lockstep order of the Zenoh run.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from robot_agent.agent import Agent
from robot_agent.node import AgentOptions, agent_for, save
from world import protocol as wire
from world.loop import FINISHED, LockstepLoop
from world.protocol.scenario import Scenario, from_dict
from world.sim import World


@dataclass
class InprocResult:
    loop: LockstepLoop
    agents: dict[str, Agent]
    events: list = field(default_factory=list)
    messages: int = 0


def run_inproc(scenario: Scenario, agent_options: list[AgentOptions], seed: int, sim_seconds: float,
               namespace: str = wire.DEFAULT_NAMESPACE, sink: Callable[[str, bytes], None] | None = None,
               on_tick: Callable[[LockstepLoop], None] | None = None) -> InprocResult:
    """Run one lockstep trial; `sink` sees every (key, payload) in publish order, as a recorder would."""
    keys = wire.Keys(namespace)
    world = World(scenario, seed)
    loop = LockstepLoop(world, keys, max(1, round(sim_seconds / scenario.clock.dt)), len(agent_options))
    config = wire.decode(wire.encode(wire.WorldConfig(scenario.to_dict(), scenario.referee.circuit_values)),
                         wire.WorldConfig)
    parsed = from_dict(config.scenario)   # what every agent would parse from the config: once for all of them
    agents = {o.robot_id: agent_for(o, parsed) for o in agent_options}
    obs_keys = {keys.obs(rid): rid for rid in agents}
    result = InprocResult(loop, agents)
    for robot_id in agents:
        loop.on_join(robot_id)
    pending = loop.start()
    while True:
        for key, payload in pending:
            result.messages += 1
            if sink is not None:
                sink(key, payload)
            robot_id = obs_keys.get(key)
            if robot_id is not None:
                _answer(agents[robot_id], payload, keys, loop, sink, result)
        if loop.phase == FINISHED:
            break
        if on_tick is not None:
            on_tick(loop)
        pending = loop.advance()
    for options in agent_options:
        save(agents[options.robot_id], options.save_qtable)
    return result


def _answer(agent: Agent, payload: bytes, keys: wire.Keys, loop: LockstepLoop, sink, result: InprocResult) -> None:
    obs = wire.decode(payload, wire.Observation)
    if obs.final:
        return
    command, status = agent.step(obs)
    cmd_payload = wire.encode(command)
    loop.on_command(agent.robot_id, cmd_payload)
    result.messages += 1 + (status is not None)
    if sink is not None:
        sink(keys.cmd(agent.robot_id), cmd_payload)
        if status is not None:
            sink(keys.status(agent.robot_id), wire.encode(status))


def default_agents(robots: int, controller: str = "vc", seed: int = 0, circuits: list[int] | None = None,
                   qtables: Path | None = None, save_qtables: Path | None = None) -> list[AgentOptions]:
    circuits = circuits or [1] * robots
    return [AgentOptions(robot_id=wire.robot_id_of(i), controller=controller, circuit=circuits[i], seed=seed,
                         qtable=None if qtables is None else qtables / f"r{i}.json",
                         save_qtable=None if save_qtables is None else save_qtables / f"r{i}.json")
            for i in range(robots)]
