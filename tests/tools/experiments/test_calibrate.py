"""`vchain calibrate`: the table arithmetic on hand-made trial results, a tiny real run end to end, usage errors."""
from __future__ import annotations

import json
import subprocess
import sys

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tools.experiments.allocation import best_static, best_static_over, load_calibration
from tools.experiments.calibrate import (AFTER_WARMUP, MIXED, WHOLE_TRIAL, allocations, build_specs, calibration_file,
                                         format_report, measure, verdicts)
from tools.experiments.trials import avoidances_between_decisions, load_result, trial_seed

VALUES, P = (17.0, 14.0), 3.0


def trial(high: int, low: int, minutes: float, deliveries: dict[int, int], per_robot: dict[int, tuple[int, int]],
          whole: dict[int, tuple[int, int]] | None = None, per_period: bool = True) -> dict:
    """A result.json record of a static trial: per circuit (avoidances, arrivals) of each robot on it."""
    ids = [f"r{i}" for i in range(high + low)]
    circuits = [1] * high + [2] * low
    whole = whole or per_robot

    def split(table):
        avoid, arrive = {}, {}
        for rid, c in zip(ids, circuits):
            a, n = table[c]
            avoid[rid] = a
            arrive[rid] = {"pickups": n - n // 2, "deliveries": n // 2}
        return avoid, arrive

    avoid_s, arrive_s = split(per_robot)
    avoid_w, arrive_w = split(whole)
    record = {"spec": {"robot_ids": ids, "circuits": circuits},
              "stable": {"duration_s": minutes * 60.0, "deliveries": {str(k): v for k, v in deliveries.items()}},
              "avoidances": avoid_w, "arrivals": arrive_w}
    if per_period:
        record.update(avoidances_stable=avoid_s, arrivals_stable=arrive_s)
    return record


def paper_like(i13: float = 4.0, i14: float = 6.0, i23: float = 4.0, i24: float = 6.0) -> list[dict]:
    """Five allocations m:6-m, 60 min each; each robot on a circuit with m robots has 10 arrivals and 10*i(m)
    avoidances; c(n, m) = m deliveries per minute on circuit 1 and m/2 on circuit 2."""
    i1 = {1: 1.0, 2: 2.0, 3: i13, 4: i14, 5: 8.0}
    i2 = {1: 1.0, 2: 2.0, 3: i23, 4: i24, 5: 8.0}
    out = []
    for h, l in allocations():
        out.append(trial(h, l, 60.0, {1: 60 * h, 2: 30 * l},
                         {1: (round(10 * i1[h]), 10), 2: (round(10 * i2[l]), 10)}))
    return out


def by_check(vs: list[dict]) -> dict[str, dict]:
    return {v["check"]: v for v in vs}


def test_table_arithmetic_c_i_s_and_marginal_slot_values():
    m = measure(paper_like(), VALUES, P)
    t = m["table"]
    assert m["basis"] == AFTER_WARMUP
    assert sorted(t) == [1, 2] and sorted(t[1]) == sorted(t[2]) == [1, 2, 3, 4, 5]
    for k in range(1, 6):
        assert t[1][k]["c"] == pytest.approx(k) and t[2][k]["c"] == pytest.approx(k / 2)
        assert t[1][k]["marginal_slot_value"] == pytest.approx(1.0 * 17)       # (k - (k-1)) * r1
        assert t[2][k]["marginal_slot_value"] == pytest.approx(0.5 * 14)
    assert t[1][3]["i"] == pytest.approx(4.0) and t[1][4]["i"] == pytest.approx(6.0)
    assert t[1][3]["s"] == pytest.approx(17 - 3 * 4) and t[1][4]["s"] == pytest.approx(17 - 3 * 6)
    assert t[2][3]["s"] == pytest.approx(14 - 3 * 4) and t[2][4]["s"] == pytest.approx(14 - 3 * 6)
    assert t[1][3]["arrivals"] == 30 and t[1][3]["avoidances"] == 120 and t[1][3]["trials"] == 1


def test_paper_numbers_pass_every_check():
    v = by_check(verdicts(measure(paper_like(), VALUES, P)))
    assert all(x["pass"] for x in v.values()), [x["line"] for x in v.values()]
    # s(1,4) = -1, s(2,4) = -4, s(1,3) = 5, s(2,3) = 2
    assert v["eq3"]["max_s4"] == pytest.approx(-1.0) and v["eq3"]["min_s3"] == pytest.approx(2.0)
    assert v["eq3"]["line"].startswith("PASS") and "s(1,4) = -1.00" in v["eq3"]["line"] \
        and "s(2,3) = 2.00" in v["eq3"]["line"]
    assert v["eq4"]["line"].startswith("PASS") and "s(2,3) = 2.00 < s(1,3) = 5.00" in v["eq4"]["line"]
    assert set(v) == {"eq3", "eq4", "i(1,3)", "i(2,3)", "i(1,4)", "i(2,4)"}


def test_eq3_fails_when_a_fourth_slot_beats_a_third():
    # i(1,4) = 4.5: s(1,4) = 17 - 13.5 = 3.5 >= s(2,3) = 14 - 12 = 2
    v = by_check(verdicts(measure(paper_like(i14=4.5), VALUES, P)))
    assert not v["eq3"]["pass"] and v["eq3"]["line"].startswith("FAIL")
    assert "s(1,4) = 3.50 >= min s(y,3) = s(2,3) = 2.00" in v["eq3"]["line"]
    assert v["eq4"]["pass"]
    assert v["i(1,4)"]["pass"]                  # 4.5 is exactly 25% below 6: still within
    assert v["i(1,4)"]["deviation"] == pytest.approx(-0.25)


def test_eq4_fails_when_the_low_value_third_slot_is_worth_more():
    # i(1,3) = 5: s(1,3) = 2; i(2,3) = 3: s(2,3) = 5
    v = by_check(verdicts(measure(paper_like(i13=5.0, i23=3.0), VALUES, P)))
    assert not v["eq4"]["pass"] and "s(2,3) = 5.00 not < s(1,3) = 2.00" in v["eq4"]["line"]


def test_the_25_percent_check():
    v = by_check(verdicts(measure(paper_like(i23=5.2, i24=7.4), VALUES, P)))
    assert not v["i(2,3)"]["pass"] and v["i(2,3)"]["line"].startswith("FAIL")
    assert "5.20" in v["i(2,3)"]["line"] and "+30%" in v["i(2,3)"]["line"] and "outside 3-5" in v["i(2,3)"]["line"]
    assert v["i(2,4)"]["pass"] and "within 4.5-7.5" in v["i(2,4)"]["line"]
    assert v["i(1,3)"]["pass"] and v["i(1,4)"]["pass"]


def test_repeats_are_pooled_as_ratios_and_have_a_spread():
    a = trial(3, 3, 60.0, {1: 60, 2: 30}, {1: (4, 10), 2: (3, 10)})
    b = trial(3, 3, 30.0, {1: 60, 2: 30}, {1: (12, 20), 2: (6, 10)})
    t = measure([a, b], VALUES, P)["table"]
    assert t[1][3]["c"] == pytest.approx(120 / 90) and t[1][3]["trials"] == 2
    assert t[1][3]["i"] == pytest.approx((3 * 4 + 3 * 12) / (3 * 10 + 3 * 20))
    assert t[1][3]["c_sd"] == pytest.approx(((2.0 - 1.0) ** 2 / 2) ** 0.5)
    assert t[2][3]["i"] == pytest.approx((9 + 18) / 60)
    assert t[1][3]["marginal_slot_value"] is None       # c(1, 2) was not measured


def test_whole_trial_fallback_is_reported():
    stable = {1: (40, 10), 2: (40, 10)}
    whole = {1: (50, 11), 2: (50, 11)}
    new = trial(3, 3, 60.0, {1: 60, 2: 30}, stable, whole)
    old = trial(3, 3, 60.0, {1: 60, 2: 30}, stable, whole, per_period=False)
    assert measure([new], VALUES, P)["basis"] == AFTER_WARMUP
    only_old = measure([old], VALUES, P)
    assert only_old["basis"] == WHOLE_TRIAL and only_old["table"][1][3]["i"] == pytest.approx(50 / 11)
    assert measure([new, old], VALUES, P)["basis"] == MIXED


def test_missing_cells_fail_rather_than_pass():
    results = [r for r in paper_like() if r["spec"]["circuits"].count(1) != 4]   # no 4:2 trial
    v = by_check(verdicts(measure(results, VALUES, P)))
    assert not v["eq3"]["pass"] and "not measured: s(1,4)" in v["eq3"]["line"]
    assert not v["i(1,4)"]["pass"] and "not measured" in v["i(1,4)"]["line"]
    assert v["eq4"]["pass"]


def test_report_text_and_calibration_file(tmp_path):
    measured = measure(paper_like(i14=4.5), VALUES, P)
    record = {**measured, "verdicts": verdicts(measured), "trials_dir": "x", "out": None, "failures": [],
              "settings": {"robots": 6, "sim_hours": 1.0, "warmup_minutes": 5.0, "repeats": 1, "trials": 5}}
    text = format_report(record)
    assert "after the warm-up" in text
    row = next(line for line in text.splitlines() if line.startswith("i(1,m)"))
    assert row.split()[-5:] == ["1.00", "2.00", "4.00", "4.50", "8.00"]
    assert sum(line.startswith(("PASS ", "FAIL ")) for line in text.splitlines()) == 6
    assert any(line.startswith("FAIL  Eq. 3") for line in text.splitlines())
    path = tmp_path / "c.json"
    path.write_text(json.dumps(calibration_file(record)))
    c = load_calibration(path)
    assert c[1] == pytest.approx({0: 0.0, 1: 1.0, 2: 2.0, 3: 3.0, 4: 4.0, 5: 5.0})
    stored = json.loads(path.read_text())
    assert stored["interference_per_traversal"]["1"]["4"] == pytest.approx(4.5)
    assert stored["slot_value"]["2"]["3"] == pytest.approx(2.0) and stored["verdicts"]["eq3"]["pass"] is False
    assert best_static(c, 5, high=1, low=2)["best"] == "5:0"


def test_avoidances_between_decisions():
    s = 1_000_000_000
    tally = [(0, 0), (10 * s, 2), (20 * s, 5), (30 * s, 9)]
    assert avoidances_between_decisions(tally, 0) == 9
    assert avoidances_between_decisions(tally, 15 * s) == 9 - 2     # the traversal begun at 10 s ends after 15 s
    assert avoidances_between_decisions(tally, 20 * s) == 9 - 2     # ... and at 20 s
    assert avoidances_between_decisions(tally, 31 * s) == 0
    assert avoidances_between_decisions([], 0) == 0


def test_specs_cover_every_allocation_with_distinct_seeds(tmp_path):
    specs = build_specs(600.0, 60.0, 2, 0, tmp_path, None)
    assert [(s.circuits.count(1), s.circuits.count(2)) for s in specs] == \
        [(1, 5), (1, 5), (2, 4), (2, 4), (3, 3), (3, 3), (4, 2), (4, 2), (5, 1), (5, 1)]
    assert len({s.seed for s in specs}) == 10 and len({s.out_dir for s in specs}) == 10
    assert all(s.controller == "static" and s.stable_start == 60.0 and len(s.robot_ids) == 6 for s in specs)


def test_six_robots_on_two_circuits_run_the_five_allocations_they_always_ran(tmp_path):
    assert allocations() == allocations(6, 2) == [(1, 5), (2, 4), (3, 3), (4, 2), (5, 1)]
    specs = build_specs(600.0, 60.0, 2, 7, tmp_path, None)
    groups = ["static-1-5", "static-2-4", "static-3-3", "static-4-2", "static-5-1"]
    assert [(s.group, s.trial) for s in specs] == [(g, k) for g in groups for k in (0, 1)]
    assert [s.seed for s in specs] == [trial_seed(7, f"calibrate:{g}", k) for g in groups for k in (0, 1)]
    assert [s.out_dir for s in specs] == [tmp_path / g / f"trial-{k:03d}" for g in groups for k in (0, 1)]
    assert specs[4].circuits == (1, 1, 1, 2, 2, 2) and specs[0].circuits == (1, 2, 2, 2, 2, 2)
    assert specs[0].robot_ids == ("r0", "r1", "r2", "r3", "r4", "r5")


def test_nine_robots_over_three_circuits_measure_each_circuit_with_one_to_seven():
    found = allocations(9, 3)
    assert all(sum(a) == 9 and min(a) >= 1 for a in found) and len(set(found)) == len(found)
    for n in range(3):
        assert {a[n] for a in found} == set(range(1, 8))
    # circuit 1 with m robots, the other 9 - m split evenly, circuit 2 taking the one left over
    assert found[:7] == [(1, 4, 4), (2, 4, 3), (3, 3, 3), (4, 3, 2), (5, 2, 2), (6, 2, 1), (7, 1, 1)]
    assert (4, 1, 4) in found and (1, 1, 7) in found and (3, 4, 2) in found
    # 3 x 7 less the repeats: 3:3:3 (each circuit's m = 3) and 4:3:2 (circuit 1's m = 4, circuit 3's m = 2)
    assert len(found) == 3 * 7 - 3
    assert found.count((3, 3, 3)) == 1


def test_three_circuit_specs_are_named_by_their_counts(tmp_path):
    specs = build_specs(600.0, 60.0, 1, 0, tmp_path, None, robots=9, circuits=3)
    by_group = {s.group: s for s in specs}
    assert len(specs) == len(allocations(9, 3)) and "static-3-3-3" in by_group
    assert by_group["static-4-1-4"].circuits == (1, 1, 1, 1, 2, 3, 3, 3, 3)
    assert by_group["static-3-3-3"].seed == trial_seed(0, "calibrate:static-3-3-3", 0)
    assert all(len(s.robot_ids) == 9 and len(s.circuits) == 9 for s in specs)


@settings(max_examples=80, deadline=None)
@given(data=st.data(), circuits=st.integers(2, 5))
def test_every_circuit_is_measured_with_every_count_the_others_leave(data, circuits):
    robots = data.draw(st.integers(circuits, 14), label="robots")
    found = allocations(robots, circuits)
    most = robots - circuits + 1
    assert len(set(found)) == len(found)
    assert all(len(a) == circuits and sum(a) == robots and min(a) >= 1 for a in found)
    for n in range(circuits):
        for m in range(1, most + 1):
            # the allocation measuring circuit n with m robots spreads the rest within one robot of each other
            assert any(a[n] == m and max(a[:n] + a[n + 1:]) - min(a[:n] + a[n + 1:]) <= 1 for a in found), (n, m)


def trial_k(counts: tuple[int, ...], minutes: float, i_of: dict[int, float], extra: dict[int, float] | None = None
            ) -> dict:
    """A static trial's result.json over len(counts) circuits: on circuit n, n deliveries a minute per robot and
    10 arrivals per robot with 10 * (i_of[m] + extra[n]) avoidances, m the robots on it."""
    extra = extra or {}
    circuits = [n for n, m in enumerate(counts, start=1) for _ in range(m)]
    ids = [f"r{i}" for i in range(len(circuits))]
    avoid = {r: round(10 * (i_of[counts[c - 1]] + extra.get(c, 0.0))) for r, c in zip(ids, circuits)}
    arrive = {r: {"pickups": 5, "deliveries": 5} for r in ids}
    deliveries = {str(n): round(minutes * n * m) for n, m in enumerate(counts, start=1)}
    return {"spec": {"robot_ids": ids, "circuits": circuits},
            "stable": {"duration_s": minutes * 60.0, "deliveries": deliveries},
            "avoidances": avoid, "arrivals": arrive, "avoidances_stable": avoid, "arrivals_stable": arrive}


I_OF = {1: 1.0, 2: 2.0, 3: 4.0, 4: 6.0, 5: 7.0, 6: 8.0, 7: 9.0}


def test_three_circuits_eqs_3_and_4_over_every_circuit():
    values = (17.0, 15.5, 14.0)
    measured = measure([trial_k(a, 60.0, I_OF) for a in allocations(9, 3)], values, P)
    t = measured["table"]
    assert sorted(t) == [1, 2, 3] and all(sorted(t[n]) == list(range(1, 8)) for n in t)
    assert t[2][4]["c"] == pytest.approx(2 * 4) and t[3][3]["s"] == pytest.approx(14 - 3 * 4)
    v = by_check(verdicts(measured, robots=9))
    # s(n,4) = r_n - 18 < 0 < s(n,3) = r_n - 12: Eq. 3 holds; s(1,3) = 5 > s(2,3) = 3.5 > s(3,3) = 2: Eq. 4 too
    assert v["eq3"]["pass"] and "max s(x,4) = s(1,4) = -1.00" in v["eq3"]["line"]
    assert v["eq4"]["pass"] and "s(2,3) = 3.50, s(3,3) = 2.00 < s(1,3) = 5.00" in v["eq4"]["line"]
    assert {k for k in v if k.startswith("i(")} == {f"i({n},{m})" for n in (1, 2, 3) for m in (3, 4)}
    crowded = measure([trial_k(a, 60.0, I_OF, extra={1: 1.5}) for a in allocations(9, 3)], values, P)
    v = by_check(verdicts(crowded, robots=9))   # i(1,3) = 5.5: s(1,3) = 0.5, below s(2,3) = 3.5
    assert not v["eq4"]["pass"] and "s(2,3) = 3.50, s(3,3) = 2.00 not < s(1,3) = 0.50" in v["eq4"]["line"]
    assert v["eq3"]["pass"] and not v["i(1,3)"]["pass"] and v["i(2,3)"]["pass"]


def test_checks_beyond_what_the_allocations_put_on_a_circuit_are_not_applicable():
    four = measure([r for r in paper_like() if max(r["spec"]["circuits"].count(n) for n in (1, 2)) <= 3], VALUES, P)
    v = by_check(verdicts(four, robots=4))   # 4 robots over 2 circuits: at most 3 on one
    assert v["eq3"]["pass"] is None and v["eq3"]["line"].startswith("N/A   Eq. 3")
    assert "4 robots over 2 circuits put at most 3 on one" in v["eq3"]["line"]
    assert v["i(1,4)"]["pass"] is None and v["i(2,4)"]["pass"] is None
    assert v["eq4"]["pass"] is True and v["i(1,3)"]["pass"] is True
    assert by_check(verdicts(four))["eq3"]["pass"] is False   # without the group size: not measured, so FAIL
    six = measure(paper_like(i14=4.5), VALUES, P)
    assert verdicts(six, robots=6) == verdicts(six)


def test_the_three_circuit_report_lists_its_allocations(tmp_path):
    values = (17.0, 15.5, 14.0)
    measured = measure([trial_k(a, 60.0, I_OF) for a in allocations(9, 3)], values, P)
    record = {**measured, "verdicts": verdicts(measured, 9), "trials_dir": "x", "out": None, "failures": [],
              "settings": {"robots": 9, "sim_hours": 1.0, "warmup_minutes": 5.0, "repeats": 1, "trials": 18}}
    lines = format_report(record).splitlines()
    assert lines[0].startswith("calibration: 9 robots, over 3 circuits, static allocations with m = 1..7 robots on "
                               "one circuit and the rest spread evenly, 1 repeat(s) each (18 trials)")
    assert lines[1].startswith("allocations (robots on circuits 1:2:3): 1:4:4, 2:4:3, 3:3:3, ")
    header = next(line for line in lines if "m=1" in line)
    assert header.split() == [f"m={m}" for m in range(1, 8)]
    row = next(line for line in lines if line.startswith("c(3,m)"))
    assert row.split()[-7:] == [f"{3 * m:.2f}" for m in range(1, 8)]
    written = calibration_file(record)
    assert "static allocations of 9 robots over 3 circuits (m = 1..7 on one circuit" in written["source"]
    path = tmp_path / "c.json"
    path.write_text(json.dumps(written))
    assert load_calibration(path)[3][7] == pytest.approx(21.0)


# ---------------------------------------------------------------- the command
def vchain(*args: str, timeout: float = 120.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "tools", *args], capture_output=True, text=True, timeout=timeout,
                          stdin=subprocess.DEVNULL)


