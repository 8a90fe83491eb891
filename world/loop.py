"""The world's run loop without I/O: joins, leaves, commands and value changes in; keyed messages out.

The Zenoh node and the in-process runner both drive this object, so both see the same messages in the same order.
Encoding is theirs: the Zenoh node encodes everything it puts; the in-process runner only what it records.
"""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field, fields

from world import protocol as wire
from world.sim import World

log = logging.getLogger("vchain.world")

WAITING, RUNNING, FINISHED = "waiting", "running", "finished"


EVENT_KINDS = ("join", "removal", "arrival", "run", "values")   # what the loop publishes under keys.event(kind)


@dataclass
class RejectCounts:
    """Messages the world dropped, by reason; never fatal."""
    undecodable: int = 0
    wrong_robot: int = 0
    unknown_robot: int = 0
    stale: int = 0
    bad_values: int = 0
    _last_log: float = field(default=0.0, repr=False)

    @property
    def total(self) -> int:
        return sum(self.by_reason().values())

    def by_reason(self) -> dict[str, int]:
        return {reason: getattr(self, reason) for reason in REJECT_REASONS}

    def count(self, reason: str, detail: str) -> None:
        setattr(self, reason, getattr(self, reason) + 1)
        now = time.monotonic()
        if now - self._last_log > 1.0:   # rate-limited: a flood must not flood the log
            self._last_log = now
            log.warning("dropped message (%s): %s [%d dropped so far]", reason, detail, self.total)


REJECT_REASONS = tuple(f.name for f in fields(RejectCounts) if not f.name.startswith("_"))

Outbox = list[tuple[str, object]]   # (key, protocol message)


def _decode_command(payload: bytes) -> wire.Command:
    return wire.decode(payload, wire.Command)


