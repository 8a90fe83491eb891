"""The world core: physics, sensors and referee stepped together; commands in, observations and events out, no I/O."""
from __future__ import annotations

import math

import numpy as np

from world import protocol as wire
from world.physics import Physics
from world.referee import Arrival, Referee
from world.protocol.scenario import Scenario
from world.sensors import SensorModel, axis_rectangles

_START_CLEARANCE = 0.7   # m between robot centres for a start pose to count as free
_WALL_CLEARANCE = 0.4    # m from a robot centre to any wall: more than half the body's diagonal (0.29 m)


def clear_of_walls(walls, x: float, y: float, clearance: float, blocks=None) -> bool:
    """Whether (x, y) is at least `clearance` from every wall segment and outside every closed block
    (`blocks`: the walls' axis_rectangles, when the caller already has them)."""
    if blocks is None:
        blocks, _ = axis_rectangles(walls)
    if any(x0 <= x <= x1 and y0 <= y <= y1 for x0, y0, x1, y1 in blocks):
        return False
    return all(_segment_distance(x, y, *wall) >= clearance for wall in walls)


def _segment_distance(x: float, y: float, x1: float, y1: float, x2: float, y2: float) -> float:
    dx, dy = x2 - x1, y2 - y1
    length2 = dx * dx + dy * dy
    t = 0.0 if length2 == 0 else min(1.0, max(0.0, ((x - x1) * dx + (y - y1) * dy) / length2))
    return math.hypot(x - x1 - t * dx, y - y1 - t * dy)