def test_a_tiny_real_run_writes_a_calibration_file(tmp_path):
    out, trials = tmp_path / "cal.json", tmp_path / "trials"
    result = vchain("calibrate", "--sim-hours", "0.02", "--warmup-minutes", "0.1", "--repeats", "1", "--jobs", "2",
                    "--seed", "3", "--json", "--out", str(out), "--trials-dir", str(trials), "--margins",
                    "--margin-repeats", "1")
    assert result.returncode == 0, result.stderr[-3000:]
    printed = json.loads(result.stdout)
    assert printed["basis"] == AFTER_WARMUP and printed["failures"] == [] and printed["out"] == str(out)
    assert {v["check"] for v in printed["verdicts"]} == {"eq3", "eq4", "i(1,3)", "i(2,3)", "i(1,4)", "i(2,4)"}
    assert all(v["line"].startswith(("PASS", "FAIL")) for v in printed["verdicts"])
    c = load_calibration(out)
    assert sorted(c[1]) == sorted(c[2]) == [0, 1, 2, 3, 4, 5]
    # the printed table is the arithmetic on the trials' own result.json files
    results = [load_result(d) for d in sorted(trials.glob("static-*/trial-*"))]
    assert len(results) == 5 and all(r is not None for r in results)
    for r in results:
        assert r["spec"]["stable_start"] == pytest.approx(6.0)
        for rid in r["spec"]["robot_ids"]:
            assert 0 <= r["avoidances_stable"][rid] <= r["avoidances"][rid]
            assert sum(r["arrivals_stable"][rid].values()) <= sum(r["arrivals"][rid].values())
    again = measure(results, VALUES, P)["table"]
    for n in (1, 2):
        for m in range(1, 6):
            assert printed["table"][str(n)][str(m)]["c"] == pytest.approx(again[n][m]["c"])
            assert c[n][m] == pytest.approx(again[n][m]["c"])
    assert sum(printed["table"]["1"][str(m)]["deliveries"] for m in range(1, 6)) > 0
    _check_margins(printed, trials, json.loads(out.read_text()))


