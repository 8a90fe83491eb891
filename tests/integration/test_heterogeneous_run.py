"""`vchain run --scenario heterogeneous` over Zenoh and in-process: the slow kind really is slow in the recording."""
from __future__ import annotations

import math

from tools.recording.reader import read_run

from ..processes import assert_one_line_error
from .conftest import vchain

FAST, SLOW = ("r0", "r1", "r2"), ("r3", "r4", "r5")


def top_speeds(recording) -> dict[str, float]:
    """Each robot's highest speed between two recorded world states (the true poses, every 0.5 s)."""
    run = read_run(recording, states=True)
    last: dict[str, tuple[float, float, float]] = {}
    top = dict.fromkeys(run.robots, 0.0)
    for state in run.states:
        t = state.stamp_ns / 1e9
        for robot_id, (x, y, _) in zip(state.robot_ids, state.poses):
            if robot_id in last and t > last[robot_id][0]:
                t0, x0, y0 = last[robot_id]
                top[robot_id] = max(top[robot_id], math.hypot(x - x0, y - y0) / (t - t0))
            last[robot_id] = (t, x, y)
    return top


def run_dir(tmp_path, name: str, *extra: str):
    out = tmp_path / name
    vchain("run", "--scenario", "heterogeneous", "--sim-seconds", "60", "--seed", "2", "--out", str(out),
           "--namespace", "test_het", *extra, check=True)
    (directory,) = out.iterdir()
    return directory


def test_fast_and_slow_robots_move_at_their_kinds_speeds_over_zenoh_and_in_process(tmp_path):
    for recording in (run_dir(tmp_path, "zenoh") / "run.mcap", run_dir(tmp_path, "inproc", "--transport",
                                                                        "inproc") / "run.mcap"):
        top = top_speeds(recording)
        assert all(0.45 <= top[r] <= 0.55 for r in FAST), top     # the paper's 0.5 m/s
        assert all(0.2 <= top[r] <= 0.3 for r in SLOW), top       # the slow kind's 0.25 m/s
        # what the robots were told of the world: not their kinds
        assert "robot_kinds" not in read_run(recording).config.scenario


def test_a_kind_naming_a_robot_the_run_does_not_have_is_one_line(tmp_path):
    result = vchain("run", "--scenario", "heterogeneous", "--robots", "4", "--out", str(tmp_path), timeout=30)
    assert_one_line_error(result, "robot_kinds[1].ids: r4 is not one of the run's 4 robots")
