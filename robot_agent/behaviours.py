"""Low-level behaviours that make up each high-level approach: escape, obstacle avoidance, visible-target and
target-location approach. Pure functions of the robot's own observation and a little motor state."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

ESCAPE, AVOID, VISIBLE_TARGET, TARGET_LOCATION = "escape", "avoid", "visible-target", "target-location"

_FRONT_HALF_ANGLE = math.radians(30.0)   # what is "ahead" for obstacle avoidance
_SIDE_HALF_ANGLE = math.radians(90.0)    # what counts when choosing the freer side
_STALL_TICKS_BEFORE_ESCAPE = 5
_AVOID_TICKS_BEFORE_ESCAPE = 40          # a robot that cannot get clear for this long backs off instead
_ESCAPE_TICKS = 12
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


class Laser:
    """Beam geometry of the robot's own laser, computed once."""

    def __init__(self, beams: int, fov_deg: float):
        half = math.radians(fov_deg) / 2
        self.angles = np.linspace(-half, half, beams)
        self.front = np.flatnonzero(np.abs(self.angles) <= _FRONT_HALF_ANGLE)
        side = np.abs(self.angles) <= _SIDE_HALF_ANGLE
        self.right = np.flatnonzero(side & (self.angles < 0))
        self.left = np.flatnonzero(side & (self.angles > 0))

    def front_clearance(self, laser_ranges: np.ndarray) -> float:
        return float(laser_ranges[self.front].min())


def _wrap(angle: float) -> float:
    return math.remainder(angle, math.tau)


def _steer(heading_error: float, limits: DriveLimits) -> tuple[float, float]:
    angular = max(-limits.max_turn_rate, min(limits.max_turn_rate, 2.0 * heading_error))
    linear = limits.max_speed * max(0.0, math.cos(heading_error)) ** 2
    return linear, angular


def escape(state: MotorState, stalled: bool, limits: DriveLimits,
           rng: np.random.Generator) -> tuple[float, float] | None:
    """Back off with a turn after being stuck (stalled, or unable to get clear); None when not escaping."""
    state.stalled_ticks = state.stalled_ticks + 1 if stalled else 0
    stuck = state.stalled_ticks >= _STALL_TICKS_BEFORE_ESCAPE or state.avoid_ticks >= _AVOID_TICKS_BEFORE_ESCAPE
    if state.escape_ticks == 0 and stuck:
        state.escape_ticks = _ESCAPE_TICKS
        state.escape_turn = 1.0 if rng.random() < 0.5 else -1.0
    if state.escape_ticks == 0:
        return None
    state.escape_ticks -= 1
    state.stalled_ticks = state.avoid_ticks = 0
    return max(_ESCAPE_SPEED, -limits.max_speed), min(0.8, limits.max_turn_rate) * state.escape_turn


def avoid(laser: Laser, laser_ranges: np.ndarray, limits: DriveLimits, state: MotorState) -> tuple[float, float] | None:
    """Turn toward the freer side when something is close ahead, and keep that side until clear (no dithering)."""
    clearance = laser.front_clearance(laser_ranges)
    if clearance >= limits.avoid_distance:
        state.avoid_turn = 0.0
        state.avoid_ticks = 0
        return None
    if state.avoid_turn == 0.0:
        right = float(laser_ranges[laser.right].mean())
        left = float(laser_ranges[laser.left].mean())
        state.avoid_turn = 1.0 if left > right * 1.15 else -1.0   # alike: keep right, as traffic does
    state.avoid_ticks += 1
    span = max(1e-6, limits.avoid_distance - _CREEP_DISTANCE)
    linear = limits.max_speed * 0.4 * max(0.0, (clearance - _CREEP_DISTANCE) / span)
    return linear, state.avoid_turn * limits.max_turn_rate


def visible_target(beacons, target_id: int, limits: DriveLimits) -> tuple[float, float] | None:
    """Steer on the bearing of the target beacon when its id is read."""
    for beacon_id, _, bearing in beacons:
        if int(beacon_id) == target_id:
            return _steer(bearing, limits)
    return None


def target_location(pose, target_xy: tuple[float, float], limits: DriveLimits) -> tuple[float, float]:
    """Steer toward where the target should be, from odometry and the known beacon position."""
    x, y, heading = pose
    bearing = math.atan2(target_xy[1] - y, target_xy[0] - x)
    return _steer(_wrap(bearing - heading), limits)


def approach(observation, target_id: int, target_xy: tuple[float, float], laser: Laser, limits: DriveLimits,
             state: MotorState, rng: np.random.Generator) -> tuple[float, float, str]:
    """One high-level approach behaviour: the first low-level behaviour that applies wins."""
    command = escape(state, observation.stalled, limits, rng)
    if command is not None:
        return command[0], command[1], ESCAPE
    command = avoid(laser, observation.laser_ranges, limits, state)
    if command is not None:
        return command[0], command[1], AVOID
    command = visible_target(observation.beacons, target_id, limits)
    if command is not None:
        return command[0], command[1], VISIBLE_TARGET
    linear, angular = target_location(observation.pose, target_xy, limits)
    return linear, angular, TARGET_LOCATION
