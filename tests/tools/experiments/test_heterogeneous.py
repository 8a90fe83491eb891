"""Experiment `heterogeneous`: the calibration by mix of kinds, the exhaustive best static assignment, the removal
by kind, and a tiny end-to-end run through the engine that resumes without running anything twice."""
from __future__ import annotations

import json

import numpy as np
import pytest

from tests.processes import vchain
from tools.experiments.experiments import ExperimentOptions
from tools.experiments.heterogeneous import (IDS, best_assignment, calibration_specs, choose_of_kind, kinds_of,
                                             mix_name, phases)
from world.protocol.scenario import load, scenario_path

HETERO = load("heterogeneous")
KINDS = kinds_of(HETERO)
FAST, SLOW = ("r0", "r1", "r2"), ("r3", "r4", "r5")



def options(tmp_path, **kw) -> ExperimentOptions:
    return ExperimentOptions(name="heterogeneous", trials=2, out=tmp_path, time_scale=0.002,
                             scenario=scenario_path("heterogeneous"), **kw)


def test_the_kinds_of_the_packaged_scenario():
    assert KINDS == {**dict.fromkeys(FAST, "fast"), **dict.fromkeys(SLOW, "slow")}
    assert mix_name({"fast": 2, "slow": 0}) == "2fast" and mix_name({"fast": 0, "slow": 0}) == "none"


def test_calibration_covers_every_mix_of_kinds_on_circuit_1_once_per_trial(tmp_path):
    calibrate = phases(options(tmp_path))[0]
    specs, _ = calibration_specs(calibrate, options(tmp_path))
    assert len(specs) == 16 * 2 and len({s.group for s in specs}) == 16
    one = next(s for s in specs if s.group == "c1-1fast+2slow" and s.trial == 1)
    assert one.circuits == (1, 2, 2, 1, 1, 2) and one.controller == "static"
    assert len({s.seed for s in specs}) == len(specs)   # every trial its own seed


def table(fast_rate: float, slow_rate: float) -> dict:
    """c(n, mix) as if each robot delivered at its kind's rate, whatever the others do; circuit 1 counts double."""
    rates = {}
    for f in range(4):
        for s in range(4):
            rates[mix_name({"fast": f, "slow": s})] = f * fast_rate + s * slow_rate
    return {1: dict(rates), 2: dict(rates)}


def test_the_best_static_assignment_is_searched_over_which_robot_serves_where():
    best = best_assignment(table(1.0, 0.5), KINDS, HETERO)
    assert best["evaluated"] == 64 and best["circuits"] == [1] * 6   # weights 10:1 and no interference: all high
    # a crowded high-value circuit: only one robot pays there, so the fast one goes; its calibration says which
    c = table(1.0, 0.5)
    c[1] = {m: (2.0 if m == "1fast" else 0.1) for m in c[1]}
    best = best_assignment(c, KINDS, HETERO)
    assert best["high_mix"] == "1fast" and best["circuits"] == [1, 2, 2, 2, 2, 2]
    assert best["performance"] == pytest.approx(10 * 2.0 + 2 * 1.0 + 3 * 0.5)


def test_an_assignment_without_calibrated_rates_is_left_out():
    c = table(1.0, 0.5)
    del c[1]["3fast+3slow"]
    best = best_assignment(c, KINDS, HETERO)
    assert best["evaluated"] == 63 and "3fast+3slow | none" in best["missing"]


def result_with(greedy: dict[str, int], q_high: dict[str, float]) -> dict:
    return {"high_circuit": 1, "spec": {"robot_ids": list(IDS)},
            "dedicated": {r: {"greedy_circuit": greedy[r], "q_source": {"1": q_high[r], "2": 0.0}} for r in IDS}}


def test_a_breakdown_removes_a_robot_of_its_kind_dedicated_to_high_else_the_one_leaning_most_that_way():
    greedy = {"r0": 2, "r1": 1, "r2": 2, "r3": 2, "r4": 2, "r5": 2}
    q = {"r0": -1.0, "r1": 1.0, "r2": -2.0, "r3": -0.5, "r4": -0.1, "r5": -3.0}
    rng = np.random.default_rng(0)
    assert choose_of_kind(result_with(greedy, q), "fast", KINDS, rng)[0] == "r1"
    robot, why = choose_of_kind(result_with(greedy, q), "slow", KINDS, rng)
    assert robot == "r4" and why.startswith("no vacancy")


def test_a_scenario_without_kinds_is_one_line_and_status_2(tmp_path):
    result = vchain("experiment", "heterogeneous", "--scenario", "paper", "--time-scale", "tiny", "--trials", "1",
                    "--out", str(tmp_path), "--jobs", "1", timeout=300.0)
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 2 and len(lines) == 1 and "needs robot kinds" in lines[0], result.stderr


def test_tiny_end_to_end_through_the_engine_and_resumed(tmp_path):
    out = tmp_path / "exp"
    args = ("experiment", "heterogeneous", "--time-scale", "tiny", "--trials", "2", "--jobs", "1", "--seed", "3",
            "--out", str(out))
    result = vchain(*args, timeout=300.0)
    assert result.returncode == 0, result.stderr[-3000:]
    root = out / "heterogeneous"
    groups = {p.parent.parent.name for p in (root / "calibrate").glob("*/trial-001/result.json")}
    assert len(groups) == 16
    agg = json.loads((root / "aggregate.json").read_text())
    static = json.loads((root / "initial" / "static" / "trial-000" / "result.json").read_text())
    assert static["spec"]["circuits"] == agg["best_static"]["circuits"] and agg["best_static"]["evaluated"] == 64
    for kind, ids in (("fast", FAST), ("slow", SLOW)):
        for i in range(2):
            vc = json.loads((root / f"{kind}-down" / "vc" / f"trial-{i:03d}" / "result.json").read_text())
            assert vc["spec"]["removed"] in ids and len(vc["spec"]["robot_ids"]) == 5
            assert vc["spec"]["qtables_in"].endswith(f"initial/vc/trial-{i:03d}/qtables")
    assert set(agg["initial"]["tests"]) == {"kind_on_high_vc", "kind_on_high_random", "vc_vs_random", "vc_vs_static"}
    assert agg["breakdown_tests"]["kinds"] == ["fast", "slow"]
    report = (out / "report.md").read_text()
    for question in ("Which kind ends up on the high-value circuit?", "best static heterogeneous allocation",
                     "The vacancy chain when a robot of each kind breaks down", "--seed 3"):
        assert question in report
    assert (out / "figures" / "heterogeneous.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # resume: nothing runs again
    stamps = {p: p.stat().st_mtime_ns for p in root.glob("*/*/trial-*/result.json")}
    again = vchain(*args, "--resume", timeout=300.0)
    assert again.returncode == 0, again.stderr[-3000:]
    assert {p: p.stat().st_mtime_ns for p in root.glob("*/*/trial-*/result.json")} == stamps
