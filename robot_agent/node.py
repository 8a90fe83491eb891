"""One robot as an OS process: subscribes to its own observations only, answers each with a command over Zenoh."""
from __future__ import annotations

import json
import logging
import queue
import signal
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import zenoh

from robot_agent.agent import Agent, actions_of, make_policy
from robot_agent.checkpoint import AgentSnapshotError, agent_snapshot, restore_agent
from robot_agent.policies import load_qtable, save_qtable
from world import protocol as wire
from world.protocol import checkpoints
from world.protocol.scenario import Scenario, from_dict
from world.protocol.session import open_session, session_config

log = logging.getLogger("vchain.agent")

AGENT_LEASE_MS = 1000        # a hung agent is dropped by the world within about this long
_SAVE_EVERY_SECONDS = 30.0


@dataclass
class AgentOptions:
    robot_id: str
    namespace: str = wire.DEFAULT_NAMESPACE
    connect: tuple[str, ...] = ()
    controller: str = "vc"
    circuit: int = 1
    seed: int = 0
    qtable: Path | None = None          # start from this table
    save_qtable: Path | None = None     # save here on exit, on SIGTERM and periodically
    wait_seconds: float = 30.0          # for the world to come up
    exit_on_world_loss: bool = False
    save_every_seconds: float = _SAVE_EVERY_SECONDS
    zenoh_config: Path | None = None    # --zenoh-config: the base of the session's Zenoh config (e.g. a login)
    checkpoint_every_s: float = 0.0     # the world's interval (its lockstep ticks); 0: none
    checkpoint_dir: Path | None = None  # the run's checkpoint directory: this robot's files, and the rollback's
    resume: bool = False                # start from this robot's file of the tick the world resumes from


def agent_seed(seed: int, robot_id: str) -> np.random.SeedSequence:
    return np.random.SeedSequence([seed, wire.robot_index(robot_id)])


def fetch_config(session, keys: wire.Keys, wait_seconds: float) -> wire.WorldConfig:
    """Ask the world's queryable for the map; a get before the world is up returns nothing, so retry."""
    deadline = time.monotonic() + wait_seconds
    while True:
        for reply in session.get(keys.config, timeout=2.0):
            if reply.ok is not None:
                return wire.decode(reply.ok.payload.to_bytes(), wire.WorldConfig)
        if time.monotonic() >= deadline:
            raise TimeoutError(f"no world answered on {keys.config} within {wait_seconds:.0f} s")
        time.sleep(0.2)


def build_agent(options: AgentOptions, config: wire.WorldConfig) -> Agent:
    return agent_for(options, from_dict(config.scenario))


def agent_rngs(seed: int, robot_id: str) -> tuple[np.random.Generator, np.random.Generator]:
    """A robot's two random streams: its policy's and its behaviours' (so a learner outside can take the first)."""
    policy_rng, motor_rng = (np.random.default_rng(s) for s in agent_seed(seed, robot_id).spawn(2))
    return policy_rng, motor_rng


def agent_for(options: AgentOptions, scenario: Scenario) -> Agent:
    """The agent of `options` on an already parsed scenario (many in-process agents share one)."""
    policy_rng, motor_rng = agent_rngs(options.seed, options.robot_id)
    q = load_qtable(options.qtable, actions_of(scenario)) if options.qtable else None
    policy = make_policy(options.controller, scenario, policy_rng, options.circuit, q)
    return Agent(options.robot_id, scenario, policy, motor_rng)


def save(agent: Agent, path: Path | None) -> None:
    if path is not None:
        save_qtable(path, agent.robot_id, agent.actions, agent.policy.q, agent.tally.decisions)


def run(options: AgentOptions, stop: threading.Event) -> int:
    """Serve observations until the world's final tick, a stop request or (if asked) the world's loss."""
    try:
        return _run(options, stop)
    finally:
        ignore_stop_signals_while_exiting()


