"""One trial: a tiny real trial, determinism by seed, static circuits, the seeds, bad specs refused (batches of
trials: test_engine.py)."""
from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest

from tools.experiments.trials import RESULT_FILE, TrialSpec, load_events, run_trial, trial_seed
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
