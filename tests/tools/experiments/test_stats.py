"""The paper's statistics: Equation 5, the t-test verdicts, the claims' wiring, c(n, m) and the best static split."""
from __future__ import annotations

import numpy as np
import pytest

from tools.experiments import stats
from tools.experiments.allocation import (best_static, circuit_segments, completion_table, lasting_moves,
                                          load_calibration, occupancy)
from world.protocol import ArrivalEvent, JoinEvent, RunEvent, ValuesEvent

S = 1_000_000_000


# ---------------------------------------------------------------- Equation 5
def test_equation5_six_robots_is_table_1s_T_row():
    assert [round(t, 1) for t in stats.equation5(6)] == pytest.approx([1.6, 9.4, 23.4, 31.2, 23.4, 9.4, 1.6])
    assert sum(stats.equation5(6)) == pytest.approx(100.0)


def test_equation5_five_robots_is_table_2s_T_row():
    # 31.25 is printed 31.2 in Table 1 but 31.3 in Table 2: compare within half a printed digit.
    assert stats.equation5(5) == pytest.approx([3.1, 15.6, 31.3, 31.3, 15.6, 3.1], abs=0.051)
    assert stats.equation5(5)[2] == 31.25


def test_hard_coded_paper_T_rows_match_equation5():
    for exp in ("initial", "vacancy"):
        table = stats.PAPER_TABLES[exp]
        assert table["T"] == pytest.approx(stats.equation5(table["robots"]), abs=0.051)


# ---------------------------------------------------------------- tests and verdicts
def test_welch_finds_a_large_known_difference():
    rng = np.random.default_rng(1)
    high, low = rng.normal(40.0, 5.0, 20), rng.normal(30.0, 5.0, 20)
    test = stats.welch(high, low)
    assert test["p"] < 1e-4
    assert stats.judge(test, "greater") == "reproduced"
    assert stats.judge(test, "less") == "not reproduced"
    assert stats.judge(test, "same") == "not reproduced"


def test_welch_on_identical_distributions_finds_no_difference():
    sample = np.random.default_rng(2).normal(30.0, 5.0, 20)
    test = stats.welch(sample, sample[::-1])       # the same values: t = 0, p = 1
    assert test["p"] == pytest.approx(1.0)
    assert stats.judge(test, "same") == "reproduced"
    assert stats.judge(test, "greater") == "not reproduced"


def test_paired_test_sees_a_consistent_within_trial_difference():
    base = np.random.default_rng(3).normal(30.0, 10.0, 10)
    test = stats.paired(base + 1.0 + np.linspace(-0.1, 0.1, 10), base)
    assert test["test"] == "paired t-test" and test["p"] < 1e-6
    assert stats.judge(test, "greater") == "reproduced"
    assert stats.welch(base + 1.0, base)["p"] > 0.5     # hidden in the between-trial spread without pairing


def test_too_few_trials_or_no_variance_is_inconclusive():
    assert stats.judge(stats.welch([1.0], [2.0, 3.0]), "greater") == "inconclusive"
    assert stats.judge(stats.welch([5.0, 5.0], [5.0, 5.0]), "same") == "inconclusive"


def test_one_sample_against_T():
    test = stats.one_sample([33.0, 34.0, 33.5, 34.5], 31.25)
    assert stats.judge(test, "different") == "reproduced"


def test_composite_rules():
    assert stats.combine(["reproduced", "reproduced"]) == "reproduced"
    assert stats.combine(["reproduced", "not reproduced"]) == "not reproduced"
    assert stats.combine(["reproduced", "inconclusive"]) == "inconclusive"
    assert stats.combine(["not reproduced", "reproduced"], mode="any") == "reproduced"


def test_the_papers_own_tables_do_not_support_two_of_its_claims():
    checks = {r["id"]: r["verdict"] for r in stats.paper_self_check()}
    assert checks["6.1-a"] == "reproduced" and checks["6.2-a"] == "reproduced"
    assert checks["6.4-a/3:2"] == "not reproduced"    # 48.7 +- 6.1 vs 46.2 +- 8.6: p ~ 0.3
    assert checks["6.4-c/2:3"] == "not reproduced"    # 30.3 +- 5.2 vs 31.0 +- 2.2: p ~ 0.6


# ---------------------------------------------------------------- claims on synthetic trials
def fake_result(trial: int, robots: int, percent: dict[str, float], perf: float, group: str = "vc",
                early: float | None = None) -> dict:
    summary = {"state_percent": percent, "performance_per_min": perf}
    return {"spec": {"robot_ids": [f"r{i}" for i in range(robots)], "trial": trial, "group": group},
            "stable": summary, "convergence": {"state_percent": percent, "performance_per_min": perf},
            "windows": {"early": {"state_percent": percent, "performance_per_min": early or perf}}}


def test_initial_claims_on_synthetic_trials():
    rng = np.random.default_rng(4)
    A, R = [], []
    for i in range(20):
        a33 = 45 + rng.normal(0, 3)
        A.append(fake_result(i, 6, {"2:4": 20, "3:3": a33, "4:2": 80 - a33 - 5, "5:1": 5}, 50 + rng.normal(0, 2)))
        t = stats.equation5(6)
        R.append(fake_result(i, 6, dict(zip(stats.state_names(6), t + rng.normal(0, 0.5, 7))), 30 + rng.normal(0, 2),
                             "random"))
    claims = {c["id"]: c for c in stats.claims_for("initial", {"initial": {"vc": A, "random": R}})}
    assert claims["6.1-a"]["verdict"] == "reproduced"
    assert claims["6.1-b"]["verdict"] == "reproduced"
    assert claims["6.1-c"]["verdict"] == "reproduced"
    assert claims["6.1-a"]["a"]["n"] == 20 and claims["6.1-a"]["paper_check"]["verdict"] == "reproduced"