def _run(options: AgentOptions, stop: threading.Event) -> int:
    keys = wire.Keys(options.namespace)
    zenoh_config = session_config("client", connect=list(options.connect), lease_ms=AGENT_LEASE_MS,
                                  config_file=options.zenoh_config)
    with open_session(zenoh_config, options.wait_seconds) as session:
        config = fetch_config(session, keys, options.wait_seconds)
        agent = build_agent(options, config)
        block = zenoh.CongestionControl.BLOCK
        cmd_pub = CountingPublisher(session.declare_publisher(keys.cmd(options.robot_id), congestion_control=block))
        status_pub = CountingPublisher(
            session.declare_publisher(keys.status(options.robot_id), congestion_control=block))
        server = ObservationServer(agent, cmd_pub, status_pub, options)
        session.declare_subscriber(keys.obs(options.robot_id), server.on_observation)
        # With history: Zenoh reports the loss of a router-held token (the world killed) only to a subscriber
        # that has seen the token; without it an agent never learnt that the world went away.
        session.liveliness().declare_subscriber(keys.alive_world, server.on_world_liveliness, history=True)
        # Subscribers first, token last: the world gives us a body only once we can hear it. The token stays
        # declared for the agent's life; Zenoh re-declares it to a world it reconnects to.
        token = session.liveliness().declare_token(keys.alive_robot(options.robot_id))
        rejoin = Rejoin(server, session, keys, options, config.scenario)
        try:
            return wait_for_the_end(server, options, stop, rejoin)
        finally:
            server.close()
            token.undeclare()
            report_published(options.robot_id, {keys.cmd(options.robot_id): cmd_pub.count,
                                                keys.status(options.robot_id): status_pub.count})


class CountingPublisher:
    """A Zenoh publisher that counts its puts, so the agent can say at exit what it published."""

    def __init__(self, publisher):
        self.publisher = publisher
        self.count = 0

    def put(self, payload: bytes) -> None:
        self.publisher.put(payload)
        self.count += 1


def report_published(robot_id: str, counts: dict[str, int]) -> None:
    """The agent's last line on stderr: messages published per key (what a lossless recording must hold)."""
    print(json.dumps({"robot": robot_id, "published": counts}), file=sys.stderr, flush=True)


WORLD_LOST, WORLD_BACK = "world lost", "world back"


