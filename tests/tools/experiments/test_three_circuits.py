"""Experiment `three-circuits`: the vacancy chain up the value order on hand-made events, the calibration's
allocations and the best static group, its usage errors, and a tiny run through the engine that resumes."""
from __future__ import annotations

import json

import pytest

from tests.processes import vchain
from tools.experiments.calibrate import allocations
from tools.experiments.experiments import ExperimentOptions
from tools.experiments.three_circuits import allocation_circuits, calibration_specs, phases, vacancy_chain
from world import protocol as wire
from world.protocol.scenario import scenario_path

S = 1_000_000_000
HIGH, MIDDLE, LOW = 1, 2, 3   # three-circuits.toml: 17, 15.5, 14
END, KEEP = 500.0, 60.0       # simulated s: the trial's end, how long a move must be kept


def arrivals(robot: str, circuit: int, start: float, n: int, every: float = 10.0) -> list:
    return [wire.ArrivalEvent(int((start + k * every) * S), robot, 2 * circuit - 2 + k % 2, circuit, k % 2 == 1,
                              1.0) for k in range(n)]


def world(*parts) -> list:
    """r0 on high, r1 on middle, r2 and r3 on low for their first four targets, then the given arrivals; the trial
    ends at END."""
    head = [wire.ValuesEvent(0, (17.0, 15.5, 14.0))] + [wire.JoinEvent(0, r, (0.0, 0.0, 0.0))
                                                       for r in ("r0", "r1", "r2", "r3")]
    start = [*arrivals("r0", HIGH, 1.0, 4), *arrivals("r1", MIDDLE, 2.0, 4), *arrivals("r2", LOW, 3.0, 4),
             *arrivals("r3", LOW, 4.0, 4)]
    finish = wire.RunEvent(int(END * S), "finish", ("r0", "r1", "r2", "r3"), 0)
    return head + sorted(start + [e for p in parts for e in p], key=lambda e: e.stamp_ns) + [finish]


def test_middle_fills_high_then_low_fills_middle_is_a_chain_of_length_2():
    chain = vacancy_chain(world(arrivals("r1", HIGH, 100.0, 6), arrivals("r2", MIDDLE, 200.0, 6)), KEEP)
    assert chain["length"] == 2 and chain["from"] == "middle"
    assert [(k["robot"], k["from_rank"], k["to_rank"]) for k in chain["links"]] == [("r1", "middle", "high"),
                                                                                    ("r2", "low", "middle")]
    assert chain["links"][0]["t"] == 100.0 and chain["links"][1]["t"] == 200.0


def test_nobody_moving_is_no_chain():
    chain = vacancy_chain(world(arrivals("r0", HIGH, 100.0, 6), arrivals("r1", MIDDLE, 100.0, 6)), KEEP)
    assert chain == {"length": 0, "from": None, "links": []}


def test_low_filling_high_is_a_chain_of_length_1_and_a_refill_before_the_vacancy_is_none():
    direct = vacancy_chain(world(arrivals("r2", HIGH, 100.0, 6)), KEEP)
    assert direct["length"] == 1 and direct["from"] == "low"
    # r3 crowds the middle before r1 leaves it: the middle had no vacancy then
    early = vacancy_chain(world(arrivals("r3", MIDDLE, 50.0, 6), arrivals("r1", HIGH, 150.0, 6)), KEEP)
    assert early["length"] == 1 and early["links"][0]["robot"] == "r1"


def test_a_move_undone_within_the_keep_window_or_too_late_to_tell_filled_nothing():
    back = vacancy_chain(world(arrivals("r1", HIGH, 100.0, 3), arrivals("r1", MIDDLE, 130.0, 6)), KEEP)
    assert back["length"] == 0
    late = vacancy_chain(world(arrivals("r1", HIGH, END - KEEP / 2, 3)), KEEP)
    assert late["length"] == 0
    assert vacancy_chain(world(arrivals("r1", HIGH, END - KEEP, 3)), KEEP)["length"] == 1


def options(tmp_path) -> ExperimentOptions:
    return ExperimentOptions(name="three-circuits", trials=2, out=tmp_path, time_scale=0.002,
                             scenario=scenario_path("three-circuits"))


