"""`vchain experiment` end to end at a tiny time scale, and its usage errors (one line, exit status 2)."""
from __future__ import annotations

import argparse
import csv
import json
import subprocess
import sys
import time

import numpy as np
import pytest

from tools.cli.verb.experiment import add_arguments
from tools.experiments.experiments import PHASES, choose_removal, durations


def vchain(*args: str, timeout: float = 120.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "tools", *args], capture_output=True, text=True, timeout=timeout,
                          stdin=subprocess.DEVNULL)


def one_line_error(result, fragment: str) -> None:
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 2, result.stderr
    assert len(lines) == 1, result.stderr
    assert "Traceback" not in result.stderr and fragment in lines[0], lines


def test_initial_end_to_end_writes_csv_json_figures_and_report(tmp_path):
    out = tmp_path / "exp"
    result = vchain("experiment", "initial", "--trials", "2", "--jobs", "2", "--time-scale", "tiny",
                    "--out", str(out), "--seed", "5")
    assert result.returncode == 0, result.stderr[-3000:]
    rows = list(csv.DictReader(open(out / "initial" / "trials.csv")))
    assert sorted((r["group"], r["trial"]) for r in rows) == [("random", "0"), ("random", "1"), ("vc", "0"),
                                                              ("vc", "1")]
    for r in rows:   # shares of the assigned time; at this scale a stable period may have none yet
        total = sum(float(v) for k, v in r.items() if k.startswith("state "))
        assert total == pytest.approx(100.0, abs=0.01) or (total == 0.0 and float(r["unassigned s (stable)"]) > 0)
    aggregate = json.loads((out / "aggregate.json").read_text())
    initial = aggregate["experiments"]["initial"]
    assert initial["states"]["A"]["n"] == 2 and len(initial["states"]["T"]) == 7
    assert {c["id"] for c in initial["claims"]} >= {"6.1-a", "6.1-b", "6.1-c"}
    assert (out / "aggregate.csv").stat().st_size > 0 and (out / "claims.csv").stat().st_size > 0
    for name in ("initial-states.png", "initial-performance.png"):
        assert (out / "figures" / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    report = (out / "report.md").read_text()
    assert "Table 1" in report and "6.1-a" in report and "--seed 5" in report and "inproc" in report
    meta = json.loads((out / "initial" / "experiment.json").read_text())
    assert meta["seed"] == 5 and meta["trials"] == 2 and meta["machine"]["cpus"]
    # the same command reproduces the same trials
    again = vchain("experiment", "initial", "--trials", "2", "--jobs", "2", "--time-scale", "tiny",
                   "--out", str(tmp_path / "again"), "--seed", "5")
    assert again.returncode == 0
    for group in ("vc", "random"):
        a = json.loads((out / "initial" / group / "trial-001" / "result.json").read_text())
        b = json.loads((tmp_path / "again" / "initial" / group / "trial-001" / "result.json").read_text())
        a["spec"].pop("out_dir"), b["spec"].pop("out_dir")
        assert a == b


def test_all_phases_chain_their_q_tables(tmp_path):
    out = tmp_path / "all"
    result = vchain("experiment", "all", "--trials", "2", "--jobs", "2", "--time-scale", "tiny", "--out", str(out))
    assert result.returncode == 0, result.stderr[-3000:]
    for exp in ("vacancy", "no-vacancy", "swap"):
        assert (out / "figures" / f"{exp}-timeline.png").is_file()
        for i in range(2):
            vc = json.loads((out / exp / "vc" / f"trial-{i:03d}" / "result.json").read_text())
            assert len(vc["spec"]["robot_ids"]) == 5
            assert vc["spec"]["qtables_in"].endswith(f"trial-{i:03d}/qtables")
    vac = json.loads((out / "vacancy" / "vc" / "trial-000" / "result.json").read_text())
    init = json.loads((out / "initial" / "vc" / "trial-000" / "result.json").read_text())
    removed = vac["spec"]["removed"]
    assert removed in init["spec"]["robot_ids"] and removed not in vac["spec"]["robot_ids"]
    static = json.loads((out / "vacancy" / "static" / "trial-000" / "result.json").read_text())
    assert static["spec"]["circuits"] == [1, 1, 2, 2, 2]
    swap = json.loads((out / "swap" / "vc" / "trial-001" / "result.json").read_text())
    assert swap["values"] == [14.0, 17.0] and swap["high_circuit"] == 2
    report = (out / "report.md").read_text()
    for section in ("6.1", "6.2", "6.3", "6.4"):
        assert f"## {section} " in report
    fill = json.loads((out / "aggregate.json").read_text())["experiments"]["vacancy"]["filling"]
    assert fill["state"] == "3:2" and fill["bins"] == 8 and sum(k["n"] for k in fill["kinds"].values()) == 2
    assert all(len(k["mean"]) == 8 for k in fill["kinds"].values())
    assert report.count("Time in 3:2 by") == 3   # after each disruption: 6.2, 6.3 and 6.4
    # resume runs nothing again, and the phase keeps the wall time and the provenance of its first sitting
    stamp = (out / "swap" / "vc" / "trial-000" / "result.json").stat().st_mtime_ns
    first = json.loads((out / "swap" / "experiment.json").read_text())
    again = vchain("experiment", "swap", "--trials", "2", "--time-scale", "tiny", "--out", str(out), "--resume")
    assert again.returncode == 0
    assert (out / "swap" / "vc" / "trial-000" / "result.json").stat().st_mtime_ns == stamp
    resumed = json.loads((out / "swap" / "experiment.json").read_text())
    assert first["wall_seconds"] <= resumed["wall_seconds"] < first["wall_seconds"] + 30
    assert resumed["command"] == first["command"] and "--jobs 2" in resumed["command"]
    second = f"vchain experiment swap --trials 2 --time-scale tiny --out {out} --resume"
    assert [s["command"] for s in resumed["sittings"]] == [first["command"], second]


def test_vacancy_without_initials_q_tables_exits_2(tmp_path):
    one_line_error(vchain("experiment", "vacancy", "--trials", "2", "--out", str(tmp_path)), "initial")


@pytest.mark.parametrize("args, fragment", [
    (["experiment", "frobnicate"], "invalid choice"),
    (["experiment", "initial", "--trials", "0"], "must be at least 1"),
    (["experiment", "initial", "--time-scale", "huge"], "expected a number"),
    (["experiment", "initial", "--hours", "0"], "simulated hours"),
    (["experiment", "initial", "--hours", "1", "--time-scale", "2"], "not allowed with"),
    (["experiment", "initial", "--scheduler", "127.0.0.1:8786"], "expected a Dask scheduler address"),
    (["experiment", "initial", "--scheduler", "tcp://host:port"], "expected a Dask scheduler address"),
    (["experiment", "initial", "--jobs", "2", "--scheduler", "tcp://127.0.0.1:8786"], "with --scheduler"),
])
def test_bad_arguments_exit_2(args, fragment):
    one_line_error(vchain(*args), fragment)


def test_a_scheduler_nobody_listens_on_exits_2_within_seconds(tmp_path):
    from world.protocol.session import free_port

    address = f"tcp://127.0.0.1:{free_port()}"
    started = time.monotonic()
    result = vchain("experiment", "initial", "--scheduler", address, "--out", str(tmp_path / "o"))
    one_line_error(result, f"cannot reach a Dask scheduler at {address}")
    assert time.monotonic() - started < 15 and not (tmp_path / "o").exists()


def test_out_being_a_file_exits_2(tmp_path):
    path = tmp_path / "file"
    path.write_text("x")
    one_line_error(vchain("experiment", "initial", "--out", str(path)), "is a file")


def test_bad_calibration_file_exits_2(tmp_path):
    path = tmp_path / "c.json"
    path.write_text("{}")
    one_line_error(vchain("experiment", "initial", "--out", str(tmp_path / "o"), "--calibration", str(path)),
                   "not a calibration file")


def test_removal_prefers_dedicated_robots_and_falls_back_to_the_strongest_preference():
    def result(greedy: dict, q: dict) -> dict:
        return {"high_circuit": 1, "spec": {"robot_ids": list(greedy)},
                "dedicated": {r: {"greedy_circuit": greedy[r], "q_source": {"1": q[r][0], "2": q[r][1]}}
                              for r in greedy}}
    rng = np.random.default_rng(0)
    r = result({"r0": 1, "r1": 2, "r2": 1}, {"r0": (5, 1), "r1": (1, 5), "r2": (5, 4)})
    assert {choose_removal(r, "high", rng)[0] for _ in range(30)} == {"r0", "r2"}
    assert choose_removal(r, "low", rng)[0] == "r1"
    none_high = result({"r0": 2, "r1": 2}, {"r0": (3.0, 5.0), "r1": (4.5, 5.0)})
    robot, why = choose_removal(none_high, "high", rng)
    assert robot == "r1" and "no robot was dedicated" in why


def test_hours_sets_the_initial_trial_length_and_scales_the_rest():
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    args = parser.parse_args(["initial", "--hours", "1"])
    assert durations(PHASES["initial"], args.time_scale)["sim_seconds"] == pytest.approx(3600.0)
    assert durations(PHASES["vacancy"], args.time_scale)["sim_seconds"] == pytest.approx(1.5 * 3600)
    assert parser.parse_args(["initial"]).time_scale == 1.0


def test_time_scale_scales_every_period():
    d = durations(PHASES["vacancy"], 0.1)
    assert d["sim_seconds"] == pytest.approx(0.1 * 7.5 * 3600) and d["stable_start"] == pytest.approx(900.0)
    swap = durations(PHASES["swap"], 1.0)
    assert swap["stable_start"] == pytest.approx(50 * 60) and swap["sim_seconds"] == pytest.approx(5 * 3600)


def test_the_code_fingerprint_covers_what_runs_a_trial_not_the_reports(tmp_path):
    from tools.experiments.provenance import code_fingerprint

    for name in ("world/sim.py", "world/scenarios/paper.toml", "robot_agent/agent.py", "tools/run/inproc.py",
                 "tools/analysis/states.py", "tools/experiments/report.py"):
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text("x = 1\n")
    before = code_fingerprint(tmp_path)["sources_sha256"]
    (tmp_path / "tools/experiments/report.py").write_text("x = 2\n")
    assert code_fingerprint(tmp_path)["sources_sha256"] == before
    for name in ("world/scenarios/paper.toml", "robot_agent/agent.py", "tools/run/inproc.py",
                 "tools/analysis/states.py"):
        (tmp_path / name).write_text("changed = True\n")
        assert code_fingerprint(tmp_path)["sources_sha256"] != before, name
        before = code_fingerprint(tmp_path)["sources_sha256"]