class ObservationServer:
    """Answers each observation with a command inside Zenoh's callback, and posts the end of the run (the final
    observation, or the world's loss) for the main thread.

    Answering on Zenoh's callback thread, instead of handing every observation on to the main thread, takes one
    thread wake-up per robot out of every lockstep tick. The lock keeps the agent whole if Zenoh ever calls from two
    threads at once, and lets close() save the Q-table after the last answer.
    """

    def __init__(self, agent: Agent, cmd_pub, status_pub, options: AgentOptions):
        self.agent = agent
        self.cmd_pub, self.status_pub = cmd_pub, status_pub
        self.options = options
        self.ends: queue.SimpleQueue = queue.SimpleQueue()   # exit statuses, WORLD_LOST, WORLD_BACK
        self.lock = threading.Lock()
        self.bad = 0
        self.closed = False
        self.last_save = time.monotonic()
        self.map_known = True
        self.held: bytes | None = None   # the latest observation while the map is in doubt
        self.last_tick: int | None = None   # of the last observation answered
        self.checkpoint_every = (checkpoints.every_ticks(options.checkpoint_every_s, agent.scenario.clock.dt)
                                 if options.checkpoint_every_s > 0 and options.checkpoint_dir is not None else 0)
        self.checkpoint_failures = 0

    def on_observation(self, sample) -> None:
        payload = sample.payload.to_bytes()
        with self.lock:
            if self.closed:
                return
            if self.map_known:
                self.answer(payload)
            else:
                self.hold(payload)

    def hold(self, payload: bytes) -> None:
        """Keep the latest observation for trust_map(); but a final one ends the run at once (a world that has
        finished drops its token, which may reach the agent before the final observation does)."""
        try:
            final = wire.decode(payload, wire.Observation).final
        except wire.ProtocolError:
            final = False   # answer() counts it
        if final:
            self.ends.put(0)
        else:
            self.held = payload

    def doubt_map(self) -> None:
        """Hold observations unanswered until trust_map(): the world that sends them may be another one."""
        with self.lock:
            self.map_known = False

    def trust_map(self, agent: Agent) -> None:
        """Answer with `agent` from now on, starting with the observation held while in doubt (a lockstep world
        waits for that answer)."""
        with self.lock:
            self.agent, self.map_known = agent, True
            held, self.held = self.held, None
            if held is not None and not self.closed:
                self.answer(held)

    def answer(self, payload: bytes) -> None:
        agent = self.agent
        try:
            obs = wire.decode(payload, wire.Observation)
        except wire.ProtocolError as exc:
            self.bad += 1
            log.warning("%s: dropped a bad observation (%s) [%d so far]", agent.robot_id, exc, self.bad)
            return
        if obs.final:
            self.ends.put(0)
            return
        if self.goes_back(obs.tick):
            rolled = self.roll_back(obs.tick - 1)
            if rolled is None:
                return
            agent = rolled
        command, status = agent.step(obs)
        directory = self.options.checkpoint_dir
        if directory is not None and self.checkpoint_every and obs.tick and obs.tick % self.checkpoint_every == 0:
            self.write_checkpoint(directory, agent, obs.tick)   # before the world has the answer
        self.last_tick = obs.tick
        self.cmd_pub.put(wire.encode(command))
        if status is not None:
            self.status_pub.put(wire.encode(status))
        if time.monotonic() - self.last_save > self.options.save_every_seconds:
            save(agent, self.options.save_qtable)
            self.last_save = time.monotonic()

    def write_checkpoint(self, directory: Path, agent: Agent, tick: int) -> None:
        try:
            checkpoints.write(directory, agent.robot_id, tick, agent_snapshot(agent))
        except OSError as exc:   # a full disk costs this checkpoint (the tick is not whole), not the answer
            self.checkpoint_failures += 1
            log.error("%s: checkpoint of tick %d not written: %s [%d so far]", agent.robot_id, tick, exc,
                      self.checkpoint_failures)

    def goes_back(self, tick: int) -> bool:
        """A world resumed from a checkpoint: the first observation of a --resume agent, or one that is not
        later than the last one answered."""
        if self.options.checkpoint_dir is None:
            return False
        return self.options.resume if self.last_tick is None else tick <= self.last_tick

    def roll_back(self, tick: int) -> Agent | None:
        """This robot as its checkpoint of `tick` left it, as a fresh agent; None (and the exit status 5 for a
        --resume agent) if there is no such file."""
        robot_id, directory = self.agent.robot_id, self.options.checkpoint_dir
        if directory is None:   # goes_back() is never true without one
            return self.agent
        try:
            snapshot = checkpoints.read(checkpoints.file_of(directory, robot_id, tick))
            agent = agent_for(self.options, self.agent.scenario)
            restore_agent(agent, snapshot)
        except (checkpoints.CheckpointError, AgentSnapshotError) as exc:
            if self.last_tick is None:
                log.error("%s: cannot resume at tick %d: %s", robot_id, tick, exc)
                self.ends.put(5)
                return None
            log.warning("%s: the world went back to tick %d but %s; carrying on", robot_id, tick, exc)
            return self.agent
        log.warning("%s: %s at tick %d", robot_id, "resumed" if self.last_tick is None else "rolled back", tick)
        self.agent = agent
        return agent

    def on_world_liveliness(self, sample) -> None:
        lost = sample.kind == zenoh.SampleKind.DELETE
        if lost and not self.options.exit_on_world_loss:
            self.doubt_map()   # here, not on the main thread: a new world's first observation may come next
        self.ends.put(WORLD_LOST if lost else WORLD_BACK)

    def close(self) -> None:
        """No more answers; the Q-table as the last one left it is saved."""
        with self.lock:
            self.closed = True
            save(self.agent, self.options.save_qtable)


