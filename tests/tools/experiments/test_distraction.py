"""Experiment `distraction`: the fill-and-unwind analysis on hand-made events, and a tiny run end to end."""
from __future__ import annotations

import json
import subprocess
import sys

import pytest

from tools.experiments.distraction import absences, away_profile
from tools.experiments.trials import TrialSpec, distractions_of, load_events
from world import protocol as wire

S = 1_000_000_000


def _arrivals(robot: str, circuit: int, start: float, n: int, every: float = 10.0) -> list:
    return [wire.ArrivalEvent(int((start + k * every) * S), robot, 2 * circuit - 2 + k % 2, circuit, k % 2 == 1,
                              1.0) for k in range(n)]


def _world(*parts) -> list:
    """Joins of r0-r2 at 0, values 17/14 (circuit 1 high), then the given events in time order."""
    head = [wire.JoinEvent(0, r, (0.0, 0.0, 0.0)) for r in ("r0", "r1", "r2")]
    head.append(wire.ValuesEvent(0, (17.0, 14.0)))
    return head + sorted((e for p in parts for e in p), key=lambda e: e.stamp_ns)


def test_a_low_value_robot_fills_the_slot_and_goes_back_when_the_distracted_robot_returns():
    events = _world(_arrivals("r0", 1, 1.0, 4), _arrivals("r1", 2, 2.0, 4), _arrivals("r1", 1, 100.0, 4),
                    [wire.RemovalEvent(int(60 * S), "r0", "liveliness lost"), wire.JoinEvent(int(200 * S), "r0",
                                                                                             (0.0, 0.0, 0.0))],
                    _arrivals("r0", 1, 210.0, 4), _arrivals("r1", 2, 220.0, 4))
    (a,) = absences(events, window_s=120.0)
    assert (a.robot, a.left, a.back, a.circuit, a.high) == ("r0", 60.0, 200.0, 1, True)
    assert (a.filler, a.filled_after) == ("r1", 40.0)
    assert (a.settled_on, a.filler_left, a.outcome) == (1, "after return", "filler went back")


def test_when_the_filler_stays_the_returner_moves_and_an_unfilled_slot_is_not_filled():
    moved = _world(_arrivals("r0", 1, 1.0, 4), _arrivals("r1", 2, 2.0, 4), _arrivals("r1", 1, 100.0, 12),
                   [wire.RemovalEvent(int(60 * S), "r0", "x"), wire.JoinEvent(int(200 * S), "r0", (0.0, 0.0, 0.0))],
                   _arrivals("r0", 2, 205.0, 4))
    assert absences(moved, 120.0)[0].outcome == "returner moved"
    alone = _world(_arrivals("r0", 1, 1.0, 4), _arrivals("r1", 2, 2.0, 30),
                   [wire.RemovalEvent(int(60 * S), "r0", "x")])
    (a,) = absences(alone, 120.0)
    assert (a.filler, a.back, a.outcome) == (None, None, "not filled")


def test_time_away_and_the_performance_with_none_and_some_away():
    events = _world([wire.RemovalEvent(30 * S, "r2", "x"), wire.JoinEvent(90 * S, "r2", (0.0, 0.0, 0.0)),
                     wire.ArrivalEvent(10 * S, "r0", 1, 1, True, 1.0), wire.ArrivalEvent(40 * S, "r1", 3, 2, True, 1.0),
                     wire.RunEvent(120 * S, "finish", ("r0", "r1", "r2"), 0)])
    profile = away_profile(events, start_s=0.0)
    assert profile["seconds_away"] == {"0": 60.0, "1": 60.0}
    assert profile["per_min"] == {"none away": 10.0, "some away": 1.0}


def _vchain(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "tools", *args], capture_output=True, text=True, timeout=300,
                          stdin=subprocess.DEVNULL)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    out = tmp_path_factory.mktemp("distraction") / "exp"
    for name in ("initial", "distraction"):
        result = _vchain("experiment", name, "--trials", "2", "--jobs", "1", "--time-scale", "tiny", "--out",
                         str(out), "--seed", "3")
        assert result.returncode == 0, result.stderr[-3000:]
    return out


def _removals(events) -> list[tuple[int, str]]:
    return [(e.stamp_ns, e.robot_id) for e in events if isinstance(e, wire.RemovalEvent)]


def test_tiny_end_to_end_every_group_of_a_trial_is_distracted_on_the_same_schedule(tiny):
    dt = 100_000_000
    schedules = set()
    for trial in ("trial-000", "trial-001"):
        seen = []
        for group in ("vc", "random", "static"):
            result = json.loads((tiny / "distraction" / group / trial / "result.json").read_text())
            plan = distractions_of(TrialSpec.from_json(result["spec"]))
            schedules.add(tuple(result["spec"]["distraction"]))
            removals = _removals(load_events(tiny / "distraction" / group / trial))
            assert removals == [(-(-round(d.leave_s * S) // dt) * dt, d.robot_id) for d in plan]
            seen.append(removals)
        assert len(seen[0]) >= 3 and seen[0] == seen[1] == seen[2]
    assert len(schedules) == 2   # one per trial, shared by its groups
    initial = json.loads((tiny / "initial" / "vc" / "trial-000" / "result.json").read_text())
    assert "distraction" not in initial["spec"]


def test_tiny_end_to_end_the_report_has_the_section_and_resume_runs_nothing(tiny):
    report = (tiny / "report.md").read_text()
    assert "## ext. Distractions" in report and "ext.-a" in report and "who fills a distracted robot's slot" in report
    agg = json.loads((tiny / "aggregate.json").read_text())["experiments"]["distraction"]
    groups = agg["distraction"]["groups"]
    assert set(groups) == {"vc", "random", "static"}
    removals = sum(len(_removals(load_events(tiny / "distraction" / "vc" / t))) for t in ("trial-000", "trial-001"))
    assert groups["vc"]["absences"] == removals > 0
    assert (tiny / "figures" / "distraction-performance.png").is_file()
    result_file = tiny / "distraction" / "static" / "trial-001" / "result.json"
    stamp = result_file.stat().st_mtime_ns
    again = _vchain("experiment", "distraction", "--trials", "2", "--time-scale", "tiny", "--out", str(tiny),
                    "--seed", "3", "--resume")
    assert again.returncode == 0, again.stderr[-2000:]
    assert result_file.stat().st_mtime_ns == stamp
    other = _vchain("experiment", "distraction", "--trials", "2", "--time-scale", "tiny", "--out", str(tiny),
                    "--seed", "3", "--resume", "--distraction-seconds", "900")
    assert other.returncode == 2 and "other settings" in other.stderr


def test_a_rate_that_is_not_positive_is_one_line_and_status_2(tmp_path):
    result = _vchain("experiment", "distraction", "--distraction-rate", "0", "--out", str(tmp_path))
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 2 and len(lines) == 1 and "--distraction-rate" in lines[0], result.stderr