def test_cross_phase_claims_need_the_other_phase():
    A = [fake_result(i, 5, {"3:2": 50, "2:3": 50}, 40) for i in range(3)]
    claims = {c["id"]: c for c in stats.claims_for("no-vacancy", {"no-vacancy": {"vc": A, "random": A}})}
    assert claims["6.3-a"]["verdict"] == "inconclusive" and "vacancy" in claims["6.3-a"]["note"]
    assert claims["6.3-drop"]["verdict"] == "inconclusive"


def test_drop_is_paired_with_the_source_trial():
    init = [fake_result(i, 6, {"3:3": 100}, 50 + i) for i in range(5)]
    vac = [fake_result(i, 5, {"2:3": 100}, 45 + i, early=30 + i + 0.1 * (i % 2)) for i in range(5)]
    claims = {c["id"]: c for c in stats.claims_for("vacancy", {"initial": {"vc": init}, "vacancy": {"vc": vac}})}
    assert claims["6.2-drop"]["test"] == "paired t-test"
    assert claims["6.2-drop"]["verdict"] == "reproduced"
    assert claims["6.2-rise"]["verdict"] == "reproduced"


# ---------------------------------------------------------------- c(n, m) and the best static allocation
def test_best_static_allocation_on_a_hand_made_table():
    c = {1: {1: 1.0, 2: 1.8, 3: 2.4, 4: 2.6, 5: 2.5, 6: 2.2},
         2: {1: 1.0, 2: 1.8, 3: 2.4, 4: 2.6, 5: 2.5, 6: 2.2}}
    # 10 c(1, h) + c(2, 6 - h): 3:3 -> 26.4, 4:2 -> 27.8, 5:1 -> 26.0
    best = best_static(c, 6, high=1, low=2)
    assert best["best"] == "4:2" and best["performance"] == pytest.approx(27.8)
    assert len(best["candidates"]) == 7 and not best["missing"]
    equal_weights = best_static(c, 6, high=1, low=2, weights=(1.0, 1.0))
    assert equal_weights["best"] == "3:3"


def test_best_static_skips_allocations_without_data():
    best = best_static({1: {2: 2.0, 3: 2.5}, 2: {2: 2.0, 3: 2.5}}, 5, 1, 2)
    assert best["best"] == "3:2" and "4:1" in best["missing"] and "5:0" in best["missing"]


def two_static_robots() -> list:
    events = [RunEvent(0, "start", ("r0", "r1"), 0), ValuesEvent(0, (17.0, 14.0)),
              JoinEvent(0, "r0", (0, 0, 0)), JoinEvent(0, "r1", (0, 0, 0))]
    t = 0
    for leg in range(1, 13):            # r0 on circuit 1 and r1 on circuit 2, 30 s a leg
        t = leg * 30 * S
        events += [ArrivalEvent(t, "r0", 1 if leg % 2 == 0 else 0, 1, leg % 2 == 0, 17.0),
                   ArrivalEvent(t, "r1", 3 if leg % 2 == 0 else 2, 2, leg % 2 == 0, 14.0)]
    return events + [RunEvent(t, "finish", ("r0", "r1"), 0)]


def test_completion_frequencies_from_events():
    table = completion_table([occupancy(two_static_robots(), start_s=30.0)])
    # from 30 s to 360 s (5.5 min) each circuit has one robot and 6 deliveries
    assert table[1][1] == pytest.approx(6 / 5.5) and table[2][1] == pytest.approx(6 / 5.5)
    assert table[1][0] == 0.0


def test_calibration_file(tmp_path):
    path = tmp_path / "c.json"
    path.write_text('{"completion_per_min": {"1": {"1": 1.5, "2": 2.0}, "2": {"1": 1.4}}}')
    assert load_calibration(path) == {1: {0: 0.0, 1: 1.5, 2: 2.0}, 2: {0: 0.0, 1: 1.4}}
    path.write_text("[]")
    with pytest.raises(ValueError, match="not a calibration file"):
        load_calibration(path)


def test_lasting_moves_ignore_excursions():
    moves = [(100.0, "r0", 2, 1), (130.0, "r0", 1, 2),      # a 30 s excursion to circuit 1
             (400.0, "r0", 2, 1)]                           # then for good
    segs = circuit_segments(moves, ["r0"], {"r0": 1}, 1000.0)
    assert segs["r0"][0] == (0.0, 100.0, 2) and segs["r0"][-1] == (400.0, 1000.0, 1)
    found = lasting_moves(segs, window_s=300.0, end_s=1000.0)
    assert [(m["t"], m["to"]) for m in found] == [(130.0, 2), (400.0, 1)]


def test_robots_on_a_circuit_over_time():
    from tools.experiments.allocation import count_on
    segs = {"r0": [(0.0, 50.0, 1), (50.0, 100.0, 2)], "r1": [(0.0, 100.0, 1)]}
    assert count_on(segs, 1, 100.0) == [(0.0, 2), (50.0, 1), (100.0, 1)]
