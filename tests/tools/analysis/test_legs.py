"""Legs: times from arrival to arrival by (from, to) target, and the corridor each kind of leg drives along."""
from __future__ import annotations

from tools.analysis.legs import ABOVE, BELOW, corridor_finder, deliveries_by_pickup, legs
from tools.run.inproc import default_agents, run_inproc
from world import protocol as wire
from world.protocol.scenario import Scenario

PAPER = Scenario()
S = 1_000_000_000


def arrival(t: float, robot: str, target: int) -> wire.ArrivalEvent:
    circuit = PAPER.beacon(target).circuit
    return wire.ArrivalEvent(int(t * S), robot, target, circuit, target % 2 == 1, 17.0)


def state(t: float, poses: dict[str, tuple[float, float]], targets: dict[str, int]) -> wire.WorldState:
    ids = tuple(sorted(poses))
    return wire.WorldState(int(t * S), int(t * 10), ids, tuple((*poses[r], 0.0) for r in ids),
                           tuple(False for _ in ids), tuple(targets[r] for r in ids), (17.0, 14.0))


def test_leg_times_and_corridors_by_hand():
    events = [arrival(10, "r0", 0), arrival(40, "r0", 1), arrival(100, "r0", 2), arrival(5, "r1", 2)]
    states = [state(20, {"r0": (5.0, 7.1), "r1": (6.0, 0.9)}, {"r0": 1, "r1": 3}),    # own 1 above, own 2 below
              state(60, {"r0": (6.0, 0.8), "r1": (0.7, 4.0)}, {"r0": 2, "r1": 3}),    # a change below; r1 at an end
              state(70, {"r0": (7.0, 7.0), "r1": (6.0, 0.9)}, {"r0": 2, "r1": 3})]
    report = legs(events, states, PAPER)
    assert report.times == {(0, 1): [30.0], (1, 2): [60.0]}
    assert report.corridors == {("own 1", ABOVE): 1, ("own 2", BELOW): 2, ("change 1->2", BELOW): 1,
                                ("change 1->2", ABOVE): 1}
    assert report.corridor_share("change 1->2", BELOW) == 0.5
    assert legs(events, states, PAPER, start_s=50).times == {(1, 2): [60.0]}


def test_the_ends_of_the_block_are_no_corridor():
    corridor = corridor_finder(PAPER)
    assert corridor(0.7, 7.15) is None and corridor(11.3, 0.85) is None and corridor(6.0, 4.0) is None
    assert corridor(6.0, 7.15) == ABOVE and corridor(6.0, 0.85) == BELOW


def random_run_legs(seeds: tuple[int, ...], seconds: float):
    events, states = [], []

    def keep(key: str, msg) -> None:
        if isinstance(msg, wire.ArrivalEvent):
            events.append(msg)
        elif isinstance(msg, wire.WorldState):
            states.append(msg)

    reports = []
    for seed in seeds:
        events.clear()
        states.clear()
        run_inproc(PAPER, default_agents(6, "random", seed), seed, seconds, on_message=keep)
        reports.append(legs(events, states, PAPER, start_s=300.0))
    return reports


def test_random_robots_keep_own_legs_in_their_corridor_and_change_circuit_round_either_end_alike():
    reports = random_run_legs((2, 3), 2400.0)
    for report in reports:
        # the rule that went round the first wall in the map's list sent 7% of circuit 1's own legs below
        assert report.corridor_share("own 1", BELOW) == 0.0 and report.corridor_share("own 2", ABOVE) == 0.0
    ways = {key: sum(r.ways.get(key, 0) for r in reports) for key in reports[0].ways}
    down = ways[("change 1->2", BELOW)] / (ways[("change 1->2", BELOW)] + ways[("change 1->2", ABOVE)])
    up = ways[("change 2->1", ABOVE)] / (ways[("change 2->1", ABOVE)] + ways[("change 2->1", BELOW)])
    # mirrored, a change 1->2 below is a change 2->1 above; the old rule gave 0.61 against 0.14
    assert 0.15 < down < 0.85 and abs(down - up) < 0.2, ways


def test_each_delivery_is_paired_with_its_robots_last_pick_up_by_hand():
    events = [arrival(5, "r0", 2),                       # r0 picks up on circuit 2
              arrival(8, "r1", 1),                       # r1 delivers before any pick-up: left out
              arrival(10, "r0", 1),                      # a cross-delivery 2 -> 1, before the window
              arrival(20, "r1", 0), arrival(30, "r1", 1),   # r1: own 1 -> 1
              arrival(40, "r0", 3),                      # r0 still holds circuit 2's pick-up: own 2 -> 2
              arrival(50, "r0", 0), arrival(60, "r0", 3)]   # r0: cross 1 -> 2
    paired = [(picked, d.circuit, d.stamp_ns // S) for picked, d in deliveries_by_pickup(events, 15 * S)]
    assert paired == [(1, 1, 30), (2, 2, 40), (1, 2, 60)]
