"""The engine on a real local Dask cluster: results in order, failures kept, resume, and the files a trial writes
through a worker's scratch directory byte for byte those of the trial run here (the stopping and worker-kill tests
are in tests/integration/test_dask_engine.py)."""
from __future__ import annotations

import json
import shutil
import time
from dataclasses import replace
from pathlib import Path

import pytest

from tools.errors import InputError
from tools.experiments.engine import CONNECT_TIMEOUT_S, Engine
from tools.experiments.trials import (ERROR_FILE, RESULT_FILE, TIMING_FILE, ResumeMismatch, TrialSpec, failures,
                                      run_trial, trial_seed)
from world.protocol.session import free_port


def tiny(out: Path, **kw) -> TrialSpec:
    base = dict(experiment="test", group="vc", trial=0, seed=7, robot_ids=("r0", "r1"), controller="vc",
                sim_seconds=30.0, stable_start=10.0, out_dir=out, bin_s=30.0, windows=(("early", 0.0, 10.0),))
    base.update(kw)
    return TrialSpec(**base)


def files_of(root: Path) -> dict[str, bytes]:
    """Every file under root but timing.json (wall-clock seconds), by relative path."""
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file() and p.name != TIMING_FILE}


@pytest.fixture(scope="module")
def engine():
    with Engine(jobs=2) as e:   # one cluster for the module, as one command runs many batches on one engine
        yield e


def test_results_come_in_spec_order_and_a_failure_is_kept(engine, tmp_path):
    specs = [tiny(tmp_path / f"t{i}", trial=i, seed=trial_seed(1, "test:vc", i)) for i in range(3)]
    bad = tiny(tmp_path / "bad", trial=3, qtables_in=tmp_path / "no-such-dir")
    results = engine.run([*specs, bad], desc="test")
    assert [r["spec"]["trial"] for r in results] == [0, 1, 2, 3]
    assert failures(results) == [results[3]]
    assert "no such Q-table file" in results[3]["error"]
    assert "Traceback" in (tmp_path / "bad" / ERROR_FILE).read_text()
    assert not (tmp_path / "bad" / RESULT_FILE).exists()
    for spec, result in zip(specs, results):
        assert json.loads((spec.out_dir / RESULT_FILE).read_text()) == result
        assert sorted(p.name for p in (spec.out_dir / "qtables").iterdir()) == ["r0.json", "r1.json"]


def test_resume_skips_finished_trials_and_refuses_other_settings(engine, tmp_path):
    specs = [tiny(tmp_path / f"t{i}", trial=i, seed=trial_seed(2, "test:vc", i)) for i in range(2)]
    engine.run(specs[:1])
    stamp = (tmp_path / "t0" / RESULT_FILE).stat().st_mtime_ns
    results = engine.run(specs, resume=True)
    assert (tmp_path / "t0" / RESULT_FILE).stat().st_mtime_ns == stamp     # not run again
    assert (tmp_path / "t1" / RESULT_FILE).is_file()
    assert [r["spec"]["trial"] for r in results] == [0, 1] and not failures(results)
    with pytest.raises(ResumeMismatch):
        engine.run([replace(specs[0], seed=99)], resume=True)


def test_a_trial_through_a_worker_writes_the_bytes_it_writes_here(engine, tmp_path):
    """With a scenario file, input Q-tables and a separate Q-table directory: what the worker's scratch copy of
    the inputs gives, and the client's paths recorded in result.json."""
    start = tmp_path / "start"
    run_trial(tiny(start, seed=3))   # input Q-tables for the next trial
    scenario = tmp_path / "world.toml"
    scenario.write_text("[referee]\ncircuit_values = [15.0, 13.0]\n")
    spec = tiny(tmp_path / "t", seed=4, qtables_in=start / "qtables", scenario=scenario, values=(13.0, 15.0),
                qtables_out=tmp_path / "tables")
    run_trial(spec)
    here = files_of(spec.out_dir), files_of(tmp_path / "tables")
    shutil.rmtree(spec.out_dir)
    shutil.rmtree(tmp_path / "tables")
    (result,) = engine.run([spec])
    assert "error" not in result, result.get("error")
    assert (files_of(spec.out_dir), files_of(tmp_path / "tables")) == here
    assert sorted(here[1]) == ["r0.json", "r1.json"] and RESULT_FILE in here[0]
    assert result["spec"]["qtables_in"] == str(start / "qtables") and result["spec"]["scenario"] == str(scenario)


def test_an_unreachable_scheduler_is_an_input_error_within_seconds():
    address = f"tcp://127.0.0.1:{free_port()}"   # nobody listens there
    started = time.monotonic()
    with pytest.raises(InputError, match="cannot reach a Dask scheduler at " + address):
        with Engine(scheduler=address):
            pass
    assert time.monotonic() - started < CONNECT_TIMEOUT_S + 5


def test_a_trial_finished_in_another_checkout_resumes_with_the_same_packaged_scenario_only():
    from tools.experiments.trials import finished_result, load_result
    from world.protocol.scenario import scenario_path

    committed = Path(__file__).parents[3] / "experiments" / "block-ends" / "initial" / "vc" / "trial-000"
    stored = TrialSpec.from_json(load_result(committed)["spec"])
    assert "/world/scenarios/" in str(stored.scenario) and stored.scenario != scenario_path("block-ends").resolve()
    here = replace(stored, out_dir=committed, scenario=scenario_path("block-ends").resolve())
    assert finished_result(here)["spec"]["seed"] == stored.seed
    for other in (scenario_path("block-1.85").resolve(), committed / "block-ends.toml"):
        with pytest.raises(ResumeMismatch):
            finished_result(replace(here, scenario=other))
