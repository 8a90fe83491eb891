"""`vchain run --distraction-rate`: over Zenoh (SIGSTOP and SIGCONT to real agent processes) and in-process, the
recording holds the world's removal and admission of exactly the robots the schedule names, as the same agents."""
from __future__ import annotations

import time
import uuid
from pathlib import Path

import pytest

from tools.recording.reader import read_recording
from tools.run.distraction import BACK, LEAVE, schedule, steps
from world import protocol as wire

from .conftest import vchain

pytestmark = pytest.mark.integration

IDS = ["r0", "r1", "r2"]
SEED, RATE, SECONDS, SIM = 5, 30.0, 40.0, 370.0   # seven distractions; r1 is still out at the end
LEAVE_LAG_S = 5.0    # simulated: lockstep waits for the stopped agent until its 1 s lease ends, then goes on
BACK_LAG_S = 60.0    # simulated: the continued agent's session reconnects (Zenoh's back-off), at tens of x real time


def _run(tmp_path: Path, transport: str, *extra) -> tuple[Path, str, float]:
    out = tmp_path / transport
    started = time.monotonic()
    result = vchain("run", "--transport", transport, "--robots", "3", "--seed", SEED, "--sim-seconds", SIM,
                    "--distraction-rate", RATE, "--distraction-seconds", SECONDS, "--out", out,
                    "--namespace", f"dis_{uuid.uuid4().hex[:8]}", *extra, timeout=300, check=True)
    return next(out.glob("*/run.mcap")), result.stderr, time.monotonic() - started


def _read(path: Path) -> tuple[list[tuple[float, str, str]], list[wire.AgentStatus]]:
    """The world's removals and later admissions as (simulated s, LEAVE or BACK, robot), and the robots' statuses."""
    changes, statuses = [], []
    for topic, _, payload in read_recording(path):
        if not topic.startswith("/") and ("/world/event/" in topic or topic.endswith("/status")):   # raw
            msg = wire.decode(payload)
            if isinstance(msg, wire.RemovalEvent):
                changes.append((msg.stamp_ns / 1e9, LEAVE, msg.robot_id))
            elif isinstance(msg, wire.JoinEvent) and msg.stamp_ns > 0:
                changes.append((msg.stamp_ns / 1e9, BACK, msg.robot_id))
            elif isinstance(msg, wire.AgentStatus):
                statuses.append(msg)
    return changes, statuses


def _decisions_go_on(statuses: list[wire.AgentStatus], robot: str, left: float, back: float) -> bool | None:
    before = [s.decisions for s in statuses if s.robot_id == robot and s.stamp_ns < left * 1e9]
    after = [s.decisions for s in statuses if s.robot_id == robot and s.stamp_ns > back * 1e9]
    return None if not (before and after) else after[0] > before[-1] > 0


@pytest.fixture(scope="module")
def plan():
    plan = schedule(IDS, RATE, SECONDS, SIM, SEED)
    assert len(plan) == 7 and plan[-1].robot_id == "r1" and plan[-1].back_s > SIM
    return plan


def test_over_zenoh_sigstop_removes_and_sigcont_readmits_exactly_the_scheduled_robots(tmp_path, plan):
    path, stderr, wall = _run(tmp_path, "zenoh")
    changes, statuses = _read(path)
    print(f"{wall:.1f} s wall; world's changes: {changes}")
    assert f"{len(plan)} distraction(s) of 40 simulated s scheduled: r1 at 24.5 s" in stderr
    wanted = [(t / 1e9, step, rid) for t, step, rid in steps(plan) if t / 1e9 < SIM]
    for robot in IDS:   # robot by robot: one's late return may come after another's leave
        got = [(t, step) for t, step, rid in changes if rid == robot]
        due = [(t, step) for t, step, rid in wanted if rid == robot]
        assert [step for _, step in got] == [step for _, step in due], (robot, changes)
        admitted = 0.0   # a leave that comes due while the robot is still rejoining waits for its admission
        for (t, step), (at, _) in zip(got, due):
            start = max(at, admitted) if step == LEAVE else at
            assert start <= t <= start + (LEAVE_LAG_S if step == LEAVE else BACK_LAG_S), (robot, t, step, at)
            admitted = t if step == BACK else admitted
    assert len(changes) == len(wanted)
    memory = [_decisions_go_on(statuses, d.robot_id, d.leave_s, d.back_s) for d in plan if d.back_s < SIM]
    assert all(m is not False for m in memory) and memory.count(True) >= 2, memory
    assert wall < 120   # r1, stopped at the end, was continued and stopped at once, not after a grace period


