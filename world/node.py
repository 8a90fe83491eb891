"""The world as an OS process: a Zenoh router that steps the simulation and talks to each robot on its own keys."""
from __future__ import annotations

import logging
import queue
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import zenoh

from world import protocol as wire
from world.checkpoint import loop_snapshot, restore_loop
from world.loop import EVENT_KINDS, FINISHED, RUNNING, LockstepLoop
from world.protocol import checkpoints
from world.protocol.scenario import Scenario
from world.protocol.session import open_session, session_config
from world.sim import World

log = logging.getLogger("vchain.world")

LOCKSTEP, REALTIME = "lockstep", "realtime"
_PROGRESS_EVERY = 0.5   # wall seconds
_HOLD_LOG_EVERY = 5.0   # wall seconds between the names of the robots a resumed world waits for
WORLD_CHECKPOINT_VERSION = 1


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
    checkpoint_every_s: float = 0.0    # lockstep only; 0: no checkpoints
    checkpoint_dir: Path | None = None
    resume: dict | None = None         # a world checkpoint (world/protocol/checkpoints.py) to go on from


class Checkpointer:
    """The world's side of a run's checkpoints: at every checkpoint tick, once each robot has answered it, the
    loop's snapshot into the checkpoint directory (beside the agents' own files of the same tick)."""

    def __init__(self, directory: Path, every_ticks: int, after_tick: int = 0):
        self.directory, self.every, self.last = Path(directory), max(1, every_ticks), after_tick
        self.failed = 0
        self.store = checkpoints.store_of(self.directory, checkpoints.WORLD)   # the journal, once

    def take_if_due(self, loop: LockstepLoop) -> None:
        tick = loop.world.tick
        if tick % self.every or tick <= self.last:
            return
        self.last = tick
        try:
            checkpoints.write(self.directory, checkpoints.WORLD, tick, world_checkpoint(loop), self.store)
        except OSError as exc:   # a full disk costs this checkpoint, not the run
            self.failed += 1
            log.error("checkpoint of tick %d not written: %s [%d so far]", tick, exc, self.failed)


def world_checkpoint(loop: LockstepLoop) -> dict:
    return {"version": WORLD_CHECKPOINT_VERSION, "tick": loop.world.tick, "stamp_ns": loop.world.stamp_ns,
            "robots": list(loop.world.robot_ids),
            "seed": loop.world.seed, "namespace": loop.keys.ns, "loop": loop_snapshot(loop)}


def world_loop(options: WorldOptions) -> LockstepLoop:
    """A fresh loop, or with options.resume the checkpoint's, held until its robots' agents are back."""
    if options.resume is not None:
        loop = restore_loop(options.scenario, options.resume["loop"])
        loop.need_recorder = options.wait_recorder
        loop.hold_for_robots()
        log.info("resuming at tick %d with %s", loop.world.tick, ", ".join(loop.world.robot_ids) or "no robots")
        return loop
    world = World(options.scenario, options.seed)
    if options.checkpoint_every_s > 0:   # a snapshot needs every input of the physics from the start
        world.physics.start_journal()
    end_tick = max(1, round(options.sim_seconds / options.scenario.clock.dt))
    loop = LockstepLoop(world, keys_of(options), end_tick, options.robots, lockstep=options.clock == LOCKSTEP)
    loop.need_recorder = options.wait_recorder
    return loop


def keys_of(options: WorldOptions) -> wire.Keys:
    return wire.Keys(options.namespace)


class Inbox:
    """Everything Zenoh hands the world, applied to the loop under one lock, in arrival order.

    In lockstep, commands are applied in Zenoh's callback, and the callback that brings the last command of a
    tick also steps the world and publishes the next tick: no hand-over to a thread of ours on the lockstep's
    critical path (zenoh-python itself runs callbacks on a Python thread it feeds from its network thread;
    running them on the network thread was slower, docs/performance.md). Everything else (joins, leaves, value
    changes, the recorder) is queued for the world's own thread. The lock also keeps what is published in the order
    the loop emitted it.
    """

    def __init__(self, loop: LockstepLoop, keys: wire.Keys, circuits: int, publishers: "Publishers"):
        self.loop = loop
        self.keys = keys
        self.circuits = circuits
        self.publishers = publishers
        self.events: queue.SimpleQueue = queue.SimpleQueue()
        self.lock = threading.Lock()
        self.checkpointer: Checkpointer | None = None

    def on_command(self, sample) -> None:
        robot_id, payload = self.keys.robot_of(str(sample.key_expr)), sample.payload.to_bytes()
        loop = self.loop
        with self.lock:
            loop.on_command(robot_id, payload)
            if loop.lockstep:
                outbox = advance_while_ready(loop, self.checkpointer)
                if outbox:
                    self.publishers.send(outbox)

    def on_robot_liveliness(self, sample) -> None:
        robot_id = self.keys.robot_of(str(sample.key_expr))
        if robot_id is not None:
            handler = self._join if sample.kind == zenoh.SampleKind.PUT else self._leave
            self.events.put((handler, (robot_id,)))

    def _join(self, robot_id: str) -> None:
        self.publishers.prepare([self.keys.obs(robot_id)])
        self.loop.on_join(robot_id)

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

    def publish(self, produce, *args) -> None:
        """Run one loop input or step on the world's own thread, under the lock, and publish what it emits."""
        with self.lock:
            outbox = produce(*args)
            if outbox:
                self.publishers.send(outbox)


