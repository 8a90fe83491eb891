"""One trial and many: a tiny real trial, determinism by seed, failures reported, resume."""
from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import pytest

from tools.experiments.trials import (ERROR_FILE, RESULT_FILE, ResumeMismatch, TrialSpec, failures, load_events, run_trial,
                                      run_trials, trial_seed)
from world import protocol as wire


def tiny(out: Path, **kw) -> TrialSpec:
    base = dict(experiment="test", group="vc", trial=0, seed=7, robot_ids=("r0", "r1"), controller="vc",
                sim_seconds=60.0, stable_start=20.0, out_dir=out, bin_s=30.0, windows=(("early", 0.0, 20.0),))
    base.update(kw)
    return TrialSpec(**base)


def test_a_tiny_trial_runs_and_writes_its_result(tmp_path):
    spec = tiny(tmp_path / "t")
    result = run_trial(spec)
    stored = json.loads((tmp_path / "t" / RESULT_FILE).read_text())
    assert stored == json.loads(json.dumps(result))
    assert result["whole"]["duration_s"] == pytest.approx(60.0)
    assert result["stable"]["duration_s"] == pytest.approx(40.0)
    assert result["windows"]["early"]["duration_s"] == pytest.approx(20.0)
    assert len(result["whole"]["performance_series"]) == 2
    assert set(result["qtables"]) == {"r0", "r1"}
    assert sorted(p.name for p in (tmp_path / "t" / "qtables").iterdir()) == ["r0.json", "r1.json"]
    for rid in ("r0", "r1"):
        assert result["dedicated"][rid]["greedy_circuit"] in (1, 2)
        assert result["dedicated"][rid]["greedy_policy"] in ("1->1", "1->2", "2->1", "2->2")
        assert result["avoidances"][rid] >= 0
    arrivals = sum(a["pickups"] + a["deliveries"] for a in result["arrivals"].values())
    events = load_events(tmp_path / "t")
    assert arrivals == sum(isinstance(e, wire.ArrivalEvent) for e in events) > 0
    assert TrialSpec.from_json(result["spec"]) == spec


def test_the_same_spec_twice_gives_identical_results(tmp_path):
    spec = tiny(tmp_path / "t", controller="random", group="random", seed=11)
    first = json.loads(json.dumps(run_trial(spec)))
    second = json.loads(json.dumps(run_trial(spec)))
    assert first == second
    other = json.loads(json.dumps(run_trial(replace(spec, seed=12))))
    assert other["whole"] != first["whole"]


def test_static_trial_keeps_its_circuits(tmp_path):
    result = run_trial(tiny(tmp_path / "s", controller="static", group="static", circuits=(1, 2)))
    assert result["whole"]["moves"] == []     # static robots never change circuit
    assert result["dedicated"]["r0"]["greedy_circuit"] == 1 and result["dedicated"]["r1"]["greedy_circuit"] == 2
    assert result["qtables"] == {}


def test_a_trial_that_raises_in_a_worker_is_reported_not_dropped(tmp_path):
    good = tiny(tmp_path / "good", trial=0)
    bad = tiny(tmp_path / "bad", trial=1, qtables_in=tmp_path / "no-such-dir")
    results = run_trials([good, bad], jobs=2, desc="test")
    assert len(results) == 2
    assert "error" not in results[0] and results[0]["spec"]["trial"] == 0
    assert failures(results) == [results[1]]
    assert "no such Q-table file" in results[1]["error"]
    assert "Traceback" in (tmp_path / "bad" / ERROR_FILE).read_text()
    assert not (tmp_path / "bad" / RESULT_FILE).exists()


def test_resume_skips_finished_trials(tmp_path):
    specs = [tiny(tmp_path / f"t{i}", trial=i, seed=trial_seed(1, "test:vc", i), sim_seconds=30.0,
                  stable_start=10.0) for i in range(2)]
    run_trials(specs[:1], jobs=1)
    stamp = (tmp_path / "t0" / RESULT_FILE).stat().st_mtime_ns
    results = run_trials(specs, jobs=1, resume=True)
    assert (tmp_path / "t0" / RESULT_FILE).stat().st_mtime_ns == stamp     # not run again
    assert (tmp_path / "t1" / RESULT_FILE).is_file()
    assert [r["spec"]["trial"] for r in results] == [0, 1] and not failures(results)
    with pytest.raises(ResumeMismatch):
        run_trials([replace(specs[0], seed=99)], jobs=1, resume=True)


def test_seeds_derive_from_base_experiment_and_index():
    assert trial_seed(0, "initial:vc", 3) == trial_seed(0, "initial:vc", 3)
    seeds = {trial_seed(b, e, i) for b in (0, 1) for e in ("initial:vc", "initial:random") for i in range(5)}
    assert len(seeds) == 20 and all(0 <= s < 2 ** 31 for s in seeds)


def test_bad_specs_are_refused():
    with pytest.raises(ValueError):
        tiny(Path("x"), controller="clever")
    with pytest.raises(ValueError):
        tiny(Path("x"), controller="static")          # no circuits
    with pytest.raises(ValueError):
        tiny(Path("x"), stable_start=60.0)


def _children(pid: int) -> set[int]:
    found = set()
    for task in Path(f"/proc/{pid}/task").iterdir():
        found |= {int(c) for c in (task / "children").read_text().split()}
    return found


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except FileNotFoundError:
        return False


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_signalled_batch_leaves_no_worker_running_and_can_resume(tmp_path, sig):
    out = tmp_path / "exp"
    command = [sys.executable, "-m", "tools", "experiment", "initial", "--trials", "2", "--jobs", "2",
               "--time-scale", "0.02", "--out", str(out)]
    batch = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 60
    workers: set[int] = set()
    while len(workers) < 2 and time.monotonic() < deadline:
        workers = {c for c in _children(batch.pid) if "spawn_main" in Path(f"/proc/{c}/cmdline").read_text()}
        time.sleep(0.2)
    assert len(workers) == 2, "the pool never started its two workers"
    batch.send_signal(sig)
    batch.wait(timeout=30)
    deadline = time.monotonic() + 10
    while any(_alive(w) for w in workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(_alive(w) for w in workers)
    resumed = subprocess.run([*command, "--resume"], capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert len(list(out.glob("initial/*/trial-*/result.json"))) == 4