class Rejoin:
    """What the agent does when a world appears after the loss of the last one: read its config and carry on (on
    the new map, if it is another scenario with the same tasks, keeping what was learnt).

    The loss is not always the world's: an agent that was stopped (SIGSTOP) and continued finds its own session's
    lease gone, sees the world's token go and come back within milliseconds, and Zenoh has by then re-declared the
    robot's token to the same world. So the token is never withdrawn here (withdrawing it made such a world remove
    and re-admit the robot at once); instead observations are held unanswered from the loss until the config is
    read, so that no world is answered on another's map.
    """

    def __init__(self, server: ObservationServer, session, keys: wire.Keys, options: AgentOptions,
                 scenario: dict):
        self.server, self.session, self.keys = server, session, keys
        self.options, self.scenario = options, scenario

    def back(self) -> int | None:
        """None when the robot rejoined; an exit status when it cannot."""
        agent = self.server.agent
        try:
            config = fetch_config(self.session, self.keys, self.options.wait_seconds)
        except TimeoutError as exc:
            log.error("%s: a world came back but %s; exiting", agent.robot_id, exc)
            return 3
        if config.scenario != self.scenario:
            scenario = from_dict(config.scenario)
            if actions_of(scenario) != agent.actions:
                log.error("%s: the new world's tasks differ from those this agent learnt; exiting", agent.robot_id)
                return 4
            agent = on_new_map(agent, scenario)
            self.scenario = config.scenario
            log.warning("%s: the new world runs another scenario; carrying on with its map", agent.robot_id)
        self.server.trust_map(agent)
        log.warning("%s: a world is back; rejoining", agent.robot_id)
        return None


def on_new_map(agent: Agent, scenario: Scenario) -> Agent:
    """The same robot in another scenario with the same tasks: its policy (Q-table, random state), motor random
    state and tally carry over; everything derived from the map is rebuilt."""
    moved = Agent(agent.robot_id, scenario, agent.policy, agent.rng)
    moved.tally = agent.tally
    return moved


def wait_for_the_end(server: ObservationServer, options: AgentOptions, stop: threading.Event,
                     rejoin: Rejoin) -> int:
    """The exit status: 0 after the final observation or a stop request, 3 on the world's loss if asked (or if
    a world comes back without answering), 4 if a world that comes back has other tasks."""
    robot_id = server.agent.robot_id
    lost = False
    while not stop.is_set():
        try:
            end = server.ends.get(timeout=0.25)
        except queue.Empty:
            continue
        if end == WORLD_BACK:
            if lost:
                status = rejoin.back()
                if status is not None:
                    return status
            lost = False
            continue
        if end != WORLD_LOST:
            return end
        if options.exit_on_world_loss:
            log.error("%s: the world went away; exiting as asked", robot_id)
            return 3
        log.warning("%s: the world went away; waiting for it to come back", robot_id)
        lost = True   # the liveliness callback has put the server in doubt already
    return 0


def ignore_stop_signals_while_exiting() -> None:
    """Once the run is over, SIGINT and SIGTERM are ignored: the process only exits, with the status it chose.

    Python's finalization puts the default action back for every signal that has a Python handler, and an agent's
    interpreter exit (Zenoh's threads, module teardown) takes some 0.1 to 0.2 s. A SIGINT then killed an agent that
    had already finished cleanly (exit status -2 instead of 0): a world stopped with Ctrl-C sends its final
    observation, the agent exits on it, and the SIGINT meant for the agent lands during that exit. Ignored signals
    are left ignored by the finalization. Only handlers a stop handler installed are replaced (the agent process's
    main thread), never Python's default one (KeyboardInterrupt), e.g. in a test that calls run() in-process.
    """
    if threading.current_thread() is not threading.main_thread():
        return
    for sig in (signal.SIGINT, signal.SIGTERM):
        handler = signal.getsignal(sig)
        if callable(handler) and handler is not signal.default_int_handler:
            signal.signal(sig, signal.SIG_IGN)
