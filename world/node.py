"""The world as an OS process: a Zenoh router that steps the simulation and talks to each robot on its own keys."""
from __future__ import annotations

import logging
import queue
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import zenoh

from tools.session import open_session, session_config
from world import protocol as wire
from world.loop import FINISHED, RUNNING, LockstepLoop
from world.protocol.scenario import Scenario
from world.sim import World

log = logging.getLogger("vchain.world")

LOCKSTEP, REALTIME = "lockstep", "realtime"
_PROGRESS_EVERY = 0.5   # wall seconds


@dataclass
class WorldOptions:
    scenario: Scenario
    seed: int = 0
    namespace: str = wire.DEFAULT_NAMESPACE
    listen: tuple[str, ...] = ("tcp/127.0.0.1:7447",)
    connect: tuple[str, ...] = ()
    clock: str = LOCKSTEP
    speed: float = 1.0
    sim_seconds: float = 3600.0
    robots: int = 1                 # wait for this many before simulated time starts
    wait_recorder: bool = False
    zenoh_config: Path | None = None   # --zenoh-config: the base of the router's Zenoh config


class Inbox:
    """Everything Zenoh hands the world, as (loop method, arguments) in arrival order.

    Callbacks run on Zenoh's threads, so they only enqueue; the world's own thread applies them.
    """

    def __init__(self, loop: LockstepLoop, keys: wire.Keys, circuits: int):
        self.loop = loop
        self.keys = keys
        self.circuits = circuits
        self.events: queue.SimpleQueue = queue.SimpleQueue()

    def on_command(self, sample) -> None:
        self.events.put((self.loop.on_command, (self.keys.robot_of(str(sample.key_expr)), sample.payload.to_bytes())))

    def on_robot_liveliness(self, sample) -> None:
        robot_id = self.keys.robot_of(str(sample.key_expr))
        if robot_id is not None:
            handler = self.loop.on_join if sample.kind == zenoh.SampleKind.PUT else self._leave
            self.events.put((handler, (robot_id,)))

    def _leave(self, robot_id: str):
        log.info("robot %s left at tick %d", robot_id, self.loop.world.tick)
        return self.loop.on_leave(robot_id)

    def on_recorder_liveliness(self, sample) -> None:
        self.events.put((self._recorder, (sample.kind == zenoh.SampleKind.PUT,)))

    def _recorder(self, present: bool) -> None:
        self.loop.recorder_present = present

    def on_set_values(self, query) -> None:
        payload = query.payload.to_bytes() if query.payload is not None else b""
        try:
            request = wire.decode(payload, wire.SetValues)
            if len(request.values) != self.circuits:
                raise wire.ProtocolError(f"need {self.circuits} circuit values, got {len(request.values)}")
        except wire.ProtocolError as exc:
            self.events.put((self.loop.rejects.count, ("bad_values", str(exc))))
            reply = wire.ValuesReply(False, (), str(exc))
        else:
            self.events.put((self.loop.on_set_values, (request.values,)))
            reply = wire.ValuesReply(True, request.values, "")
        query.reply(self.keys.set_values, wire.encode(reply))


class Publishers:
    """One declared publisher per key, made on first use; BLOCK so nothing in lockstep is ever dropped."""

    def __init__(self, session):
        self.session = session
        self.by_key: dict[str, zenoh.Publisher] = {}

    def send(self, messages: list[tuple[str, bytes]]) -> None:
        for key, payload in messages:
            publisher = self.by_key.get(key)
            if publisher is None:
                publisher = self.session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
                self.by_key[key] = publisher
            publisher.put(payload)


def run(options: WorldOptions, stop: threading.Event, on_ready=None) -> LockstepLoop:
    keys = wire.Keys(options.namespace)
    world = World(options.scenario, options.seed)
    end_tick = max(1, round(options.sim_seconds / options.scenario.clock.dt))
    loop = LockstepLoop(world, keys, end_tick, options.robots, lockstep=options.clock == LOCKSTEP)
    loop.need_recorder = options.wait_recorder
    inbox = Inbox(loop, keys, options.scenario.circuits)
    config = session_config("router", listen=list(options.listen), connect=list(options.connect),
                            config_file=options.zenoh_config)
    with open_session(config) as session:
        session.declare_subscriber(keys.all_cmds, inbox.on_command)
        session.liveliness().declare_subscriber(keys.alive_robots, inbox.on_robot_liveliness, history=True)
        session.liveliness().declare_subscriber(keys.alive_recorder, inbox.on_recorder_liveliness, history=True)
        config_reply = wire.encode(wire.WorldConfig(options.scenario.to_dict(), options.scenario.referee.circuit_values))
        session.declare_queryable(keys.config, lambda q: q.reply(keys.config, config_reply))
        session.declare_queryable(keys.set_values, inbox.on_set_values)
        publishers = Publishers(session)
        token = session.liveliness().declare_token(keys.alive_world)
        if on_ready:
            on_ready()
        started = time.monotonic()
        try:
            _serve(loop, inbox, publishers, options, stop, started)
        finally:
            publishers.send(loop.finish_early())
            publishers.send([loop.progress(time.monotonic() - started)])
            token.undeclare()
    return loop


def _serve(loop: LockstepLoop, inbox: Inbox, publishers: Publishers, options: WorldOptions,
           stop: threading.Event, started: float) -> None:
    next_progress = 0.0
    tick_period = options.scenario.clock.dt / options.speed
    next_tick = 0.0
    while not stop.is_set() and loop.phase != FINISHED:
        now = time.monotonic()
        timeout = 0.1 if options.clock == LOCKSTEP or loop.phase != RUNNING else max(0.0, next_tick - now)
        _drain(inbox, publishers, timeout)
        if loop.can_start():
            publishers.send(loop.start())
            next_tick = time.monotonic() + tick_period
        elif loop.phase == RUNNING:
            if options.clock == LOCKSTEP:
                while loop.ready():
                    publishers.send(loop.advance())
                    _drain(inbox, publishers, 0.0)
            elif time.monotonic() >= next_tick:
                publishers.send(loop.advance())
                next_tick += tick_period
        if time.monotonic() >= next_progress:
            publishers.send([loop.progress(time.monotonic() - started)])
            next_progress = time.monotonic() + _PROGRESS_EVERY


def _drain(inbox: Inbox, publishers: Publishers, timeout: float) -> None:
    """Apply every queued event, waiting up to timeout for the first; publish what they produce."""
    events = inbox.events
    try:
        handler, args = events.get(timeout=timeout) if timeout > 0 else events.get_nowait()
    except queue.Empty:
        return
    while True:
        outbox = handler(*args)
        if outbox:
            publishers.send(outbox)
        try:
            handler, args = events.get_nowait()
        except queue.Empty:
            return