def test_a_tiny_real_three_circuit_run(tmp_path):
    out, trials = tmp_path / "cal.json", tmp_path / "trials"
    result = vchain("calibrate", "--scenario", "three-circuits", "--robots", "4", "--sim-hours", "0.02",
                    "--warmup-minutes", "0.1", "--repeats", "1", "--jobs", "1", "--json", "--out", str(out),
                    "--trials-dir", str(trials))
    assert result.returncode == 0, result.stderr[-3000:]
    printed = json.loads(result.stdout)
    assert printed["settings"]["allocations"] == ["1:2:1", "2:1:1", "1:1:2"] and printed["settings"]["robots"] == 4
    assert sorted(p.name for p in trials.glob("static-*")) == ["static-1-1-2", "static-1-2-1", "static-2-1-1"]
    assert all(v["pass"] is None for v in printed["verdicts"])   # at most 2 robots on a circuit: no 3 or 4
    c = load_calibration(out)
    assert sorted(c) == [1, 2, 3] and all(sorted(row) == [0, 1, 2] for row in c.values())
    best = best_static_over(c, 4, (17.0, 15.5, 14.0))
    assert best["best"] is not None and best["best"].count(":") == 2 and "4:0:0" in best["missing"]


def _check_margins(printed: dict, trials, written: dict) -> None:
    """--margins: the dedicated groups keep their Q-tables (alpha 0), their legs add up to what the robots sensed,
    and the printed margins are the arithmetic on their result.json files."""
    from tools.experiments import margins

    results = [load_result(d) for d in sorted(trials.glob("margins/dedicated-*/trial-*"))]
    assert [r["spec"]["group"] for r in results] == ["dedicated-2-3", "dedicated-3-2", "dedicated-3-3",
                                                     "dedicated-4-2"]
    for r in results:
        group = trials / "margins" / r["spec"]["group"]
        for rid in r["spec"]["robot_ids"]:
            start = json.loads((group / "qtables-in" / f"{rid}.json").read_text())["q"]
            assert r["qtables"][rid] == start
            legs = r["legs_stable"].get(rid, {})
            assert set(legs) <= {"own source", "change source", "own sink", "change sink"}
            assert sum(n for n, _ in legs.values()) <= sum(r["arrivals_stable"][rid].values())
            assert sum(a for _, a in legs.values()) <= r["avoidances_stable"][rid]
    assert printed["margins"] == json.loads(json.dumps(margins.measure(results, VALUES, P)))
    assert written["decision_margins"] == printed["margins"]
    assert {v["check"] for v in printed["margin_verdicts"]} == {"margins 3:3", "margins 4:2", "margins 2:3",
                                                                "margins 3:2"}


