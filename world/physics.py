"""pymunk physics of the arena: static walls and differential-drive robot bodies, each of its kind, that collide.

pymunk's Python attribute layer costs far more than its C core at this size (six bodies: a space step is well
under a microsecond of C), so the tick calls the Chipmunk functions that pymunk's own properties call, on the same
bodies, and reads every pose once per tick: the poses after a step are cached until the next step, add or remove.

A Physics started with a `Journal` keeps every input it is given (each step's velocities as driven, after its
bodies' caps: capping them again on replay changes nothing), so that a fresh one can replay them to the same state,
bit for bit (world/checkpoint.py). pymunk's own copy and pickle keep the bodies, shapes and the contacts'
cached impulses but build the collision tree afresh; the tree's shape decides the order in which contacts are found
and which shape of a pair comes first, so a restored Space steps differently once a body touches two things (in a
30-robot run, 175 of 999 single steps).
"""
from __future__ import annotations

import math
from array import array

import numpy as np
import pymunk

from world.protocol.scenario import Scenario

try:   # the C library behind pymunk's Body properties; the public API below is the fallback
    from pymunk._chipmunk_cffi import lib as _chipmunk
except ImportError:  # pragma: no cover - another pymunk layout
    _chipmunk = None

_STALL_FRACTION = 0.3     # moving less than this share of the commanded distance is a stall
_MIN_STALL_SPEED = 0.05   # m/s; below this command a robot is not trying to move


def _clamp(value: float, limit: float) -> float:
    """np.clip(value, -limit, limit) for one float, nan included."""
    return value if -limit <= value <= limit else min(max(value, -limit), limit)


def wall_segments(scenario: Scenario) -> list[tuple[float, float, float, float]]:
    w, h = scenario.arena.width, scenario.arena.height
    border = [(0.0, 0.0, w, 0.0), (w, 0.0, w, h), (w, h, 0.0, h), (0.0, h, 0.0, 0.0)]
    return border + [tuple(wall) for wall in scenario.arena.walls]   # type: ignore[misc]  # walls are 4-tuples


class Journal:
    """Every input of one Physics since it was made, in order: adds, removals and the velocities of each step.

    Steps with the same robots, dt and substeps are kept together as one float64 array (steps, robots, 2), packed
    every PACK_STEPS steps: 16 bytes a robot a tick instead of a Python tuple's hundred. Until then they are copied
    into a flat array.array, not kept as the tick's own lists: lists that outlive the tick made the garbage
    collector run 47 times as often (0.08 s of an 8 s trial), and an array holds no objects for it to scan. A step
    arrives as the flat list Physics.step builds anyway (v0, w0, v1, w1, ...): flattening the world's (v, w) tuples
    here cost 1.5-2 us a tick, 2.3% of a six-robot trial, and appending the flat list costs a tenth of that.
    """
    PACK_STEPS = 1024

    def __init__(self, entries: list | None = None):
        # ("add", robot_id, x, y, theta) | ("remove", robot_id) | ("steps", robot_ids, dt, substeps, array)
        self.entries: list = list(entries or [])
        self._run: tuple | None = None        # (robot_ids, dt, substeps) of the steps in _flat
        self._flat = array("d")               # their velocities, v and w of each robot of each step, not yet packed
        self._steps = 0

    def add(self, robot_id: str, x: float, y: float, theta: float) -> None:
        self.pack()
        self.entries.append(("add", robot_id, x, y, theta))

    def remove(self, robot_id: str) -> None:
        self.pack()
        self.entries.append(("remove", robot_id))

    def step(self, robot_ids: list[str], flat: list[float], dt: float, substeps: int) -> None:
        """One step's velocities, v and w of each robot of robot_ids in turn."""
        run = self._run
        if run is None or run[1] != dt or run[2] != substeps or run[0] != tuple(robot_ids):
            self.pack()
            self._run = (tuple(robot_ids), dt, substeps)
        self._flat.fromlist(flat)
        self._steps += 1
        if self._steps >= self.PACK_STEPS:
            self.pack()

    def pack(self) -> list:
        """Move the steps not yet packed into entries; the entries."""
        if self._steps:
            ids, dt, substeps = self._run   # type: ignore[misc]  # set with the first row
            velocities = np.frombuffer(self._flat, np.float64).reshape(self._steps, len(ids), 2).copy()
            velocities.flags.writeable = False   # packed steps never change: a snapshot's store keeps each once
            self.entries.append(("steps", ids, dt, substeps, velocities))
            self._flat, self._steps = array("d"), 0
        self._run = None
        return self.entries