class Publishers:
    """One declared publisher per key; BLOCK so nothing in lockstep is ever dropped.

    Keys are declared ahead, on the world's own thread (the run's keys at the start, a robot's observation key
    when its join comes in), so that a Zenoh callback that steps the world only ever puts.
    """

    def __init__(self, session, keys: wire.Keys):
        self.session = session
        self.by_key: dict[str, zenoh.Publisher] = {}
        self.prepare([keys.state, keys.progress] + [keys.event(kind) for kind in EVENT_KINDS])

    def prepare(self, keys: list[str]) -> None:
        block = zenoh.CongestionControl.BLOCK
        for key in keys:
            if key not in self.by_key:
                self.by_key[key] = self.session.declare_publisher(key, congestion_control=block)

    def send(self, messages: list[tuple[str, object]]) -> None:
        encode = wire.encode
        for key, msg in messages:
            publisher = self.by_key.get(key)
            if publisher is None:   # a key no one foresaw: declared here, wherever that is
                self.prepare([key])
                publisher = self.by_key[key]
            publisher.put(encode(msg))


def run(options: WorldOptions, stop: threading.Event, on_ready=None) -> LockstepLoop:
    keys = keys_of(options)
    loop = world_loop(options)
    config = session_config("router", listen=list(options.listen), connect=list(options.connect),
                            config_file=options.zenoh_config)
    with open_session(config) as session:
        inbox = Inbox(loop, keys, options.scenario.circuits, Publishers(session, keys))
        if options.checkpoint_every_s > 0 and options.checkpoint_dir is not None:
            every = checkpoints.every_ticks(options.checkpoint_every_s, options.scenario.clock.dt)
            inbox.checkpointer = Checkpointer(options.checkpoint_dir, every, after_tick=loop.world.tick)
        session.declare_subscriber(keys.all_cmds, inbox.on_command)
        session.liveliness().declare_subscriber(keys.alive_robots, inbox.on_robot_liveliness, history=True)
        session.liveliness().declare_subscriber(keys.alive_recorder, inbox.on_recorder_liveliness, history=True)
        config_reply = wire.encode(wire.WorldConfig(options.scenario.to_dict(),
                                                    options.scenario.referee.circuit_values))
        session.declare_queryable(keys.config, lambda q: q.reply(keys.config, config_reply))
        session.declare_queryable(keys.set_values, inbox.on_set_values)
        token = session.liveliness().declare_token(keys.alive_world)
        if on_ready:
            on_ready()
        started = time.monotonic()
        try:
            _serve(loop, inbox, options, stop, started)
        finally:
            inbox.publish(loop.finish_early)
            inbox.publish(lambda: [loop.progress(time.monotonic() - started)])
            token.undeclare()
    return loop


def _serve(loop: LockstepLoop, inbox: Inbox, options: WorldOptions, stop: threading.Event, started: float) -> None:
    next_progress = 0.0
    next_hold_log = time.monotonic() + _HOLD_LOG_EVERY
    tick_period = options.scenario.clock.dt / options.speed
    next_tick = 0.0
    while not stop.is_set() and loop.phase != FINISHED:
        now = time.monotonic()
        timeout = 0.1 if options.clock == LOCKSTEP or loop.phase != RUNNING else max(0.0, next_tick - now)
        _drain(inbox, timeout)
        with inbox.lock:
            can_start = loop.can_start()
        if can_start:
            inbox.publish(loop.start)
            next_tick = time.monotonic() + tick_period
        elif loop.phase == RUNNING:
            if loop.can_go_on():   # resumed, and every robot's agent (and the recorder) is back
                inbox.publish(loop.go_on)
            elif loop.holding and time.monotonic() >= next_hold_log:
                log.warning("resumed at tick %d: waiting for %s", loop.world.tick,
                            ", ".join(sorted(loop.rejoining)) or "the recorder")
                next_hold_log = time.monotonic() + _HOLD_LOG_EVERY
            if options.clock == LOCKSTEP:
                inbox.publish(advance_while_ready, loop, inbox.checkpointer)   # after a leave or a join
            elif time.monotonic() >= next_tick:
                inbox.publish(loop.advance)
                next_tick += tick_period
        if time.monotonic() >= next_progress:
            inbox.publish(lambda: [loop.progress(time.monotonic() - started)])
            next_progress = time.monotonic() + _PROGRESS_EVERY


def advance_while_ready(loop: LockstepLoop, checkpointer: Checkpointer | None = None) -> list:
    """Every tick the loop can step now (in lockstep: once each robot has answered), as one outbox; a checkpoint
    of each tick due, before the world steps past it."""
    outbox = []
    while loop.ready():
        if checkpointer is not None:
            checkpointer.take_if_due(loop)
        outbox += loop.advance()
    return outbox


def _drain(inbox: Inbox, timeout: float) -> None:
    """Apply every queued event, waiting up to timeout for the first; publish what they produce."""
    events = inbox.events
    try:
        handler, args = events.get(timeout=timeout) if timeout > 0 else events.get_nowait()
    except queue.Empty:
        return
    while True:
        inbox.publish(handler, *args)
        try:
            handler, args = events.get_nowait()
        except queue.Empty:
            return
