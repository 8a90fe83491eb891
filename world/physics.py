"""pymunk physics of the arena: static walls and differential-drive robot bodies that collide."""
from __future__ import annotations

import math

import numpy as np
import pymunk

from world.protocol.scenario import Scenario

_STALL_FRACTION = 0.3     # moving less than this share of the commanded distance is a stall
_MIN_STALL_SPEED = 0.05   # m/s; below this command a robot is not trying to move


def wall_segments(scenario: Scenario) -> list[tuple[float, float, float, float]]:
    w, h = scenario.arena.width, scenario.arena.height
    border = [(0.0, 0.0, w, 0.0), (w, 0.0, w, h), (w, h, 0.0, h), (0.0, h, 0.0, 0.0)]
    return border + [tuple(wall) for wall in scenario.arena.walls]


class Physics:
    """Rigid bodies for every robot; commands are wheel-level (v, w) velocities held over one tick."""

    def __init__(self, scenario: Scenario):
        self.scenario = scenario
        self.space = pymunk.Space()
        self.space.iterations = 10
        self.bodies: dict[str, pymunk.Body] = {}
        for x1, y1, x2, y2 in wall_segments(scenario):
            wall = pymunk.Segment(self.space.static_body, (x1, y1), (x2, y2), 0.01)
            wall.friction = 0.0
            self.space.add(wall)

    def add(self, robot_id: str, x: float, y: float, theta: float) -> None:
        body_cfg = self.scenario.robot
        # Infinite moment: contacts never spin a robot; only its own wheels turn it.
        body = pymunk.Body(body_cfg.mass, math.inf)
        body.position = (x, y)
        body.angle = theta
        shape = pymunk.Poly.create_box(body, (body_cfg.length, body_cfg.width))
        shape.friction = 0.0
        self.space.add(body, shape)
        self.bodies[robot_id] = body

    def remove(self, robot_id: str) -> None:
        body = self.bodies.pop(robot_id)
        self.space.remove(body, *body.shapes)

    def poses(self, robot_ids: list[str]) -> np.ndarray:
        out = np.empty((len(robot_ids), 3))
        for row, robot_id in enumerate(robot_ids):
            body = self.bodies[robot_id]
            out[row, 0], out[row, 1] = body.position
            out[row, 2] = body.angle
        return out

    def is_free(self, x: float, y: float, clearance: float) -> bool:
        return all(math.hypot(b.position.x - x, b.position.y - y) >= clearance for b in self.bodies.values())

    def step(self, robot_ids: list[str], velocities: np.ndarray, dt: float, substeps: int) -> np.ndarray:
        """Drive each robot at its clamped (v, w) for dt; returns a stall flag per robot."""
        limits = self.scenario.robot
        linear = np.clip(velocities[:, 0], -limits.max_speed, limits.max_speed)
        angular = np.clip(velocities[:, 1], -limits.max_turn_rate, limits.max_turn_rate)
        before = self.poses(robot_ids)[:, :2]
        bodies = [self.bodies[r] for r in robot_ids]
        # Wheel speeds are set once a tick (pymunk attribute writes are slow); contacts act at every substep.
        headings = np.array([body.angle for body in bodies])
        vx, vy = (linear * np.cos(headings)).tolist(), (linear * np.sin(headings)).tolist()
        for body, x_speed, y_speed, w in zip(bodies, vx, vy, angular.tolist()):
            body.velocity = (x_speed, y_speed)
            body.angular_velocity = w
        sub_dt = dt / substeps
        for _ in range(substeps):
            self.space.step(sub_dt)
        for body in bodies:
            body.angle = math.remainder(body.angle, math.tau)
        moved = np.hypot(*(self.poses(robot_ids)[:, :2] - before).T)
        trying = np.abs(linear) > _MIN_STALL_SPEED
        return trying & (moved < _STALL_FRACTION * np.abs(linear) * dt)
