"""The referee: pick-ups at sources, deliveries at sinks, within the arrival radius, paid at the circuit's value."""
from __future__ import annotations

import math

import pytest

from world.referee import Arrival, Referee
from world.protocol.scenario import SINK, SOURCE, Scenario

SCENARIO = Scenario()
RADIUS = SCENARIO.referee.arrival_radius
SOURCE1, SINK1 = SCENARIO.targets(1, SOURCE)[0], SCENARIO.targets(1, SINK)[0]
SOURCE2, SINK2 = SCENARIO.targets(2, SOURCE)[0], SCENARIO.targets(2, SINK)[0]


def referee_with(*robots: str) -> Referee:
    referee = Referee(SCENARIO)
    for robot_id in robots:
        referee.add(robot_id)
    return referee


def at(referee: Referee, robot_id: str, beacon, dx: float = 0.0, dy: float = 0.0, target: int | None = None):
    return referee.check(robot_id, beacon.x + dx, beacon.y + dy, beacon.id if target is None else target)


def test_new_robot_carries_nothing():
    assert referee_with("r0").carrying == {"r0": False}


def test_pick_up_at_source_when_not_carrying():
    referee = referee_with("r0")
    arrival = at(referee, "r0", SOURCE1)
    assert arrival == Arrival("r0", SOURCE1.id, 1, False, 17.0)
    assert referee.carrying["r0"] is True


def test_no_delivery_at_sink_when_not_carrying():
    referee = referee_with("r0")
    assert at(referee, "r0", SINK1) is None
    assert referee.carrying["r0"] is False


def test_delivery_at_sink_when_carrying():
    referee = referee_with("r0")
    at(referee, "r0", SOURCE2)
    arrival = at(referee, "r0", SINK2)
    assert arrival == Arrival("r0", SINK2.id, 2, True, 14.0)
    assert referee.carrying["r0"] is False


def test_no_second_pick_up_while_carrying():
    referee = referee_with("r0")
    at(referee, "r0", SOURCE1)
    assert at(referee, "r0", SOURCE1) is None
    assert at(referee, "r0", SOURCE2) is None
    assert referee.carrying["r0"] is True


def test_delivery_may_be_on_the_other_circuit_and_pays_that_circuit():
    referee = referee_with("r0")
    at(referee, "r0", SOURCE2)
    arrival = at(referee, "r0", SINK1)
    assert arrival.delivery and arrival.circuit == 1 and arrival.reward == 17.0


def test_arrival_inside_the_radius_counts():
    referee = referee_with("r0")
    assert at(referee, "r0", SOURCE1, dx=RADIUS * 0.6, dy=RADIUS * 0.6) is not None


def test_arrival_outside_the_radius_does_not_count():
    referee = referee_with("r0")
    off = RADIUS / math.sqrt(2) + 0.01
    assert at(referee, "r0", SOURCE1, dx=off, dy=-off) is None
    assert referee.carrying["r0"] is False


def test_being_near_a_target_other_than_the_named_one_does_not_count():
    referee = referee_with("r0")
    assert at(referee, "r0", SOURCE1, target=SOURCE2.id) is None


@pytest.mark.parametrize("target", [-1, 999])
def test_unknown_target_never_arrives(target):
    referee = referee_with("r0")
    assert at(referee, "r0", SOURCE1, target=target) is None


def test_robots_carry_independently():
    referee = referee_with("r0", "r1")
    at(referee, "r0", SOURCE1)
    assert referee.carrying == {"r0": True, "r1": False}
    assert at(referee, "r1", SINK1) is None


def test_set_values_changes_later_rewards():
    referee = referee_with("r0")
    first = at(referee, "r0", SOURCE1)
    referee.set_values((14, 17))
    second = at(referee, "r0", SINK1)
    assert first.reward == 17.0 and second.reward == 14.0
    assert referee.values == (14.0, 17.0)


def test_set_values_does_not_change_the_scenario_default():
    referee = referee_with("r0")
    referee.set_values((1.0, 2.0))
    assert Referee(SCENARIO).values == (17.0, 14.0)


@pytest.mark.parametrize("values", [(), (17.0,), (17.0, 14.0, 3.0)])
def test_set_values_with_wrong_count_raises_and_keeps_values(values):
    referee = referee_with("r0")
    with pytest.raises(ValueError):
        referee.set_values(values)
    assert referee.values == (17.0, 14.0)


def test_removed_robot_is_forgotten():
    referee = referee_with("r0", "r1")
    referee.remove("r0")
    referee.remove("r9")      # unknown: no error
    assert referee.carrying == {"r1": False}
