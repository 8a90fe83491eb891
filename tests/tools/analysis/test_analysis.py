"""The run summary from hand-made world events and statuses: exact time per h:l state, deliveries, performance,
moves, window, avoidances per traversal per circuit and the vacancy-chain moves after each disruption."""
from __future__ import annotations

import pytest

from tools.analysis.analyze import analyze, format_analysis, traversal_interference
from tools.analysis.chains import MIXED, vacancy_chain_moves
from tools.analysis.run_record import RunRecord
from tools.analysis.states import format_table, state_order, summarize
from world.protocol import AgentStatus, ArrivalEvent, JoinEvent, RemovalEvent, RunEvent, ValuesEvent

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


# ---------------------------------------------------------------- avoidances per traversal
def status(t: float, robot: str, target: int, avoidances: int, decisions: int) -> AgentStatus:
    return AgentStatus(int(t * S), robot, "vc", False, target, (0.0,) * 8, 0.0, avoidances, decisions)


TARGET_CIRCUITS = {0: 1, 1: 1, 2: 2, 3: 2}   # source 1, sink 1, source 2, sink 2


def test_a_traversal_counts_the_avoidances_between_two_decisions_on_its_targets_circuit():
    statuses = [status(0, "r0", 0, 0, 1), status(0, "r1", 2, 0, 1),
                status(30, "r0", 1, 4, 2),    # r0 reached source 1 with 4 avoidances; now heads for sink 1
                status(40, "r1", 1, 1, 2),    # r1 reached source 2 with 1; now crosses to sink 1
                status(70, "r0", 2, 6, 3),    # sink 1 after 2 more
                status(90, "r1", 2, 8, 3),    # the crossing leg: 7 avoidances, on circuit 1 (its target's)
                status(95, "r0", 3, 9, 4)]    # source 2 after 3: r0's next leg is unfinished at the end
    assert traversal_interference(statuses, TARGET_CIRCUITS) == {1: (4 + 2 + 7, 3), 2: (1 + 3, 2)}


def test_traversals_are_counted_where_they_end_within_the_window():
    statuses = [status(0, "r0", 0, 0, 1), status(30, "r0", 1, 4, 2), status(70, "r0", 0, 6, 3),
                status(100, "r0", 1, 7, 4)]
    assert traversal_interference(statuses, TARGET_CIRCUITS, start_s=30.0, end_s=70.0) == {1: (6, 2)}
    assert traversal_interference(statuses, TARGET_CIRCUITS, start_s=31.0) == {1: (3, 2)}


def test_a_restarted_agent_does_not_count_a_traversal_across_the_restart():
    statuses = [status(0, "r0", 0, 0, 1), status(30, "r0", 1, 5, 2),
                status(40, "r0", 2, 0, 1),    # a new process under the old id: counters start again
                status(80, "r0", 3, 2, 2)]
    assert traversal_interference(statuses, TARGET_CIRCUITS) == {1: (5, 1), 2: (2, 1)}


def test_no_statuses_no_traversals():
    assert traversal_interference([status(0, "r0", 0, 0, 1)], TARGET_CIRCUITS) == {}


def test_for_a_static_robot_it_is_the_count_calibrate_uses():
    # tools.experiments.trials.avoidances_between_decisions feeds calibrate's i(n, m): avoidances / arrivals after
    # a start.
    from tools.experiments.trials import avoidances_between_decisions

    statuses = [status(10 * k, "r0", k % 2, 3 * k + k % 3, k + 1) for k in range(12)]
    start_s = 35.0
    tally = [(s.stamp_ns, s.avoidances) for s in statuses]
    arrivals_after = sum(1 for s in statuses[1:] if s.stamp_ns >= start_s * S)
    assert traversal_interference(statuses, TARGET_CIRCUITS, start_s=start_s) == {
        1: (avoidances_between_decisions(tally, int(start_s * S)), arrivals_after)}


# ---------------------------------------------------------------- vacancy chains
def serve(robot: str, circuit: int, t0: float, legs: int, every: float = 10.0) -> list[ArrivalEvent]:
    """`legs` arrivals of a robot on one circuit, source and sink in turn, from t0."""
    return [arrive(t0 + k * every, robot, circuit, delivery=bool(k % 2)) for k in range(legs)]


def run_of(robots, *parts, end: float) -> list:
    events = start(robots) + [e for part in parts for e in part] + [finish(end, robots)]
    return sorted(events, key=lambda e: e.stamp_ns)