def test_a_secure_run_is_distracted_too_and_a_leave_due_before_the_return_was_admitted_waits_for_it(tmp_path):
    plan = schedule(["r0", "r1"], 60.0, 20.0, 150.0, 1)
    assert [d.robot_id for d in plan] == ["r1", "r1"] and plan[1].leave_s - plan[0].back_s < 1.0
    out = tmp_path / "secure"
    vchain("run", "--secure", "--robots", "2", "--seed", "1", "--sim-seconds", "150", "--distraction-rate", "60",
           "--distraction-seconds", "20", "--out", out, timeout=300, check=True)
    changes, _ = _read(next(out.glob("*/run.mcap")))
    assert [(step, rid) for _, step, rid in changes] == [(LEAVE, "r1"), (BACK, "r1"), (LEAVE, "r1"), (BACK, "r1")]
    assert all(t >= due / 1e9 for (t, _, _), (due, _, _) in zip(changes, steps(plan)))


def test_in_process_the_same_seed_gives_the_same_removals_and_admissions_at_their_ticks(tmp_path, plan):
    path, stderr, _ = _run(tmp_path, "inproc")
    changes, statuses = _read(path)
    assert f"{len(plan)} distraction(s) of 40 simulated s scheduled: r1 at 24.5 s" in stderr
    dt = 0.1
    wanted = [(step, rid) for t, step, rid in steps(plan) if t / 1e9 < SIM]
    assert [(step, rid) for _, step, rid in changes] == wanted
    for (t, _, _), (due, _, _) in zip(changes, steps(plan)):
        assert due / 1e9 <= t <= due / 1e9 + 2 * dt + 1e-9
    memory = [_decisions_go_on(statuses, d.robot_id, d.leave_s, d.back_s) for d in plan if d.back_s < SIM]
    assert all(m is not False for m in memory) and memory.count(True) >= 2, memory


def test_distraction_seconds_without_a_rate_is_one_line_and_status_2(tmp_path):
    from tests.processes import assert_one_line_error

    result = vchain("run", "--transport", "inproc", "--distraction-seconds", "5", "--out", tmp_path)
    assert_one_line_error(result, "--distraction-seconds and --distraction-seed need --distraction-rate")
    result = vchain("run", "--transport", "inproc", "--distraction-rate", "0", "--out", tmp_path)
    assert_one_line_error(result, "--distraction-rate")


def test_a_trial_over_zenoh_is_distracted_on_its_specs_schedule_not_on_its_own_seed(tmp_path):
    from tools.experiments.trials import TrialSpec, distractions_of, load_events, run_trial

    spec = TrialSpec(experiment="distraction", group="random", trial=0, seed=11, robot_ids=tuple(IDS),
                     controller="random", sim_seconds=200.0, stable_start=20.0, out_dir=tmp_path / "trial",
                     transport="zenoh", distraction=(40.0, 30.0, SEED))
    plan = distractions_of(spec)
    assert plan != schedule(IDS, 40.0, 30.0, 200.0, spec.seed) and len(plan) >= 3
    result = run_trial(spec)
    assert result["spec"]["distraction"] == [40.0, 30.0, SEED]
    removals = [(e.stamp_ns / 1e9, e.robot_id) for e in load_events(tmp_path / "trial")
                if isinstance(e, wire.RemovalEvent)]
    assert [r for _, r in removals] == [d.robot_id for d in plan]
    assert all(d.leave_s <= t <= d.leave_s + LEAVE_LAG_S for (t, _), d in zip(removals, plan))
