"""Distractions: a seeded Poisson schedule of robots leaving their work for a while and coming back as they were."""
from __future__ import annotations

import signal
import threading
import zlib
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from tools.errors import InputError
from world import protocol as wire

LEAVE, BACK = "leave", "back"
NS_PER_S = 1_000_000_000


@dataclass(frozen=True)
class Distraction:
    robot_id: str
    leave_s: float      # simulated seconds: the robot stops working
    back_s: float       # and comes back (may be after the end of the run)

    def to_json(self) -> dict:
        return {"robot": self.robot_id, "leave_s": self.leave_s, "back_s": self.back_s}


def check_rate(rate_per_hour: float, seconds: float) -> None:
    if not (rate_per_hour > 0 and seconds > 0):
        raise InputError(f"distractions need a positive rate and duration, got {rate_per_hour:g} per hour and "
                         f"{seconds:g} s")


def robot_schedule(robot_id: str, rate_per_hour: float, seconds: float, sim_seconds: float,
                   seed: int) -> list[Distraction]:
    """One robot's distractions: while it works, the next one starts after an exponential gap of mean
    1/rate (so the rate is per hour of work), and each lasts `seconds`.

    Each robot draws from its own stream (the seed, the word, its index), so that the schedule of one robot does
    not depend on which others are in the run."""
    check_rate(rate_per_hour, seconds)
    entropy = [int(seed) % (1 << 63), zlib.crc32(b"distraction"), wire.robot_index(robot_id)]
    rng = np.random.default_rng(np.random.SeedSequence(entropy))
    mean_gap = 3600.0 / rate_per_hour
    out, t = [], 0.0
    while True:
        t += float(rng.exponential(mean_gap))
        if t >= sim_seconds:
            return out
        out.append(Distraction(robot_id, t, t + seconds))
        t += seconds


def schedule(robot_ids, rate_per_hour: float, seconds: float, sim_seconds: float,
             seed: int) -> tuple[Distraction, ...]:
    """Every robot's distractions in order of leaving (then robot index)."""
    every = [d for rid in robot_ids for d in robot_schedule(rid, rate_per_hour, seconds, sim_seconds, seed)]
    return tuple(sorted(every, key=lambda d: (d.leave_s, wire.robot_index(d.robot_id))))


def steps(plan: tuple[Distraction, ...]) -> list[tuple[int, str, str]]:
    """The schedule as (simulated ns, LEAVE or BACK, robot) in time order; at one instant returns come first."""
    out = [(round(d.leave_s * NS_PER_S), LEAVE, d.robot_id) for d in plan]
    out += [(round(d.back_s * NS_PER_S), BACK, d.robot_id) for d in plan]
    return sorted(out, key=lambda s: (s[0], s[1] != BACK, wire.robot_index(s[2])))


class Timetable:
    """The schedule's steps that are due as simulated time passes, each handed out once."""

    def __init__(self, plan: tuple[Distraction, ...]):
        self._steps = steps(plan)
        self._next = 0
        self._held: list[tuple[int, str, str]] = []

    def due(self, stamp_ns: int) -> list[tuple[int, str, str]]:
        """The steps held back last time, then those that have come due since."""
        start = self._next
        while self._next < len(self._steps) and self._steps[self._next][0] <= stamp_ns:
            self._next += 1
        held, self._held = self._held, []
        return held + self._steps[start:self._next]

    def hold(self, step: tuple[int, str, str]) -> None:
        """Hand this step out again with the next due()."""
        self._held.append(step)

    def pending(self) -> list[tuple[int, str, str]]:
        return self._held + self._steps[self._next:]

    def snapshot(self) -> dict:
        """How far the timetable has got, for a run's snapshot; the steps themselves come from the plan."""
        return {"next": self._next, "held": list(self._held)}

    def restore(self, snapshot: dict) -> None:
        """Carry on from a snapshot of a timetable of the same plan."""
        self._next, self._held = snapshot["next"], [tuple(step) for step in snapshot["held"]]   # type: ignore[misc]


WORKING, STOPPING, AWAY, REJOINING = "working", "stopping", "away", "rejoining"


class ProcessDistractor:
    """Over Zenoh a distraction is SIGSTOP to the robot's process and SIGCONT when it is due back, on the world's
    simulated clock (the stamps of its state messages). The world's liveliness lease removes the stopped robot;
    continued, its Zenoh session reconnects and the world admits it again, with the memory it had.

    Each robot goes working -> stopping -> away -> rejoining -> working, the world's removal and join events
    moving it on. A step that comes due before the world has caught up (a leave while the robot is still rejoining,
    a return before the lease has removed it) waits for that event, so that the world removes and admits the
    robots in the schedule's order, a little late, and never misses a short absence."""

    def __init__(self, plan: tuple[Distraction, ...], send: Callable[[str, int], None]):
        self.timetable = Timetable(plan)
        self.send = send                  # (robot id, signal): e.g. ProcessGroup.signal
        self.phase: dict[str, str] = {}   # robot -> WORKING (if absent) ... REJOINING
        self.waiting: dict[str, list[str]] = {}   # robot -> steps due but not yet taken, in order
        self.done: list[tuple[str, str]] = []     # (step, robot) as taken
        self.lock = threading.Lock()
        self.closed = False

    def on_state(self, sample) -> None:
        try:
            _, stamp_ns = wire.peek(sample.payload.to_bytes())
        except wire.ProtocolError:
            return   # not ours to count: the world counts what it is sent
        if stamp_ns is not None:
            self.advance(stamp_ns)

    def on_event(self, sample) -> None:
        try:
            kind, _ = wire.peek(sample.payload.to_bytes())
            if kind in (wire.RemovalEvent, wire.JoinEvent):
                event = wire.decode(sample.payload.to_bytes(), kind)
                self.world_saw(event.robot_id, kind is wire.RemovalEvent)
        except wire.ProtocolError:
            return

    def advance(self, stamp_ns: int) -> None:
        with self.lock:
            for _, step, robot_id in self.timetable.due(stamp_ns):
                self.waiting.setdefault(robot_id, []).append(step)
                self._take(robot_id)

    def world_saw(self, robot_id: str, removed: bool) -> None:
        """The world removed (or admitted) the robot: a stopped one is away, a continued one back at work."""
        with self.lock:
            phase = self.phase.get(robot_id, WORKING)
            if removed and phase == STOPPING:
                self.phase[robot_id] = AWAY
            elif not removed and phase == REJOINING:
                self.phase[robot_id] = WORKING
            self._take(robot_id)

    def _take(self, robot_id: str) -> None:
        queue = self.waiting.get(robot_id, [])
        while queue and not self.closed:
            phase = self.phase.get(robot_id, WORKING)
            if queue[0] == LEAVE and phase == WORKING:
                self.send(robot_id, signal.SIGSTOP)
                self.phase[robot_id] = STOPPING
            elif queue[0] == BACK and phase == AWAY:
                self.send(robot_id, signal.SIGCONT)
                self.phase[robot_id] = REJOINING
            else:
                return
            self.done.append((queue.pop(0), robot_id))

    def release(self, then: int | None = None) -> list[str]:
        """No more steps; every robot still stopped is continued (and sent `then`, e.g. SIGTERM: a run that is
        over has no world for it to rejoin). Returns those robots."""
        with self.lock:
            self.closed = True
            robots = sorted((r for r, p in self.phase.items() if p in (STOPPING, AWAY)), key=wire.robot_index)
            for robot_id in robots:
                self.send(robot_id, signal.SIGCONT)
                if then is not None:
                    self.send(robot_id, then)
                self.phase[robot_id] = REJOINING
            return robots
