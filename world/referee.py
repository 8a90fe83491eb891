"""The referee: decides pick-ups and deliveries from robot positions and the targets they name, and pays rewards."""
from __future__ import annotations

import math
from dataclasses import dataclass

from world.protocol.scenario import SINK, SOURCE, Scenario


@dataclass(frozen=True)
class Arrival:
    robot_id: str
    target: int
    circuit: int
    delivery: bool
    reward: float


class Referee:
    """Tracks what each robot carries; a robot arrives when within arrival_radius of the applicable target it names."""

    def __init__(self, scenario: Scenario):
        self.scenario = scenario
        self.values = tuple(scenario.referee.circuit_values)
        self.carrying: dict[str, bool] = {}
        self._beacons = {b.id: b for b in scenario.beacons}

    def add(self, robot_id: str) -> None:
        self.carrying[robot_id] = False

    def remove(self, robot_id: str) -> None:
        self.carrying.pop(robot_id, None)

    def set_values(self, values: tuple[float, ...]) -> None:
        if len(values) != len(self.values):
            raise ValueError(f"need {len(self.values)} circuit values, got {len(values)}")
        self.values = tuple(float(v) for v in values)

    def check(self, robot_id: str, x: float, y: float, target: int) -> Arrival | None:
        beacon = self._beacons.get(target)
        if beacon is None:
            return None
        carrying = self.carrying[robot_id]
        if beacon.role != (SINK if carrying else SOURCE):
            return None
        if math.hypot(beacon.x - x, beacon.y - y) > self.scenario.referee.arrival_radius:
            return None
        self.carrying[robot_id] = not carrying
        return Arrival(robot_id, beacon.id, beacon.circuit, carrying, self.values[beacon.circuit - 1])