def test_the_calibration_runs_vchain_calibrates_allocations_of_nine_robots_once_per_trial(tmp_path):
    calibrate = phases(options(tmp_path))[0]
    specs, _ = calibration_specs(calibrate, options(tmp_path))
    assert len(specs) == len(allocations(9, 3)) * 2 == 36
    one = next(s for s in specs if s.group == "static-2-4-3" and s.trial == 1)
    assert one.circuits == (1, 1, 2, 2, 2, 2, 3, 3, 3) and one.controller == "static"
    assert len({s.seed for s in specs}) == len(specs)


def test_the_static_group_serves_the_best_composition_most_valuable_circuit_first():
    assert allocation_circuits({"best": "4:3:2", "order": [2, 3, 1]}) == (2, 2, 2, 2, 3, 3, 3, 1, 1)



@pytest.mark.parametrize("args, fragment", [
    (["--scenario", "paper"], "needs three circuits or more"),
    (["--transport", "zenoh"], "run in-process only"),
])
def test_bad_input_is_one_line_and_status_2(tmp_path, args, fragment):
    result = vchain("experiment", "three-circuits", *args, "--time-scale", "tiny", "--trials", "1", "--out",
                    str(tmp_path), "--jobs", "1", timeout=300.0)
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 2 and len(lines) == 1 and fragment in lines[0], result.stderr


def test_tiny_end_to_end_through_the_engine_and_resumed(tmp_path):
    out = tmp_path / "exp"
    args = ("experiment", "three-circuits", "--time-scale", "tiny", "--trials", "2", "--jobs", "1", "--seed", "3",
            "--out", str(out))
    result = vchain(*args, timeout=300.0)
    assert result.returncode == 0, result.stderr[-3000:]
    root = out / "three-circuits"
    groups = {p.parent.parent.name for p in (root / "calibrate").glob("*/trial-001/result.json")}
    assert len(groups) == len(allocations(9, 3))
    agg = json.loads((root / "aggregate.json").read_text())
    static = json.loads((root / "initial" / "static" / "trial-000" / "result.json").read_text())
    assert static["spec"]["circuits"] == list(allocation_circuits(agg["best_static"]))
    for i in range(2):
        vc = json.loads((root / "high-down" / "vc" / f"trial-{i:03d}" / "result.json").read_text())
        assert vc["spec"]["removed"] not in vc["spec"]["robot_ids"] and len(vc["spec"]["robot_ids"]) == 8
        assert vc["spec"]["qtables_in"].endswith(f"initial/vc/trial-{i:03d}/qtables")
    assert set(agg["initial"]["tests"]) >= {"best_state_vs_random", "mode_vs_t", "vc_vs_random", "vc_vs_static",
                                            "vc_vs_predicted"}
    assert [len(agg["breakdown"]["rows"][g]) for g in ("vc", "random")] == [2, 2]
    assert set(agg["breakdown"]["tests"]) == {"high_vs_open", "change", "filled", "chain", "vc_vs_random",
                                              "vc_vs_predicted"}
    assert len(agg["breakdown"]["changes"]) == len(agg["breakdown"]["tests"]["change"]) == 3
    report = (out / "report.md").read_text()
    for heading in ("Which composition do the learners spend most time in?",
                    "Performance against random and the best static allocation",
                    "a vacancy chain through the middle circuit?", "| change of robots, learning |",
                    "| c(2, m) |", "--seed 3"):
        assert heading in report
    # the report's head says how each phase ran, and holds none of the paper's empty tables
    for phase in ("calibrate", "initial", "high-down"):
        assert f"| three-circuits/{phase} | `vchain experiment three-circuits" in report
    assert "Verdicts at a glance" not in report and "Completion frequencies" not in report
    assert (out / "figures" / "three-circuits.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    stamps = {p: p.stat().st_mtime_ns for p in root.glob("*/*/trial-*/result.json")}
    again = vchain(*args, "--resume", timeout=300.0)
    assert again.returncode == 0, again.stderr[-3000:]
    assert {p: p.stat().st_mtime_ns for p in root.glob("*/*/trial-*/result.json")} == stamps
