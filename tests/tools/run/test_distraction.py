"""Distraction schedules, and in-process runs that take out and put back exactly the robots a schedule names."""
from __future__ import annotations

import math
import signal

import pytest
from hypothesis import given, settings, strategies as st

from tools.errors import InputError
from tools.run.distraction import (BACK, LEAVE, Distraction, ProcessDistractor, Timetable, robot_schedule, schedule,
                                   steps)
from tools.run.inproc import default_agents, run_inproc
from world import protocol as wire
from world.protocol.scenario import Scenario

IDS = [f"r{i}" for i in range(6)]


@settings(max_examples=200, deadline=None)
@given(rate=st.floats(0.5, 500.0), seconds=st.floats(0.1, 3000.0), sim=st.floats(1.0, 40000.0),
       seed=st.integers(0, 2**40), robots=st.integers(1, 6))
def test_a_schedule_is_seeded_per_robot_and_never_overlaps_a_robots_own_distractions(rate, seconds, sim, seed,
                                                                                    robots):
    ids = IDS[:robots]
    plan = schedule(ids, rate, seconds, sim, seed)
    assert plan == schedule(ids, rate, seconds, sim, seed)
    assert [d.leave_s for d in plan] == sorted(d.leave_s for d in plan)
    for rid in ids:
        own = [d for d in plan if d.robot_id == rid]
        assert own == robot_schedule(rid, rate, seconds, sim, seed)   # whoever else is in the run
        assert all(0 < d.leave_s < sim and math.isclose(d.back_s - d.leave_s, seconds) for d in own)
        assert all(a.back_s <= b.leave_s for a, b in zip(own, own[1:]))
    walk = steps(plan)
    assert sorted(s[0] for s in walk) == [s[0] for s in walk] and len(walk) == 2 * len(plan)


def test_the_rate_is_per_hour_of_work_and_another_seed_gives_another_schedule():
    hours, rate, seconds = 2000.0, 3.0, 600.0
    plan = robot_schedule("r0", rate, seconds, hours * 3600.0, seed=1)
    working_hours = hours - len(plan) * seconds / 3600.0
    assert len(plan) / working_hours == pytest.approx(rate, rel=0.05)
    assert robot_schedule("r0", rate, seconds, 36000.0, seed=2) != robot_schedule("r0", rate, seconds, 36000.0, 1)


@pytest.mark.parametrize("rate, seconds", [(0.0, 10.0), (1.0, 0.0), (-1.0, 5.0)])
def test_a_rate_or_duration_that_is_not_positive_is_input_error(rate, seconds):
    with pytest.raises(InputError, match="positive"):
        schedule(IDS, rate, seconds, 100.0, 0)


def test_the_timetable_hands_out_each_step_once_and_returns_first_at_one_instant():
    plan = schedule(IDS[:3], 60.0, 20.0, 600.0, seed=3)
    table = Timetable(plan)
    taken = []
    for stamp in range(0, 700 * 10**9, 10**8):
        taken += table.due(stamp)
    assert taken == steps(plan) and not table.pending() and table.due(10**15) == []
    same_instant = steps((plan[0], type(plan[0])("r5", plan[0].back_s, plan[0].back_s + 1.0)))
    assert [s[1] for s in same_instant if s[0] == round(plan[0].back_s * 1e9)] == [BACK, LEAVE]


def test_the_process_distractor_stops_and_continues_the_named_processes_as_the_world_removes_and_admits_them():
    plan = schedule(IDS[:2], 120.0, 30.0, 300.0, seed=4)
    sent: list = []
    distractor = ProcessDistractor(plan, lambda rid, sig: sent.append((rid, sig)))

    def world(rid: str, sig: int) -> None:   # a world that removes a stopped robot and admits a continued one
        sent.append((rid, sig))
        news.append((rid, sig == signal.SIGSTOP))

    news: list = []
    distractor.send = world
    for stamp in range(0, 301 * 10**9, 5 * 10**8):
        distractor.advance(stamp)
        while news:   # by the next state message, as Zenoh would bring them
            distractor.world_saw(*news.pop(0))
    want = [(rid, signal.SIGSTOP if step == LEAVE else signal.SIGCONT) for t, step, rid in steps(plan)
            if t <= 300 * 10**9]
    assert sent == want and len(want) >= 4
    still_out = sorted({d.robot_id for d in plan if d.back_s > 300.0})
    sent.clear()
    assert distractor.release(then=signal.SIGTERM) == still_out
    assert sent == [x for rid in still_out for x in ((rid, signal.SIGCONT), (rid, signal.SIGTERM))]
    distractor.advance(10**15)
    assert sent[2 * len(still_out):] == []   # closed: nothing more