class LockstepLoop:
    """Tick k goes out to every live robot; the world steps once each has answered tick k or left."""

    def __init__(self, world: World, keys: wire.Keys, end_tick: int, expected_robots: int = 1,
                 lockstep: bool = True):
        self.world = world
        self.keys = keys
        self.end_tick = end_tick
        self.expected_robots = max(1, expected_robots)
        self.lockstep = lockstep
        self.phase = WAITING
        self.rejects = RejectCounts()
        self.commands: dict[str, wire.Command] = {}
        self.awaiting: set[str] = set()
        self.published: dict[str, int] = {}
        self._pending_joins: list[str] = []
        self._pending_values: tuple[float, ...] | None = None
        clock = world.scenario.clock
        self._state_every = max(1, round(clock.state_period / clock.dt))
        self.need_recorder = False
        self.recorder_present = False
        self._obs_keys: dict[str, str] = {}     # robot id -> its observation key, built once
        self.holding = False                    # restored from a checkpoint: wait for its robots (hold_for_robots)
        self.rejoining: set[str] = set()        # those robots whose agents have not shown up yet

    # ------------------------------------------------------------ inputs
    def on_join(self, robot_id: str) -> None:
        """Bodies enter at the start or at a tick boundary, in id order, whatever order the tokens came in."""
        self.rejoining.discard(robot_id)
        if robot_id in self.world.targets or robot_id in self._pending_joins or self.phase == FINISHED:
            return
        self._pending_joins.append(robot_id)

    def _admit_joins(self) -> Outbox:
        joins = sorted(self._pending_joins, key=wire.robot_index)
        self._pending_joins = []
        return self._emit([(self.keys.event("join"), self.world.add_robot(rid)) for rid in joins])

    def on_leave(self, robot_id: str, reason: str = "liveliness lost") -> Outbox:
        if self.phase == FINISHED:   # agents leave on the final observation: the run is already over
            return []
        if robot_id in self._pending_joins:
            self._pending_joins.remove(robot_id)
        if robot_id not in self.world.targets:
            return []
        self.awaiting.discard(robot_id)
        self.commands.pop(robot_id, None)
        return self._emit([(self.keys.event("removal"), self.world.remove_robot(robot_id, reason))])

    def on_command(self, key_robot: str | None, payload: bytes) -> None:
        """A command as it came over the wire: decoded and checked, or counted as undecodable."""
        self._take(key_robot, _decode_command, payload)

    def on_local_command(self, robot_id: str, command: wire.Command) -> None:
        """A command object from an in-process agent: checked as its bytes would be over the wire."""
        self._take(robot_id, wire.as_received, command)

    def _take(self, key_robot: str | None, received, value) -> None:
        if self.phase == FINISHED:   # answers to the final observation, or late ones: the run is over
            return
        try:
            command = received(value)
        except wire.ProtocolError as exc:
            self.rejects.count("undecodable", str(exc))
            return
        if key_robot != command.robot_id:
            self.rejects.count("wrong_robot", f"{command.robot_id} on the key of {key_robot}")
        elif command.robot_id not in self.world.targets:
            self.rejects.count("unknown_robot", command.robot_id)
        elif self.lockstep and (command.tick != self.world.tick or command.robot_id not in self.awaiting):
            self.rejects.count("stale", f"{command.robot_id} tick {command.tick} at tick {self.world.tick}")
        else:
            self.commands[command.robot_id] = command
            self.awaiting.discard(command.robot_id)

    def on_set_values(self, values: tuple[float, ...]) -> str:
        """Queue a change of circuit values for the next tick boundary; returns an error text or ''."""
        if len(values) != len(self.world.values):
            self.rejects.count("bad_values", f"{len(values)} values for {len(self.world.values)} circuits")
            return f"need {len(self.world.values)} circuit values, got {len(values)}"
        self._pending_values = tuple(float(v) for v in values)
        return ""

    # ------------------------------------------------------------ stepping
    def can_start(self) -> bool:
        enough = len(self._pending_joins) >= self.expected_robots
        return self.phase == WAITING and enough and (self.recorder_present or not self.need_recorder)

    def start(self) -> Outbox:
        self.phase = RUNNING
        joins = self._admit_joins()
        begin = wire.RunEvent(self.world.stamp_ns, "start", tuple(self.world.robot_ids), self.world.seed)
        values = wire.ValuesEvent(self.world.stamp_ns, self.world.values)
        return joins + self._emit([(self.keys.event("run"), begin), (self.keys.event("values"), values)]) \
            + self._observe()

    def hold_for_robots(self) -> None:
        """A loop restored from a checkpoint goes on only once the agents of its robots (and the recorder, if it
        needs one) are there again: their bodies are in the arena, but no process may be listening yet."""
        self.holding = True
        self.rejoining = set(self.world.robot_ids)
        self.recorder_present = False

    def can_go_on(self) -> bool:
        return self.holding and not self.rejoining and (self.recorder_present or not self.need_recorder)

    def go_on(self) -> Outbox:
        self.holding = False
        return []

    def ready(self) -> bool:
        # With every robot gone, time stands still until one joins.
        return (self.phase == RUNNING and not self.awaiting and not self.holding
                and bool(self.world.robot_ids or self._pending_joins))

    def advance(self) -> Outbox:
        """Step the world with the commands gathered for this tick and send out the next tick."""
        events: Outbox = [(self.keys.event("arrival"), e) for e in self.world.step(self.commands)]
        if not self.lockstep:
            self.commands = {rid: c for rid, c in self.commands.items() if rid in self.world.targets}
        else:
            self.commands = {}
        out = self._emit(events)
        if self._pending_values is not None:
            out += self._emit([(self.keys.event("values"), self.world.set_values(self._pending_values))])
            self._pending_values = None
        if self._pending_joins:
            out += self._admit_joins()
        if self.world.tick % self._state_every == 0:
            out += self._emit([(self.keys.state, self.world.state())])
        return out + self._observe()

    def _observe(self) -> Outbox:
        final = self.world.tick >= self.end_tick
        observations = self.world.observe(final=final)
        keys = self._obs_keys
        for rid in observations:
            if rid not in keys:
                keys[rid] = self.keys.obs(rid)
        out = self._emit([(keys[rid], obs) for rid, obs in observations.items()])
        self.awaiting = set() if final else set(observations)
        if final:
            self.phase = FINISHED
            finish = wire.RunEvent(self.world.stamp_ns, "finish", tuple(self.world.robot_ids), self.world.seed)
            out += self._emit([(self.keys.state, self.world.state()), (self.keys.event("run"), finish)])
        return out

    def finish_early(self) -> Outbox:
        """Stop at the current tick (operator interrupt): tell the agents and close the run."""
        if self.phase == FINISHED:
            return []
        self.end_tick = self.world.tick
        if self.phase == WAITING:
            self.phase = RUNNING
        return self._observe()

    def progress(self, wall_seconds: float) -> tuple[str, wire.Progress]:
        msg = wire.Progress(self.world.tick, self.world.stamp_ns, self.end_tick * self.world.dt_ns,
                            len(self.world.robot_ids), self.phase, wall_seconds)
        return self.keys.progress, msg

    def _emit(self, messages: Outbox) -> Outbox:
        published = self.published
        for key, _ in messages:
            published[key] = published.get(key, 0) + 1
        return messages
