"""In-process transport: the same world loop and agent cores exchanging the same messages, without Zenoh.

Each agent still receives only its own observation; the order of messages is the lockstep order of the Zenoh run.
As in ROS 2's intra-process transport, messages pass as objects and are encoded only for the sink (the recorder).
The world builds each message exactly as decoding its bytes would (tests/world/test_wire_identity.py checks that),
so the run is the same as over Zenoh, bit for bit.

A run can be snapshotted at tick boundaries and resumed from a snapshot in another process, bit for bit: the world's
side is world/checkpoint.py's, each agent's robot_agent/checkpoint.py's; one file holds them all, with the
distractions' timetable and whatever the caller keeps along.
"""
from __future__ import annotations

from collections.abc import Callable, Generator
from dataclasses import dataclass
from pathlib import Path
from typing import TypeVar

from robot_agent.agent import Agent
from robot_agent.checkpoint import agent_snapshot, restore_agent
from robot_agent.node import AgentOptions, agent_for, save
from tools.run.distraction import BACK, Distraction, Timetable
from world import protocol as wire
from world.checkpoint import SnapshotError, loop_snapshot, restore_loop, write_snapshot
from world.protocol.checkpoints import ArrayStore, arrays_file
from world.loop import FINISHED, LockstepLoop
from world.protocol.scenario import Scenario, from_dict
from world.sim import World

INPROC_SNAPSHOT_VERSION = 1
STEP_TICKS = 100   # inproc_steps pauses this often: 10 simulated s, 20 to 30 ms of a six-robot trial here
T = TypeVar("T")


@dataclass
class InprocResult:
    loop: LockstepLoop
    agents: dict[str, Agent]
    messages: int = 0


@dataclass(frozen=True)
class Checkpoints:
    """Snapshot the run every `every_s` simulated seconds into `path`, each replacing the last; `keep()` is the
    caller's own state at that tick (e.g. what its listeners gathered), stored in the snapshot as "kept"."""
    path: Path
    every_s: float
    keep: Callable[[], object] = lambda: None


def run_inproc(scenario: Scenario, agent_options: list[AgentOptions], seed: int, sim_seconds: float,
               namespace: str = wire.DEFAULT_NAMESPACE, sink: Callable[[str, bytes], None] | None = None,
               on_tick: Callable[[LockstepLoop], None] | None = None,
               on_message: Callable[[str, object], None] | None = None,
               distractions: tuple[Distraction, ...] = (), checkpoints: Checkpoints | None = None,
               resume: dict | None = None) -> InprocResult:
    """Run one lockstep trial. `sink` sees every (key, payload) in publish order, as a recorder would;
    `on_message` sees the same as (key, message), for a caller that would only decode the payload again;
    `distractions` take robots out and put the same agents back (tools/run/distraction.py).

    With `checkpoints` the run is snapshotted at tick boundaries (after on_tick); `resume`, a snapshot (read_snapshot),
    runs on from its tick with the same arguments the snapshotted run had: the messages from there on, the agents
    and the end are those of the run that was never stopped."""
    return drain(inproc_steps(scenario, agent_options, seed, sim_seconds, namespace, sink, on_tick, on_message,
                              distractions, checkpoints, resume))


def drain(steps: Generator[None, None, T]) -> T:
    """Run `steps` to its end; what it returns."""
    while True:
        try:
            next(steps)
        except StopIteration as end:
            return end.value


def inproc_steps(scenario: Scenario, agent_options: list[AgentOptions], seed: int, sim_seconds: float,
                 namespace: str = wire.DEFAULT_NAMESPACE, sink: Callable[[str, bytes], None] | None = None,
                 on_tick: Callable[[LockstepLoop], None] | None = None,
                 on_message: Callable[[str, object], None] | None = None,
                 distractions: tuple[Distraction, ...] = (), checkpoints: Checkpoints | None = None,
                 resume: dict | None = None, ticks_a_step: int = STEP_TICKS) -> Generator[None, None, InprocResult]:
    """run_inproc's trial as a generator that pauses every `ticks_a_step` ticks, so that a caller can run two
    trials in turns (tools/experiments/checkpoint_bench.py times the two a step at a time); it returns the result."""
    run = _Run.resumed(scenario, agent_options, seed, sim_seconds, resume, distractions, namespace) if resume else \
        _Run.fresh(scenario, agent_options, seed, sim_seconds, distractions, namespace, checkpoints is not None)
    run.tap = _tap(sink, on_message)
    every = None if checkpoints is None else max(1, round(checkpoints.every_s / scenario.clock.dt))
    # the journal's packed steps, written once each; a run from the start empties what a killed one left there
    store = None if checkpoints is None else ArrayStore(arrays_file(checkpoints.path), fresh=resume is None)
    loop = run.loop
    pending = run.boundary() if resume else run.start()
    try:
        while True:
            run.deliver(pending)
            if loop.phase == FINISHED:
                break
            if on_tick is not None:
                on_tick(loop)
            if every is not None and loop.world.tick % every == 0 and loop.world.tick:   # none at the start
                write_snapshot(checkpoints.path, run.snapshot(checkpoints.keep()), store)  # type: ignore[union-attr]
            if loop.world.tick % ticks_a_step == 0:
                yield
            pending = run.boundary()
    finally:
        if store is not None:
            store.close()
    for options in agent_options:
        save(run.agents[options.robot_id], options.save_qtable)
    return run.result


