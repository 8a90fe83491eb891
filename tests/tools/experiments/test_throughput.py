"""`vchain bench --engine`: a tiny real measurement of both runners, the cost arithmetic and the option checks."""
from __future__ import annotations

import pytest

from tools import cli
from tools.experiments.throughput import ThroughputPlan, format_table, measure


def test_a_tiny_measurement_runs_both_runners_on_the_same_trials():
    records = measure(ThroughputPlan(jobs=1, trials=2, sim_seconds=10.0, repeats=1))
    engine, bare, cost = records
    assert (engine["runner"], bare["runner"], cost["measure"]) == ("engine", "bare", "engine cost")
    for r in (engine, bare):
        assert r["trials"] == 2 and r["jobs"] == 1 and r["batch_s"] > 0 and r["startup_s"] >= 0
        assert r["trials_per_hour"] == pytest.approx(2 / r["batch_s"] * 3600, rel=0.01)
    assert cost["cost_pct"] == pytest.approx(100 * (1 - engine["trials_per_hour"] / bare["trials_per_hour"]), abs=0.1)
    table = format_table(records)
    assert "engine cost:" in table and table.splitlines()[1].startswith("engine")


def test_the_median_run_and_the_cost_of_each_pair():
    from tools.experiments.throughput import _cost, _median

    plan = ThroughputPlan(jobs=2, trials=10, repeats=3)
    runs = [{"startup_s": 1.0, "batch_s": b, "trials_per_hour": 36000 / b, "trials_per_hour_with_startup": 0.0,
             "cpu_s_per_trial": c} for b, c in ((10.0, 2.0), (12.0, 2.4), (11.0, 2.1))]
    engine = _median("engine", runs, plan)
    assert engine["batch_s"] == 11.0 and engine["runs_trials_per_hour"] == [3600.0, 3000.0, 36000 / 11]
    assert engine["cpu_s_per_trial"] == 2.1 and engine["spread"] == round(300 / (36000 / 11), 3)
    bare = {**engine, "trials_per_hour": engine["trials_per_hour"] * 1.1, "trials_per_hour_with_startup": 1.0,
            "runs_trials_per_hour": [3960.0, 3000.0, 3000.0], "cpu_s_per_trial": 2.0,
            "runs_cpu_s_per_trial": [2.0, 2.4, 2.0]}
    engine["trials_per_hour_with_startup"] = 0.9
    cost = _cost(engine, bare)
    assert cost["cost_pct"] == pytest.approx(9.1) and cost["cost_with_startup_pct"] == pytest.approx(10.0)
    assert cost["cost_pct_per_pair"] == [9.1, 0.0, -9.1] and cost["cost_pct_median_pair"] == 0.0
    assert cost["cpu_cost_pct"] == pytest.approx(5.0) and cost["cpu_cost_pct_per_pair"] == [0.0, 0.0, 5.0]


@pytest.mark.parametrize("argv, fragment", [
    (["bench", "--engine", "--quick"], "--quick is for the ticks bench"),
    (["bench", "--jobs", "2"], "are for --engine"),
    (["bench", "--engine", "--trials", "0"], "must be at least 1"),
])
def test_engine_options_are_checked(argv, fragment, capsys):
    try:
        status = cli.main(argv)
    except SystemExit as exc:   # argparse's own errors
        status = exc.code
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 2 and len(err) == 1 and fragment in err[0], err
