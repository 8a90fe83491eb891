"""The run summary from hand-made world events: exact time per h:l state, deliveries, performance, moves, window."""
from __future__ import annotations

import pytest

from tools.analysis import format_table, state_order, summarize
from world.protocol import ArrivalEvent, JoinEvent, RemovalEvent, RunEvent, ValuesEvent

S = 1_000_000_000   # ns per second


def start(robots=("r0", "r1"), values=(17.0, 14.0)) -> list:
    events = [RunEvent(0, "start", tuple(robots), 1), ValuesEvent(0, values)]
    events += [JoinEvent(0, r, (4.0, 3.2, 0.0)) for r in robots]
    return events


def arrive(t: float, robot: str, circuit: int, delivery: bool = False) -> ArrivalEvent:
    target = {(1, False): 0, (1, True): 1, (2, False): 2, (2, True): 3}[(circuit, delivery)]
    reward = 17.0 if circuit == 1 else 14.0
    return ArrivalEvent(int(t * S), robot, target, circuit, delivery, reward)


def finish(t: float, robots=("r0", "r1")) -> RunEvent:
    return RunEvent(int(t * S), "finish", tuple(robots), 1)


def two_robot_run() -> list:
    return start() + [
        arrive(10, "r0", 1),                 # r1 has reached nothing yet: still unassigned
        arrive(30, "r1", 2),                 # 1:1 from here
        arrive(50, "r0", 1, delivery=True),
        arrive(70, "r1", 1),                 # r1 moves to circuit 1: 2:0
        arrive(90, "r1", 1, delivery=True),
        finish(100),
    ]


# ---------------------------------------------------------------- time per state
def test_time_in_each_state_is_integrated_exactly():
    summary = summarize(two_robot_run())
    assert summary.state_seconds == {"unassigned": 30.0, "1:1": 40.0, "2:0": 30.0}
    assert summary.duration_s == 100.0


def test_state_shares_exclude_unassigned_time():
    shares = summarize(two_robot_run()).state_shares()
    assert shares == pytest.approx({"1:1": 100 * 40 / 70, "2:0": 100 * 30 / 70})


def test_all_time_is_unassigned_until_every_present_robot_has_a_target():
    events = start(("r0", "r1", "r2")) + [arrive(10, "r0", 1), arrive(20, "r1", 2), finish(60, ("r0", "r1", "r2"))]
    assert summarize(events).state_seconds == {"unassigned": 60.0}


def test_no_robots_is_unassigned():
    events = [RunEvent(0, "start", (), 1), ValuesEvent(0, (17.0, 14.0)), RunEvent(5 * S, "finish", (), 1)]
    assert summarize(events).state_seconds == {"unassigned": 5.0}


def test_removal_shrinks_the_group():
    robots = ("r0", "r1", "r2")
    events = start(robots) + [
        arrive(10, "r0", 1), arrive(10, "r1", 2), arrive(20, "r2", 1),   # 2:1 from 20 s
        RemovalEvent(50 * S, "r2", "liveliness lost"),                     # 1:1 from 50 s
        finish(80, robots),
    ]
    summary = summarize(events)
    assert summary.state_seconds == {"unassigned": 20.0, "2:1": 30.0, "1:1": 30.0}
    assert summary.removals == [(50.0, "r2", "liveliness lost")]


def test_removing_the_only_unassigned_robot_makes_the_group_assigned():
    robots = ("r0", "r1")
    events = start(robots) + [arrive(10, "r0", 2), RemovalEvent(25 * S, "r1", "killed"), finish(40, robots)]
    assert summarize(events).state_seconds == {"unassigned": 25.0, "0:1": 15.0}


def test_late_joiner_is_unassigned_until_it_reaches_a_target():
    events = start(("r0",)) + [
        arrive(10, "r0", 1), JoinEvent(30 * S, "r1", (5.0, 3.2, 0.0)), arrive(45, "r1", 2), finish(60, ("r0", "r1"))]
    summary = summarize(events)
    assert summary.state_seconds == {"unassigned": 10.0 + 15.0, "1:0": 20.0, "1:1": 15.0}
    assert summary.robots == ["r0", "r1"] and [r for _, r in summary.joins] == ["r0", "r1"]


def test_value_swap_changes_which_circuit_counts_as_high():
    events = start() + [
        arrive(10, "r0", 1), arrive(10, "r1", 1),        # 2:0
        ValuesEvent(40 * S, (14.0, 17.0)),              # circuit 2 is now high: the same split reads 0:2
        finish(100),
    ]
    summary = summarize(events)
    assert summary.state_seconds == {"unassigned": 10.0, "2:0": 30.0, "0:2": 60.0}
    assert summary.value_changes == [(40.0, (14.0, 17.0))]