def chain(report, k=0) -> list[tuple]:
    return [(m.robot, m.origin, m.to, m.t, m.direction) for m in report.disruptions[k].moves]


def test_no_disruption_no_chain_and_initial_circuits_are_not_moves():
    events = run_of(("r0", "r1"), serve("r0", 1, 5, 10), serve("r1", 2, 7, 10), end=120)
    report = vacancy_chain_moves(events)
    assert report.disruptions == [] and report.other_moves == []


def test_a_breakdown_on_the_high_circuit_is_filled_from_the_low_one():
    robots = ("r0", "r1", "r2")
    events = run_of(robots, serve("r0", 1, 5, 20), serve("r1", 1, 6, 5), serve("r2", 2, 7, 8),
                    [RemovalEvent(50 * S, "r1", "liveliness lost")],
                    serve("r2", 1, 87, 6),             # r2 leaves circuit 2 for the vacancy on circuit 1
                    end=200)
    report = vacancy_chain_moves(events)
    [d] = report.disruptions
    assert (d.kind, d.t, d.robot, d.circuit, d.high) == ("removal", 50.0, "r1", 1, 1)
    assert (d.state_before, d.state_after, d.state_at_end) == ("2:1", "1:1", "2:0")
    assert chain(report) == [("r2", 2, 1, 87.0, "low->high")]
    assert d.moves[0].confirmed_s == 107.0      # its third target in a row on circuit 1
    assert d.window_end == 200.0 and report.other_moves == []


def test_a_chain_of_two_moves_in_time_order():
    # A value swap: the robots on the old high-value circuit move to the new one, one after the other.
    robots = ("r0", "r1", "r2")
    events = run_of(robots, serve("r0", 1, 5, 30), serve("r1", 1, 6, 12), serve("r2", 2, 7, 30),
                    [ValuesEvent(120 * S, (14.0, 17.0))],     # circuit 2 becomes the high-value one
                    serve("r1", 2, 136, 10),                # r1 moves first, to the new high circuit
                    serve("r0", 1, 305, 1), serve("r0", 2, 315, 5),   # r0 a while later
                    end=400)
    report = vacancy_chain_moves(events)
    [d] = report.disruptions
    assert (d.kind, d.t, d.high, d.detail) == ("values", 120.0, 2, "14, 17")
    assert (d.state_before, d.state_after, d.state_at_end) == ("2:1", "1:2", "3:0")
    assert chain(report) == [("r1", 1, 2, 136.0, "low->high"), ("r0", 1, 2, 315.0, "low->high")]


def test_exploration_blips_shorter_than_min_stay_are_no_moves():
    robots = ("r0", "r1")
    blip = [arrive(61, "r1", 1), arrive(71, "r1", 1, True)]   # two targets on circuit 1, then back
    events = run_of(robots, serve("r0", 1, 5, 5), serve("r1", 2, 6, 5), [RemovalEvent(55 * S, "r0", "killed")],
                    blip, serve("r1", 2, 81, 8), end=200)
    report = vacancy_chain_moves(events)
    assert chain(report) == [] and report.disruptions[0].state_at_end == "0:1"
    assert chain(vacancy_chain_moves(events, min_stay=2)) == [("r1", 2, 1, 61.0, "low->high"),
                                                               ("r1", 1, 2, 81.0, "high->low")]


def test_each_move_belongs_to_the_last_disruption_before_it():
    robots = ("r0", "r1", "r2", "r3")
    events = run_of(robots, serve("r0", 1, 5, 24), serve("r1", 1, 6, 4), serve("r2", 2, 7, 9),
                    serve("r3", 2, 8, 29),
                    [RemovalEvent(50 * S, "r1", "killed")],
                    serve("r2", 1, 97, 10),                                 # after the first removal
                    [RemovalEvent(250 * S, "r0", "killed")],
                    serve("r3", 1, 300.5, 6),                              # after the second
                    end=400)
    report = vacancy_chain_moves(events)
    assert [(d.robot, d.t, d.window_end) for d in report.disruptions] == [("r1", 50.0, 250.0), ("r0", 250.0, 400.0)]
    assert chain(report, 0) == [("r2", 2, 1, 97.0, "low->high")]
    assert chain(report, 1) == [("r3", 2, 1, 300.5, "low->high")]
    assert report.disruptions[0].state_at_end == "2:1" and report.disruptions[1].state_after == "1:1"
    assert report.disruptions[1].state_at_end == "2:0"