@pytest.mark.parametrize("args, fragment", [
    (["--sim-hours", "0"], "must be a positive number"),
    (["--robots", "0"], "must be at least 1"),
    (["--robots", "1"], "calibrating 2 circuits needs at least 2 robots (one on each), not 1"),
    (["--robots", "13"], "calibration needs start poses for 13 robots, the paper's scenario has 12"),
    (["--scenario", "three-circuits", "--robots", "2"], "calibrating 3 circuits needs at least 3 robots"),
    (["--scenario", "three-circuits", "--robots", "13"], "start poses for 13 robots"),
    (["--scenario", "three-circuits", "--margins"], "decision margins are measured on two circuits"),
    (["--sim-hours", "-2"], "must be a positive number"),
    (["--repeats", "0"], "must be at least 1"),
    (["--warmup-minutes", "60"], "leaves nothing"),
    (["--out", "/nonexistent-dir/c.json"], "no such directory"),
    (["--scenario", "/nonexistent.toml"], "no such scenario file"),
    (["--scheduler", "localhost"], "expected a Dask scheduler address"),
    (["--jobs", "1", "--scheduler", "tcp://127.0.0.1:8786"], "with --scheduler"),
])
def test_bad_input_exits_2_with_one_line(args, fragment):
    result = vchain("calibrate", *args)
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 2 and len(lines) == 1, result.stderr
    assert fragment in lines[0] and "Traceback" not in result.stderr


def test_a_bad_scenario_file_exits_2(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text("[referee]\ncircuit_values = [17.0]\n")
    result = vchain("calibrate", "--scenario", str(path))
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 2 and len(lines) == 1 and "circuit_values" in lines[0], result.stderr
