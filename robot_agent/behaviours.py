"""Low-level behaviours that make up each high-level approach: escape, obstacle avoidance, visible-target and
target-location approach. Pure functions of the robot's own observation and a little motor state."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

ESCAPE, AVOID, DETOUR = "escape", "avoid", "detour"
VISIBLE_TARGET, TARGET_LOCATION = "visible-target", "target-location"

_SIDE_HALF_ANGLE = math.radians(90.0)    # what counts when choosing the freer side
_STALL_TICKS_BEFORE_ESCAPE = 5
_AVOID_TICKS_BEFORE_ESCAPE = 40          # a robot that cannot get clear for this long backs off instead
_ESCAPE_TICKS = 12
_DETOUR_TICKS = 8                        # after avoiding, hold the new heading this long so robots get past
_NO_PROGRESS_TICKS = 100                 # no 0.3 m closer to the target in this long: a deadlock, escape
_PROGRESS_STEP = 0.3                     # m
_TARGET_WALL_MARGIN = 0.25               # m in front of a visible target that still counts as an obstacle
_ESCAPE_SPEED = -0.15                    # m/s, backing off
_CREEP_DISTANCE = 0.35                   # m; closer than this ahead, turn on the spot


@dataclass(frozen=True)
class DriveLimits:
    max_speed: float
    max_turn_rate: float
    avoid_distance: float     # m from the laser; below this, avoidance takes over


@dataclass
class MotorState:
    stalled_ticks: int = 0
    avoid_ticks: int = 0
    avoid_turn: float = 0.0       # committed turn direction while avoiding; 0 when not avoiding
    escape_ticks: int = 0
    escape_turn: float = 1.0
    detour_ticks: int = 0
    goal: tuple = ()
    best_distance: float = math.inf
    ticks_without_progress: int = 0


class Laser:
    """Beam geometry of the robot's own laser, computed once."""

    def __init__(self, beams: int, fov_deg: float, front_half_angle_deg: float = 30.0):
        half = math.radians(fov_deg) / 2
        self.angles = np.linspace(-half, half, beams)
        self.front = np.flatnonzero(np.abs(self.angles) <= math.radians(front_half_angle_deg) + 1e-9)
        side = np.abs(self.angles) <= _SIDE_HALF_ANGLE
        self.right = np.flatnonzero(side & (self.angles < 0))
        self.left = np.flatnonzero(side & (self.angles > 0))
        # each of these is one run of indices: a slice reads the same beams, cheaper than fancy indexing
        self._front, self._right, self._left = (self._run(self.front), self._run(self.right), self._run(self.left))
        self._last_scan: np.ndarray | None = None     # the read-only scan whose clearance is _last_clearance
        self._last_clearance = math.inf

    @staticmethod
    def _run(indices: np.ndarray):
        if len(indices) and indices[-1] - indices[0] + 1 == len(indices):
            return slice(int(indices[0]), int(indices[-1]) + 1)
        return indices

    def side_means(self, laser_ranges: np.ndarray) -> tuple[float, float]:
        """Mean range on the right and on the left."""
        return float(laser_ranges[self._right].mean()), float(laser_ranges[self._left].mean())

    def front_clearance(self, laser_ranges: np.ndarray) -> float:
        # A controller asks twice per observation; a decoded scan is read-only, so its answer can be kept.
        if laser_ranges is self._last_scan:
            return self._last_clearance
        scan = memoryview(laser_ranges)   # type: ignore[arg-type]  # numpy's stubs do not declare the buffer protocol
        # min() over the buffer gives np.minimum.reduce's float without a ufunc call: in an agent process, whose
        # caches the other processes keep emptying, one such call costs microseconds (docs/performance.md)
        clearance: float
        if self._front.__class__ is slice:
            clearance = min(scan[self._front])
        else:
            clearance = float(np.minimum.reduce(laser_ranges[self._front]))
        if scan.readonly:
            self._last_scan, self._last_clearance = laser_ranges, clearance
        return clearance


def _wrap(angle: float) -> float:
    return math.remainder(angle, math.tau)


def _steer(heading_error: float, limits: DriveLimits) -> tuple[float, float]:
    angular = max(-limits.max_turn_rate, min(limits.max_turn_rate, 2.0 * heading_error))
    linear = limits.max_speed * max(0.0, math.cos(heading_error)) ** 2
    return linear, angular


def track_progress(state: MotorState, goal: tuple, distance: float) -> None:
    """Watch for deadlocks: robots that avoid each other forever without getting closer to where they go."""
    if goal != state.goal:
        state.goal, state.best_distance, state.ticks_without_progress = goal, distance, 0
    elif distance < state.best_distance - _PROGRESS_STEP:
        state.best_distance, state.ticks_without_progress = distance, 0
    else:
        state.ticks_without_progress += 1