def test_moves_before_the_first_disruption_or_after_the_window_are_other_moves():
    robots = ("r0", "r1")
    events = run_of(robots, serve("r0", 1, 5, 3), serve("r0", 2, 35, 4),   # the initial convergence
                    serve("r1", 2, 6, 10),
                    [RemovalEvent(120 * S, "r1", "killed")],
                    serve("r0", 1, 400, 4),                                 # long after the removal
                    end=500)
    assert [(m.robot, m.t) for m in vacancy_chain_moves(events).other_moves] == [("r0", 35.0)]
    windowed = vacancy_chain_moves(events, window_s=100.0)
    assert [(m.robot, m.t) for m in windowed.other_moves] == [("r0", 35.0), ("r0", 400.0)]
    assert chain(windowed) == [] and windowed.disruptions[0].window_end == 220.0
    assert windowed.disruptions[0].state_at_end == "0:1"   # r0 was still on circuit 2 at 220 s
    assert chain(vacancy_chain_moves(events)) == [("r0", 2, 1, 400.0, "low->high")]


def test_a_late_join_is_a_disruption_and_a_rejoined_robot_starts_afresh():
    events = run_of(("r0",), serve("r0", 1, 5, 5),
                    [RemovalEvent(60 * S, "r0", "killed"), JoinEvent(80 * S, "r0", (4.0, 3.2, 0.0)),
                     JoinEvent(80 * S, "r1", (4.0, 1.0, 0.0))],
                    serve("r0", 2, 90, 5), serve("r1", 1, 91, 5), end=200)
    report = vacancy_chain_moves(events)
    assert [(d.kind, d.robot, d.t) for d in report.disruptions] == [("removal", "r0", 60.0), ("join", "r0", 80.0),
                                                                    ("join", "r1", 80.0)]
    assert all(not d.moves for d in report.disruptions) and report.other_moves == []   # first circuits only
    assert report.disruptions[-1].state_at_end == "1:1"


def test_a_robot_that_alternated_circuits_and_then_settles_moves_from_mixed():
    robots = ("r0", "r1")
    crossing = [arrive(6 + 10 * k, "r1", 1 + k % 2, delivery=bool(k % 2)) for k in range(7)]   # source 1, sink 2
    events = run_of(robots, serve("r0", 1, 5, 8), crossing, [RemovalEvent(90 * S, "r0", "killed")],
                    serve("r1", 2, 100, 6), end=200)
    report = vacancy_chain_moves(events)
    assert chain(report) == [("r1", MIXED, 2, 100.0, "mixed->low")]
    short = run_of(robots, serve("r0", 1, 5, 8), crossing[:3], [RemovalEvent(90 * S, "r0", "killed")],
                   serve("r1", 2, 100, 6), end=200)   # fewer than 2 * MIN_STAY targets: still its first circuit
    assert chain(vacancy_chain_moves(short)) == []


def test_min_stay_must_be_positive():
    with pytest.raises(ValueError):
        vacancy_chain_moves([], min_stay=0)


def test_the_report_text_tells_the_chain():
    robots = ("r0", "r1", "r2")
    events = run_of(robots, serve("r0", 1, 5, 20), serve("r1", 1, 6, 5), serve("r2", 2, 7, 8),
                    [RemovalEvent(50 * S, "r1", "liveliness lost")], serve("r2", 1, 87, 6), end=200)
    statuses = [status(0, "r0", 0, 0, 1), status(30, "r0", 1, 4, 2)]
    record = RunRecord(events=events, statuses=statuses)
    result = analyze(record)
    text = format_analysis(result)
    assert "circuit 1: 4.00 (4 avoidances in 1 traversals)" in text
    assert "r1 removed at 50.0 s (liveliness lost), its last target on circuit 1 (high-value); state 2:1 -> 1:1" in text
    assert "r2 moved circuit 2 -> circuit 1 (low->high) at 87.0 s (+37.0 s), confirmed at 107.0 s" in text
    assert "3 robots joined at 0.0 s: r0, r1, r2" in text
    out = result.to_json()
    assert out["interference"]["1"] == {"avoidances": 4, "traversals": 1, "per_traversal": 4.0}
    assert out["chains"]["disruptions"][0]["moves"][0]["robot"] == "r2"
    assert analyze(record, start_s=60.0).chains.disruptions == []   # the window limits what is listed