class World:
    """One arena. Robots are kept in id order so that every step is deterministic for a seed."""

    def __init__(self, scenario: Scenario, seed: int = 0):
        self.scenario = scenario
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        self.physics = Physics(scenario)
        self.sensors = SensorModel(scenario)
        self.referee = Referee(scenario)
        self.tick = 0
        self.robot_ids: list[str] = []
        self.targets: dict[str, int] = {}
        self.stalled: dict[str, bool] = {}
        self.arrivals: dict[str, Arrival] = {}   # reached during the last step, reported in the next observation
        self.dt_ns = int(round(scenario.clock.dt * 1e9))
        self._laser_every = round(1.0 / (scenario.laser.rate_hz * scenario.clock.dt))
        # the last laser update: robot ids, laser rows (one read-only array per robot), beacon readings
        self._last_scan: tuple[list[str], list[np.ndarray], list] | None = None

    @property
    def stamp_ns(self) -> int:
        return self.tick * self.dt_ns

    @property
    def values(self) -> tuple[float, ...]:
        return self.referee.values

    def add_robot(self, robot_id: str) -> wire.JoinEvent:
        if robot_id in self.targets:
            raise ValueError(f"robot {robot_id} is already in the arena")
        x, y, theta = self._free_start_pose(wire.robot_index(robot_id))
        self.physics.add(robot_id, x, y, theta)
        self.referee.add(robot_id)
        self.robot_ids.append(robot_id)
        self.robot_ids.sort(key=wire.robot_index)
        self.targets[robot_id] = -1
        self.stalled[robot_id] = False
        return wire.JoinEvent(self.stamp_ns, robot_id, (x, y, theta))

    def remove_robot(self, robot_id: str, reason: str) -> wire.RemovalEvent:
        self.physics.remove(robot_id)
        self.referee.remove(robot_id)
        self.robot_ids.remove(robot_id)
        for table in (self.targets, self.stalled, self.arrivals):
            table.pop(robot_id, None)
        return wire.RemovalEvent(self.stamp_ns, robot_id, reason)

    def set_values(self, values: tuple[float, ...]) -> wire.ValuesEvent:
        self.referee.set_values(values)
        return wire.ValuesEvent(self.stamp_ns, self.referee.values)

    def _free_start_pose(self, index: int) -> tuple[float, float, float]:
        """A robot's own start pose (by index) if free, else the next free one, else a random free spot."""
        poses = self.scenario.start_poses
        for pose in poses[index % len(poses):] + poses[:index % len(poses)]:
            if self.physics.is_free(pose.x, pose.y, _START_CLEARANCE):
                return pose.x, pose.y, pose.theta
        margin = _WALL_CLEARANCE   # from the arena's border
        arena = self.scenario.arena
        blocks, _ = axis_rectangles(arena.walls)   # once, not per candidate spot
        for _ in range(1000):
            x = self.rng.uniform(margin, arena.width - margin)
            y = self.rng.uniform(margin, arena.height - margin)
            if self.physics.is_free(x, y, _START_CLEARANCE) and \
                    clear_of_walls(arena.walls, x, y, _WALL_CLEARANCE, blocks):
                return x, y, self.rng.uniform(-math.pi, math.pi)
        raise RuntimeError("no free start pose left in the arena")

    def step(self, commands: dict[str, wire.Command]) -> list[wire.ArrivalEvent]:
        """Advance one tick. A robot without a command this tick stands still."""
        ids = self.robot_ids
        velocities = []
        targets = self.targets
        for robot_id in ids:
            command = commands.get(robot_id)
            if command is None:
                velocities.append((0.0, 0.0))
            else:
                velocities.append((command.linear, command.angular))
                targets[robot_id] = command.target
        clock = self.scenario.clock
        stalled = self.physics.step(ids, velocities, clock.dt, clock.physics_substeps)
        self.tick += 1
        poses = self.physics.pose_rows(ids)
        self.arrivals = {}
        events = []
        check = self.referee.check
        for robot_id, (x, y, _), stall in zip(ids, poses, stalled):
            self.stalled[robot_id] = stall
            arrival = check(robot_id, x, y, targets[robot_id])
            if arrival is not None:
                self.arrivals[robot_id] = arrival
                events.append(wire.ArrivalEvent(self.stamp_ns, robot_id, arrival.target, arrival.circuit,
                                                arrival.delivery, arrival.reward))
        return events

    def observe(self, final: bool = False) -> dict[str, wire.Observation]:
        """Every robot's own sensor readings for the current tick."""
        ids = self.robot_ids
        if not ids:
            return {}
        ranges, beacons, blobs = self._sense(ids, self.physics.poses(ids))
        odometry = self._odometry_poses(self.physics.pose_rows(ids))
        tick, stamp_ns, carrying, arrivals = self.tick, self.stamp_ns, self.referee.carrying, self.arrivals
        stalled = self.stalled
        observations = {}
        for row, robot_id in enumerate(ids):
            arrived = arrivals.get(robot_id)
            arrival = None if arrived is None else (float(arrived.target), float(arrived.circuit), arrived.reward)
            observations[robot_id] = wire.Observation(
                tick, stamp_ns, robot_id, odometry[row], ranges[row], tuple(beacons[row]), tuple(blobs[row]),
                stalled[robot_id], carrying[robot_id], arrival, final)
        return observations

    def _sense(self, ids: list[str], poses: np.ndarray) -> tuple[list[np.ndarray], list, list]:
        """Laser rows, beacons and blobs per robot: the camera every tick; the laser (and the beacon finder it
        drives) at its own, slower rate.

        Between laser updates a robot gets its last scan again, as from the real 5 Hz SICK: the same row object.
        """
        laser_due = self._last_scan is None or self._last_scan[0] != ids or self.tick % self._laser_every == 0
        frame = self.sensors.sense(poses, self.rng, laser=laser_due, robot_ids=ids)
        if laser_due:
            frame.laser_ranges.flags.writeable = False   # as a decoded observation's: agents share these rows
            rows = list(frame.laser_ranges)   # one view per robot, made once per scan
            self._last_scan = (list(ids), rows, frame.beacons)
        _, rows, beacons = self._last_scan   # type: ignore[misc]  # set above on the first tick
        return rows, beacons, frame.blobs

    def _odometry_poses(self, poses: list[tuple[float, float, float]]) -> list[tuple[float, float, float]]:
        """Noisy (x, y, heading) per robot. One draw of standard normals serves the x, y noise of every robot and
        then the heading noise of every robot: the same numbers, in the same order, as two normal() calls."""
        noise = self.scenario.odometry
        n = len(poses)
        z = self.rng.standard_normal(3 * n).tolist()
        std, heading_std = noise.noise_std, noise.heading_noise_std
        return [(x + z[2 * row] * std, y + z[2 * row + 1] * std, theta + z[2 * n + row] * heading_std)
                for row, (x, y, theta) in enumerate(poses)]

    def state(self) -> wire.WorldState:
        return wire.WorldState(
            stamp_ns=self.stamp_ns, tick=self.tick, robot_ids=tuple(self.robot_ids),
            poses=tuple(self.physics.pose_rows(self.robot_ids)),
            carrying=tuple(self.referee.carrying[r] for r in self.robot_ids),
            targets=tuple(self.targets[r] for r in self.robot_ids), values=self.values)
