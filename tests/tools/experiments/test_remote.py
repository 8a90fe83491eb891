"""A trial as data, without Dask: its inputs packed, placed in a scratch directory and its files written back."""
from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest

from tools.errors import InputError
from tools.experiments.provenance import own_sources_sha256
from tools.experiments.remote import SCENARIO_FILE, TrialFiles, pack, place, run_packed, unpack
from tools.experiments.trials import ERROR_FILE, RESULT_FILE, TrialSpec


def spec_in(out: Path, **kw) -> TrialSpec:
    base = dict(experiment="test", group="random", trial=0, seed=5, robot_ids=("r0", "r1"), controller="random",
                sim_seconds=20.0, stable_start=5.0, out_dir=out, bin_s=30.0)
    base.update(kw)
    return TrialSpec(**base)


def test_pack_carries_the_inputs_and_place_puts_them_under_the_scratch_root(tmp_path):
    (tmp_path / "q").mkdir()
    for rid in ("r0", "r1"):
        (tmp_path / "q" / f"{rid}.json").write_text(f"table of {rid}")
    (tmp_path / "w.toml").write_text("name = 'w'\n")
    spec = spec_in(tmp_path / "out", controller="vc", group="vc", qtables_in=tmp_path / "q",
                   scenario=tmp_path / "w.toml")
    task = pack(spec, code="abc")
    assert task.spec == spec and task.code == "abc" and task.scenario == "name = 'w'\n"
    assert task.qtables == {"r0.json": b"table of r0", "r1.json": b"table of r1"}
    local = place(task, tmp_path / "scratch")
    assert local.out_dir == tmp_path / "scratch" / "out" and local.qtables_out is None
    assert local.scenario == tmp_path / "scratch" / SCENARIO_FILE and local.scenario.read_text() == "name = 'w'\n"
    assert (local.qtables_in / "r1.json").read_bytes() == b"table of r1"
    assert replace(local, out_dir=spec.out_dir, scenario=spec.scenario, qtables_in=spec.qtables_in) == spec


def test_a_missing_input_names_the_clients_path(tmp_path):
    (tmp_path / "q").mkdir()
    (tmp_path / "q" / "r0.json").write_text("{}")
    with pytest.raises(InputError, match=f"{tmp_path / 'q' / 'r1.json'}: no such Q-table file"):
        pack(spec_in(tmp_path / "out", controller="vc", group="vc", qtables_in=tmp_path / "q"), code="abc")
    with pytest.raises(InputError, match="cannot read the scenario file"):
        pack(spec_in(tmp_path / "out", scenario=tmp_path / "none.toml"), code="abc")


def test_a_worker_with_other_code_refuses_the_trial(tmp_path):
    files = run_packed(pack(spec_in(tmp_path / "out"), code="0" * 16))
    assert files.out == {} and "runs other vchain code than the client" in files.error
    assert own_sources_sha256() in files.error
    assert not (tmp_path / "out").exists()


def test_run_packed_returns_the_files_and_unpack_writes_them_with_result_json_last(tmp_path):
    spec = spec_in(tmp_path / "out")
    files = run_packed(pack(spec, code=own_sources_sha256()))
    assert files.error is None and {RESULT_FILE, "events.msgpack.gz", "timing.json"} <= set(files.out)
    assert json.loads(files.out[RESULT_FILE])["spec"]["out_dir"] == str(spec.out_dir)   # the client's path
    result = unpack(spec, files)
    assert result == json.loads((spec.out_dir / RESULT_FILE).read_text())
    assert not list(spec.out_dir.glob("*.tmp"))
    blocked = tmp_path / "a-file"
    blocked.write_text("")
    late = spec_in(tmp_path / "late", qtables_out=blocked / "tables")   # the Q-tables cannot be written
    with pytest.raises(OSError):
        unpack(late, replace(files, qtables_out={"r0.json": b"{}"}))
    assert (tmp_path / "late" / "events.msgpack.gz").is_file() and not (tmp_path / "late" / RESULT_FILE).exists()
    failed = unpack(spec_in(tmp_path / "failed"), TrialFiles({}, {}, error="Traceback: boom\n"))
    assert failed["error"] == "Traceback: boom\n" and (tmp_path / "failed" / ERROR_FILE).is_file()
