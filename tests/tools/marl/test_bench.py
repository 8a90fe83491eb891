"""The environment's bench: both runners time the same simulated span and the table says how they compare."""
from __future__ import annotations

import json

from tools.marl import bench


def test_the_bench_times_both_runners_over_the_same_ticks(capsys):
    assert bench.main(["5", "1"]) == 0
    table, line = capsys.readouterr().out.strip().rsplit("\n", 1)
    result = json.loads(line)
    assert result["ticks"] == 50 and [row["runner"] for row in result["rows"]] == ["inproc", "env", "env --sensors"]
    assert result["rows"][0]["over_inproc"] == 0.0 and all(row["ticks_per_s"] > 0 for row in result["rows"])
    assert "over inproc" in table and "env --sensors" in table


def test_the_bench_refuses_what_it_cannot_use(capsys):
    assert bench.main(["0"]) == 2 and bench.main(["5", "x"]) == 2 and bench.main(["1", "1", "1"]) == 2
    assert capsys.readouterr().err.count("usage: python -m tools.marl.bench") == 3


def test_vchain_bench_marl_runs_it_and_refuses_other_benches_options(capsys):
    from tools import cli

    assert cli.main(["bench", "--marl", "--sim-seconds", "5", "--repeats", "1", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["ticks"] == 50 and result["repeats"] == 1
    assert cli.main(["bench", "--marl", "--engine"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--engine is not for --marl" in err[0]