def test_repeated_identical_values_are_not_a_change():
    events = start() + [ValuesEvent(5 * S, (17.0, 14.0)), finish(10)]
    assert summarize(events).value_changes == []


# ---------------------------------------------------------------- deliveries and performance
def test_deliveries_and_pickups_per_circuit():
    summary = summarize(two_robot_run())
    assert summary.deliveries == {1: 2}
    assert summary.pickups == {1: 2, 2: 1}


def test_performance_per_minute_weights_high_10_and_low_1():
    events = start() + [
        arrive(10, "r0", 1, True), arrive(20, "r0", 1, True),                              # 2 high: 20
        arrive(30, "r1", 2, True), arrive(40, "r1", 2, True), arrive(50, "r1", 2, True),  # 3 low: 3
        arrive(60, "r1", 2),                                                               # pick-ups: 0
        finish(120),
    ]
    assert summarize(events).performance_per_min == pytest.approx(23.0 / 2.0)


def test_performance_uses_the_values_at_delivery_time():
    events = start() + [
        arrive(10, "r0", 2, True),                       # low: 1
        ValuesEvent(20 * S, (14.0, 17.0)),
        arrive(30, "r0", 2, True),                       # now high: 10
        finish(60),
    ]
    assert summarize(events).performance_per_min == pytest.approx(11.0)


def test_performance_series_bins_weighted_deliveries_per_minute():
    events = start() + [arrive(30, "r0", 1, True), arrive(90, "r1", 2, True), arrive(100, "r1", 2, True),
                        finish(120)]
    series = summarize(events, bin_s=60.0).performance_series
    assert series == [(60.0, 10.0), (120.0, 2.0)]


# ---------------------------------------------------------------- moves
def test_moves_list_each_change_of_a_robots_circuit():
    events = start() + [
        arrive(10, "r0", 1), arrive(20, "r0", 1, True), arrive(30, "r0", 2), arrive(40, "r0", 2, True),
        arrive(50, "r0", 1), arrive(15, "r1", 2), arrive(25, "r1", 2, True), finish(60),
    ]
    events = sorted(events, key=lambda e: e.stamp_ns)
    assert summarize(events).moves == [(30.0, "r0", 1, 2), (50.0, "r0", 2, 1)]


def test_no_move_after_rejoining():
    events = start(("r0",)) + [arrive(10, "r0", 1), RemovalEvent(20 * S, "r0", "killed"),
                               JoinEvent(30 * S, "r0", (4.0, 3.2, 0.0)), arrive(40, "r0", 2), finish(50, ("r0",))]
    assert summarize(events).moves == []


# ---------------------------------------------------------------- window
def test_window_limits_time_per_state():
    summary = summarize(two_robot_run(), start_s=20.0, end_s=80.0)
    assert summary.state_seconds == {"unassigned": 10.0, "1:1": 40.0, "2:0": 10.0}
    assert summary.duration_s == 60.0


def test_window_limits_counted_deliveries_and_pickups():
    summary = summarize(two_robot_run(), start_s=20.0, end_s=80.0)
    assert summary.deliveries == {1: 1}
    assert summary.pickups == {2: 1, 1: 1}
    assert summary.performance_per_min == pytest.approx(10.0 / 1.0)


def test_state_before_the_window_carries_into_it():
    # both robots are assigned before the window opens; the window sees only 1:1
    summary = summarize(two_robot_run(), start_s=40.0, end_s=60.0)
    assert summary.state_seconds == {"1:1": 20.0}


def test_open_ended_window_runs_to_the_last_event():
    summary = summarize(two_robot_run(), start_s=75.0)
    assert summary.state_seconds == {"2:0": 25.0} and summary.duration_s == 25.0
    assert summary.deliveries == {1: 1} and summary.pickups == {}


# ---------------------------------------------------------------- helpers
def test_state_order_lists_every_split():
    assert state_order(3) == ["0:3", "1:2", "2:1", "3:0"]


def test_format_table_mentions_states_deliveries_and_removals():
    events = two_robot_run()[:-1] + [RemovalEvent(95 * S, "r1", "killed"), finish(100)]
    text = format_table(summarize(events))
    assert "2:0" in text and "circuit 1: 2 deliveries, 2 pick-ups" in text and "removed r1 at 95.0 s" in text


def test_performance_series_keeps_deliveries_of_a_recording_that_begins_late():
    events = [ValuesEvent(600 * S, (17.0, 14.0)), JoinEvent(600 * S, "r0", (4.0, 3.2, 0.0)),
              arrive(630, "r0", 1, True), arrive(690, "r0", 2, True), finish(720, ("r0",))]
    series = summarize(events, bin_s=60.0).performance_series
    assert sum(per_min for _, per_min in series) == pytest.approx(11.0)
