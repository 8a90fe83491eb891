"""In-process transport: the same world loop and agent cores exchanging the same messages, without Zenoh.

Each agent still receives only its own observation; the order of messages is the lockstep order of the Zenoh run.
As in ROS 2's intra-process transport, messages pass as objects and are encoded only for the sink (the recorder).
The world builds each message exactly as decoding its bytes would (tests/world/test_wire_identity.py checks that),
so the run is the same as over Zenoh, bit for bit.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from robot_agent.agent import Agent
from robot_agent.node import AgentOptions, agent_for, save
from tools.run.distraction import BACK, Distraction, Timetable
from world import protocol as wire
from world.loop import FINISHED, LockstepLoop
from world.protocol.scenario import Scenario, from_dict
from world.sim import World


@dataclass
class InprocResult:
    loop: LockstepLoop
    agents: dict[str, Agent]
    messages: int = 0


def run_inproc(scenario: Scenario, agent_options: list[AgentOptions], seed: int, sim_seconds: float,
               namespace: str = wire.DEFAULT_NAMESPACE, sink: Callable[[str, bytes], None] | None = None,
               on_tick: Callable[[LockstepLoop], None] | None = None,
               on_message: Callable[[str, object], None] | None = None,
               distractions: tuple[Distraction, ...] = ()) -> InprocResult:
    """Run one lockstep trial. `sink` sees every (key, payload) in publish order, as a recorder would;
    `on_message` sees the same as (key, message), for a caller that would only decode the payload again;
    `distractions` take robots out and put the same agents back (tools/run/distraction.py)."""
    loop, parsed = lockstep_world(scenario, seed, sim_seconds, len(agent_options), namespace)
    keys = loop.keys
    agents = {o.robot_id: agent_for(o, parsed) for o in agent_options}
    obs_keys = {keys.obs(rid): rid for rid in agents}
    result = InprocResult(loop, agents)
    tap = _tap(sink, on_message)
    timetable = Timetable(distractions) if distractions else None
    for robot_id in agents:
        loop.on_join(robot_id)
    pending = loop.start()
    while True:
        for key, msg in pending:
            result.messages += 1
            if tap is not None:
                tap(key, msg)
            robot_id = obs_keys.get(key)
            if robot_id is not None:
                _answer(agents[robot_id], msg, keys, loop, tap, result)
        if loop.phase == FINISHED:
            break
        if on_tick is not None:
            on_tick(loop)
        pending = (_distract(loop, timetable) if timetable is not None else []) + loop.advance()
    for options in agent_options:
        save(agents[options.robot_id], options.save_qtable)
    return result


def _distract(loop: LockstepLoop, timetable: Timetable) -> list:
    """The removals due at this tick boundary, as the world's lease would remove a stopped agent over Zenoh
    (before the tick is stepped); the returns join at the boundary, as a continued agent's token does. A leave due
    before the robot's return was admitted waits for the next boundary, as it waits over Zenoh."""
    out = []
    for due in timetable.due(loop.world.stamp_ns):
        _, step, robot_id = due
        if step == BACK:
            loop.on_join(robot_id)
        elif robot_id in loop.world.targets:
            out += loop.on_leave(robot_id)
        else:
            timetable.hold(due)
    return out


def lockstep_world(scenario: Scenario, seed: int, sim_seconds: float, robots: int,
                   namespace: str = wire.DEFAULT_NAMESPACE) -> tuple[LockstepLoop, Scenario]:
    """The world's lockstep loop for one trial, and the scenario as every agent parses it from the world's config
    (parsed once for all of them)."""
    world = World(scenario, seed)
    loop = LockstepLoop(world, wire.Keys(namespace), max(1, round(sim_seconds / scenario.clock.dt)), robots)
    config = wire.decode(wire.encode(wire.WorldConfig(scenario.to_dict(), scenario.referee.circuit_values)),
                         wire.WorldConfig)
    return loop, from_dict(config.scenario)


def _tap(sink, on_message):
    """One callable for what the caller listens to; None when nothing listens, so nothing is encoded."""
    if sink is None:
        return on_message

    def tap(key: str, msg) -> None:
        sink(key, wire.encode(msg))
        if on_message is not None:
            on_message(key, msg)
    return tap


def _answer(agent: Agent, obs: wire.Observation, keys: wire.Keys, loop: LockstepLoop, tap,
            result: InprocResult) -> None:
    if obs.final:
        return
    command, status = agent.step(obs)
    loop.on_local_command(agent.robot_id, command)
    result.messages += 1 + (status is not None)
    if tap is not None:
        tap(keys.cmd(agent.robot_id), command)
        if status is not None:
            tap(keys.status(agent.robot_id), status)


def default_agents(robots: int, controller: str = "vc", seed: int = 0, circuits: list[int] | None = None,
                   qtables: Path | None = None, save_qtables: Path | None = None) -> list[AgentOptions]:
    circuits = circuits or [1] * robots
    return [AgentOptions(robot_id=wire.robot_id_of(i), controller=controller, circuit=circuits[i], seed=seed,
                         qtable=None if qtables is None else qtables / f"r{i}.json",
                         save_qtable=None if save_qtables is None else save_qtables / f"r{i}.json")
            for i in range(robots)]