class Physics:
    """Rigid bodies for every robot; commands are wheel-level (v, w) velocities held over one tick."""

    def __init__(self, scenario: Scenario):
        self.scenario = scenario
        self.space = pymunk.Space()
        self.space.iterations = 10
        self.bodies: dict[str, pymunk.Body] = {}
        self.limits: dict[str, tuple[float, float]] = {}   # each body's (max speed, max turn rate): its kind's
        for x1, y1, x2, y2 in wall_segments(scenario):
            wall = pymunk.Segment(self.space.static_body, (x1, y1), (x2, y2), 0.01)
            wall.friction = 0.0
            self.space.add(wall)
        self._fast = _chipmunk is not None and hasattr(self.space, "_space")
        self._cached_ids: list[str] | None = None   # the ids whose poses _cached_poses holds, in order
        self._cached_poses: np.ndarray = None   # type: ignore[assignment]  # read only once _cached_ids is set
        self._cached_rows: list[tuple[float, float, float]] = []   # the same poses as Python floats
        self._handles: list = []                      # their bodies' Chipmunk handles (fast path)
        self.journal: Journal | None = None           # every input from now on, when started

    def start_journal(self) -> Journal:
        """Keep every input from now on; only a Physics without bodies can be replayed from its journal."""
        if self.bodies:
            raise ValueError("a journal must start before the first body is added")
        self.journal = Journal()
        return self.journal

    def replay(self, journal: Journal) -> None:
        """Give a fresh Physics every input of `journal` again (and keep `journal` going): the same state."""
        if self.bodies or self.journal is not None:
            raise ValueError("only a fresh Physics replays a journal")
        for entry in journal.pack():
            if entry[0] == "add":
                self.add(*entry[1:])
            elif entry[0] == "remove":
                self.remove(entry[1])
            else:
                _, ids, dt, substeps, velocities = entry
                ids = list(ids)
                for rows in velocities.tolist():   # (v, w) lists, as Physics.step takes them
                    self.step(ids, rows, dt, substeps)
        self.journal = journal

    def motion(self, robot_id: str) -> tuple[float, float, float, float, float, float]:
        """x, y, angle, vx, vy and angular velocity of one body, as Python floats."""
        body = self.bodies[robot_id]
        return (*body.position, body.angle, *body.velocity, body.angular_velocity)

    def add(self, robot_id: str, x: float, y: float, theta: float) -> None:
        body_cfg = self.scenario.body(robot_id)
        # Infinite moment: contacts never spin a robot; only its own wheels turn it.
        body = pymunk.Body(body_cfg.mass, math.inf)
        body.position = (x, y)
        body.angle = theta
        shape = pymunk.Poly.create_box(body, (body_cfg.length, body_cfg.width))
        shape.friction = 0.0
        self.space.add(body, shape)
        if self.journal is not None:
            self.journal.add(robot_id, x, y, theta)
        self.bodies[robot_id] = body
        self.limits[robot_id] = (body_cfg.max_speed, body_cfg.max_turn_rate)
        self._cached_ids = None
        self._fast = self._fast and hasattr(body, "_body")

    def remove(self, robot_id: str) -> None:
        body = self.bodies.pop(robot_id)
        del self.limits[robot_id]
        self.space.remove(body, *body.shapes)
        if self.journal is not None:
            self.journal.remove(robot_id)
        self._cached_ids = None

    def poses(self, robot_ids: list[str]) -> np.ndarray:
        """(N, 3) x, y, heading in robot_ids order. Read-only: the same array serves until the next step."""
        if self._cached_ids is not None and self._cached_ids == robot_ids:
            return self._cached_poses
        bodies = [self.bodies[r] for r in robot_ids]
        self._cache(self._read(bodies))
        self._cached_ids = list(robot_ids)
        self._handles = [body._body for body in bodies] if self._fast else []
        return self._cached_poses

    def pose_rows(self, robot_ids: list[str]) -> list[tuple[float, float, float]]:
        """poses() as Python floats, an (x, y, heading) tuple per robot: no numpy call to read them."""
        self.poses(robot_ids)
        return self._cached_rows

    def _read(self, bodies: list[pymunk.Body]) -> list[float]:
        """x, y, heading of each body, one flat list."""
        if self._fast:
            get_position, get_angle = _chipmunk.cpBodyGetPosition, _chipmunk.cpBodyGetAngle
            values: list[float] = []
            for body in bodies:
                handle = body._body
                p = get_position(handle)
                values += (p.x, p.y, get_angle(handle))
            return values
        return [v for body in bodies for v in (*body.position, body.angle)]

    def _cache(self, values: list[float]) -> None:
        poses = np.fromiter(values, dtype=np.float64, count=len(values)).reshape(len(values) // 3, 3)
        poses.flags.writeable = False
        self._cached_poses = poses
        self._cached_rows = list(zip(values[0::3], values[1::3], values[2::3]))

    def is_free(self, x: float, y: float, clearance: float) -> bool:
        return all(math.hypot(b.position.x - x, b.position.y - y) >= clearance for b in self.bodies.values())

    def step(self, robot_ids: list[str], velocities, dt: float, substeps: int) -> list[bool]:
        """Drive each robot at its clamped (v, w) for dt (velocities: one (v, w) row per robot); returns a stall
        flag per robot.

        Plain Python floats for the handful of robots (numpy's per-call cost is larger than the arithmetic);
        the same operations, in the same order, as numpy's clip, cos, sin and products.
        """
        limits = [self.limits[r] for r in robot_ids]   # whatever a robot commands, its body caps it
        rows = velocities.tolist() if isinstance(velocities, np.ndarray) else velocities
        before = self.pose_rows(robot_ids)   # also makes _handles the bodies' Chipmunk handles in robot_ids order
        cos, sin = math.cos, math.sin
        sub_dt = dt / substeps
        space = self.space
        driven: list[float] = []   # v0, w0, v1, w1, ... after the caps: what the journal keeps
        drive = driven.append
        if self._fast:
            set_velocity, set_spin = _chipmunk.cpBodySetVelocity, _chipmunk.cpBodySetAngularVelocity
            # Wheel speeds are set once a tick; contacts act at every substep.
            handles = self._handles
            for handle, (v, w), (_, _, heading), (max_speed, max_turn) in zip(handles, rows, before, limits):
                v, w = float(v), float(w)
                if not -max_speed <= v <= max_speed:
                    v = _clamp(v, max_speed)
                if not -max_turn <= w <= max_turn:
                    w = _clamp(w, max_turn)
                drive(v)
                drive(w)
                set_velocity(handle, (v * cos(heading), v * sin(heading)))
                set_spin(handle, w)
            # Space.step's own bookkeeping is for bodies just added or removed and for callbacks (none here)
            if space._bodies_to_check or space._add_later or space._removed_shapes or space.threaded:
                for _ in range(substeps):
                    space.step(sub_dt)
            else:
                step, handle = _chipmunk.cpSpaceStep, space._space
                for _ in range(substeps):
                    step(handle, sub_dt)
            get_position, get_angle = _chipmunk.cpBodyGetPosition, _chipmunk.cpBodyGetAngle
            poses: list[float] = []
            for handle in handles:
                p, angle = get_position(handle), get_angle(handle)
                if angle > math.pi or angle < -math.pi:
                    # math.remainder leaves angles in [-pi, pi] as they are: only the others are written back
                    angle = math.remainder(angle, math.tau)
                    _chipmunk.cpBodySetAngle(handle, angle)
                poses += (p.x, p.y, angle)
        else:
            bodies = [self.bodies[r] for r in robot_ids]
            for body, (v, w), (_, _, heading), (max_speed, max_turn) in zip(bodies, rows, before, limits):
                v, w = _clamp(float(v), max_speed), _clamp(float(w), max_turn)
                drive(v)
                drive(w)
                body.velocity = (v * cos(heading), v * sin(heading))
                body.angular_velocity = w
            for _ in range(substeps):
                space.step(sub_dt)
            for body in bodies:
                body.angle = math.remainder(body.angle, math.tau)
            poses = [v for body in bodies for v in (*body.position, body.angle)]
        if self.journal is not None:
            self.journal.step(robot_ids, driven, dt, substeps)
        self._cache(poses)        # same robots, same order: _cached_ids and _handles stay
        after = self._cached_rows
        # numpy's hypot, not math.hypot: the two differ in the last bit for some inputs
        moved = np.hypot([a[0] - b[0] for a, b in zip(after, before)],
                         [a[1] - b[1] for a, b in zip(after, before)]).tolist()
        return [abs(v) > _MIN_STALL_SPEED and m < _STALL_FRACTION * abs(v) * dt for v, m in zip(driven[0::2], moved)]