@dataclass
class _Run:
    """One in-process run's objects: the loop (and its world), the agents and the distractions' timetable."""
    loop: LockstepLoop
    agents: dict[str, Agent]
    timetable: Timetable | None
    result: InprocResult
    tap: Callable[[str, object], None] | None = None

    def __post_init__(self):
        self.obs_keys = {self.loop.keys.obs(rid): rid for rid in self.agents}   # observation key -> its robot

    @classmethod
    def fresh(cls, scenario: Scenario, agent_options: list[AgentOptions], seed: int, sim_seconds: float,
              distractions: tuple[Distraction, ...], namespace: str, journal: bool) -> "_Run":
        loop, parsed = lockstep_world(scenario, seed, sim_seconds, len(agent_options), namespace)
        if journal:   # a snapshot needs every input of the physics from the start
            loop.world.physics.start_journal()
        agents = {o.robot_id: agent_for(o, parsed) for o in agent_options}
        return cls(loop, agents, Timetable(distractions) if distractions else None, InprocResult(loop, agents))

    @classmethod
    def resumed(cls, scenario: Scenario, agent_options: list[AgentOptions], seed: int, sim_seconds: float,
                snapshot: dict, distractions: tuple[Distraction, ...], namespace: str) -> "_Run":
        loop = restore_loop(scenario, snapshot["loop"])
        _check_same_run(loop, snapshot, agent_options, seed, sim_seconds, namespace)
        parsed = agents_scenario(scenario)
        agents = {o.robot_id: agent_for(o, parsed) for o in agent_options}
        for robot_id, agent in agents.items():
            restore_agent(agent, snapshot["agents"][robot_id])
        timetable = Timetable(distractions) if distractions else None
        if timetable is not None:
            timetable.restore(snapshot["timetable"])
        return cls(loop, agents, timetable, InprocResult(loop, agents, snapshot["messages"]))

    def start(self) -> list:
        for robot_id in self.agents:
            self.loop.on_join(robot_id)
        return self.loop.start()

    def boundary(self) -> list:
        """Past the tick boundary: the distractions due, then the world's step."""
        due = _distract(self.loop, self.timetable) if self.timetable is not None else []
        return due + self.loop.advance()

    def deliver(self, pending: list) -> None:
        """Each message to the listeners and each observation to its agent, whose answers go to the loop."""
        keys, tap, result, agents, obs_keys = self.loop.keys, self.tap, self.result, self.agents, self.obs_keys
        for key, msg in pending:
            result.messages += 1
            if tap is not None:
                tap(key, msg)
            robot_id = obs_keys.get(key)
            if robot_id is not None:
                _answer(agents[robot_id], msg, keys, self.loop, tap, result)

    def snapshot(self, kept: object = None) -> dict:
        """Everything that decides the rest of the run, at this tick boundary; `kept` is stored along."""
        return {"version": INPROC_SNAPSHOT_VERSION, "loop": loop_snapshot(self.loop),
                "agents": {rid: agent_snapshot(agent) for rid, agent in self.agents.items()},
                "timetable": None if self.timetable is None else self.timetable.snapshot(),
                "messages": self.result.messages, "kept": kept}


def _check_same_run(loop: LockstepLoop, snapshot: dict, agent_options: list[AgentOptions], seed: int,
                    sim_seconds: float, namespace: str) -> None:
    """A snapshot resumes only the run it was taken of (its scenario restore_loop checks)."""
    if snapshot.get("version") != INPROC_SNAPSHOT_VERSION:
        raise SnapshotError(f"in-process snapshot version {snapshot.get('version')!r}, this code reads "
                            f"{INPROC_SNAPSHOT_VERSION}")
    if (loop.world.seed, loop.end_tick, loop.keys.ns) != (seed, _end_tick(loop.world.scenario, sim_seconds), namespace):
        raise SnapshotError("the snapshot is of a run with another seed, length or namespace")
    if sorted(snapshot["agents"]) != sorted(o.robot_id for o in agent_options):
        raise SnapshotError(f"the snapshot is of robots {sorted(snapshot['agents'])}")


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
    loop = LockstepLoop(world, wire.Keys(namespace), _end_tick(scenario, sim_seconds), robots)
    return loop, agents_scenario(scenario)


def _end_tick(scenario: Scenario, sim_seconds: float) -> int:
    return max(1, round(sim_seconds / scenario.clock.dt))


def agents_scenario(scenario: Scenario) -> Scenario:
    """The scenario as every agent parses it from the world's config."""
    config = wire.decode(wire.encode(wire.WorldConfig(scenario.to_dict(), scenario.referee.circuit_values)),
                         wire.WorldConfig)
    return from_dict(config.scenario)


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