def escape(state: MotorState, stalled: bool, limits: DriveLimits,
           rng: np.random.Generator) -> tuple[float, float] | None:
    """Back off with a turn after being stuck (stalled, unable to get clear, or deadlocked); then detour."""
    state.stalled_ticks = state.stalled_ticks + 1 if stalled else 0
    stuck = (state.stalled_ticks >= _STALL_TICKS_BEFORE_ESCAPE or state.avoid_ticks >= _AVOID_TICKS_BEFORE_ESCAPE
             or state.ticks_without_progress >= _NO_PROGRESS_TICKS)
    if state.escape_ticks == 0 and stuck:
        state.escape_ticks = _ESCAPE_TICKS
        state.escape_turn = 1.0 if rng.random() < 0.5 else -1.0
    if state.escape_ticks == 0:
        return None
    state.escape_ticks -= 1
    state.stalled_ticks = state.avoid_ticks = state.ticks_without_progress = 0
    if state.escape_ticks == 0:
        state.detour_ticks = 2 * _DETOUR_TICKS
    return max(_ESCAPE_SPEED, -limits.max_speed), min(0.8, limits.max_turn_rate) * state.escape_turn


def avoid(laser: Laser, laser_ranges: np.ndarray, limits: DriveLimits, state: MotorState,
          target_range: float = math.inf) -> tuple[float, float] | None:
    """Turn toward the freer side when something is close ahead, and keep that side until clear (no dithering).

    Near a visible target only what stands between the robot and the target counts, not the wall it is on.
    """
    clearance = laser.front_clearance(laser_ranges)
    if clearance >= min(limits.avoid_distance, target_range - _TARGET_WALL_MARGIN):
        if state.avoid_turn != 0.0:
            state.detour_ticks = _DETOUR_TICKS
        state.avoid_turn = 0.0
        state.avoid_ticks = 0
        return None
    if state.avoid_turn == 0.0:
        right, left = laser.side_means(laser_ranges)
        state.avoid_turn = 1.0 if left > right * 1.15 else -1.0   # alike: keep right, as traffic does
    state.avoid_ticks += 1
    span = max(1e-6, limits.avoid_distance - _CREEP_DISTANCE)
    linear = limits.max_speed * 0.4 * max(0.0, (clearance - _CREEP_DISTANCE) / span)
    return linear, state.avoid_turn * limits.max_turn_rate


def detour(state: MotorState, limits: DriveLimits) -> tuple[float, float] | None:
    """Straight on along the heading that avoidance found, instead of swinging back into the other robot."""
    if state.detour_ticks == 0:
        return None
    state.detour_ticks -= 1
    return 0.6 * limits.max_speed, 0.0


def sighting(beacons, target_id: int) -> tuple[float, float] | None:
    """(range, bearing) of the target beacon when its id is read, else None."""
    for beacon_id, distance, bearing in beacons:
        if int(beacon_id) == target_id:
            return distance, bearing
    return None


def visible_target(target: tuple[float, float] | None, limits: DriveLimits) -> tuple[float, float] | None:
    """Steer on the bearing of the target beacon when its id is read."""
    return None if target is None else _steer(target[1], limits)


def target_location(pose, target_xy: tuple[float, float], limits: DriveLimits) -> tuple[float, float]:
    """Steer toward where the target should be, from odometry and the known beacon position."""
    x, y, heading = pose
    bearing = math.atan2(target_xy[1] - y, target_xy[0] - x)
    return _steer(_wrap(bearing - heading), limits)


def approach(observation, target_id: int, target_xy: tuple[float, float], laser: Laser, limits: DriveLimits,
             state: MotorState, rng: np.random.Generator) -> tuple[float, float, str]:
    """One high-level approach behaviour: the first low-level behaviour that applies wins."""
    x, y, _ = observation.pose
    track_progress(state, (target_id, target_xy), math.hypot(target_xy[0] - x, target_xy[1] - y))
    command = escape(state, observation.stalled, limits, rng)
    if command is not None:
        return command[0], command[1], ESCAPE
    target = sighting(observation.beacons, target_id)
    command = avoid(laser, observation.laser_ranges, limits, state, math.inf if target is None else target[0])
    if command is not None:
        return command[0], command[1], AVOID
    command = detour(state, limits)
    if command is not None:
        return command[0], command[1], DETOUR
    command = visible_target(target, limits)
    if command is not None:
        return command[0], command[1], VISIBLE_TARGET
    linear, angular = target_location(observation.pose, target_xy, limits)
    return linear, angular, TARGET_LOCATION