def test_a_step_due_before_the_world_has_caught_up_waits_for_the_removal_or_the_admission():
    first, second = Distraction("r1", 10.0, 20.0), Distraction("r1", 20.5, 40.0)
    sent: list = []
    distractor = ProcessDistractor((first, second), lambda rid, sig: sent.append(sig))
    distractor.advance(25 * 10**9)
    assert sent == [signal.SIGSTOP]            # its return waits: the lease has not removed it yet
    distractor.world_saw("r1", removed=True)
    assert sent == [signal.SIGSTOP, signal.SIGCONT]   # back; the next leave waits for the world to admit it
    distractor.world_saw("r0", removed=False)
    assert len(sent) == 2
    distractor.world_saw("r1", removed=False)
    assert sent == [signal.SIGSTOP, signal.SIGCONT, signal.SIGSTOP]
    distractor.advance(50 * 10**9)
    assert len(sent) == 3   # the second return waits for the second removal
    distractor.world_saw("r1", removed=True)
    assert sent[-1] == signal.SIGCONT and [s for s, _ in distractor.done] == [LEAVE, BACK, LEAVE, BACK]


def _ticks(stamp_s: float, dt_ns: int) -> int:
    """The first tick boundary at or after a simulated time."""
    return -(-round(stamp_s * 1e9) // dt_ns)


def test_in_process_a_schedule_removes_and_readmits_exactly_the_robots_it_names_with_their_memory():
    scenario, seconds, seed = Scenario(), 400.0, 5
    plan = schedule(IDS[:3], 30.0, 40.0, seconds, seed)
    assert len(plan) >= 4 and len({d.robot_id for d in plan}) >= 2
    dt_ns = round(scenario.clock.dt * 1e9)
    seen, statuses = [], []

    def on_message(key: str, msg) -> None:
        if isinstance(msg, (wire.RemovalEvent, wire.JoinEvent)) and msg.stamp_ns > 0:
            seen.append((msg.stamp_ns, "leave" if isinstance(msg, wire.RemovalEvent) else "back", msg.robot_id))
        elif isinstance(msg, wire.AgentStatus):
            statuses.append(msg)

    result = run_inproc(scenario, default_agents(3, "vc", seed), seed, seconds, on_message=on_message,
                        distractions=plan)
    end_ns = round(seconds * 1e9)
    # removed at the boundary of the tick it is due (before that tick is stepped); back one tick after it is due
    want = [(_ticks(t / 1e9, dt_ns) * dt_ns + (dt_ns if step == BACK else 0), step, rid)
            for t, step, rid in steps(plan)]
    assert seen == [w for w in want if w[0] < end_ns]
    checked = 0
    for d in plan:
        if d.back_s < seconds - 1.0:
            before = [s for s in statuses if s.robot_id == d.robot_id and s.stamp_ns < d.leave_s * 1e9]
            after = [s for s in statuses if s.robot_id == d.robot_id and s.stamp_ns > d.back_s * 1e9]
            if before and after:   # the same agent: its count of decisions goes on, it does not start again
                assert after[0].decisions > before[-1].decisions > 0
                checked += 1
    assert checked >= 2
    assert sorted(result.agents) == IDS[:3]


def test_without_distractions_the_run_is_the_same_as_with_an_empty_schedule():
    scenario, seed = Scenario(), 2

    def record(**kw) -> list[bytes]:
        out: list[bytes] = []
        run_inproc(scenario, default_agents(2, "vc", seed), seed, 30.0, sink=lambda k, p: out.append(p), **kw)
        return out

    assert record() == record(distractions=()) != record(distractions=schedule(IDS[:2], 3600.0, 5.0, 30.0, seed))


def test_in_process_a_leave_due_in_the_same_tick_as_the_return_waits_until_the_robot_is_back_in_the_arena():
    plan = (Distraction("r1", 10.0, 20.03), Distraction("r1", 20.06, 30.0))
    seen = []

    def on_message(key: str, msg) -> None:
        if isinstance(msg, (wire.RemovalEvent, wire.JoinEvent)) and msg.stamp_ns > 0:
            seen.append((round(msg.stamp_ns / 1e8) / 10, type(msg).__name__))

    run_inproc(Scenario(), default_agents(2, "vc", 1), 1, 40.0, on_message=on_message, distractions=plan)
    assert seen == [(10.0, "RemovalEvent"), (20.2, "JoinEvent"), (20.2, "RemovalEvent"), (30.1, "JoinEvent")]
