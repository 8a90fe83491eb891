"""An in-process trial's checkpoints: taking them changes no byte of its result.json or events; a trial killed after
one and run again goes on from it to the same bytes; a snapshot of another trial or other code is not resumed."""
from __future__ import annotations

import json
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import tools.run.inproc
from tools.experiments.provenance import own_sources_sha256
from tools.experiments.remote import pack, run_packed, unpack
from tools.experiments.trials import CHECKPOINT_FILE, EVENTS_FILE, RESULT_FILE, TrialSpec, run_trial
from world.checkpoint import read_snapshot, write_snapshot
from world.protocol.checkpoints import arrays_file

EVERY_S = 30.0
KILL_AFTER_TICK = 1200   # the trial is killed once it has a snapshot at 120 s or later (of 300)


def spec_in(out: Path) -> TrialSpec:
    return TrialSpec(experiment="checkpoint", group="vc", trial=0, seed=21, robot_ids=tuple(f"r{i}" for i in range(6)),
                     controller="vc", sim_seconds=300.0, stable_start=100.0, out_dir=out, bin_s=60.0)


def outputs(out: Path) -> dict[str, bytes]:
    """What a trial's result is: its result.json, events and final Q-tables, as bytes."""
    files = [out / RESULT_FILE, out / EVENTS_FILE, *sorted((out / "qtables").iterdir())]
    return {p.relative_to(out).as_posix(): p.read_bytes() for p in files}


@pytest.fixture(scope="module")
def root(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("trial-checkpoint")


@pytest.fixture(scope="module")
def reference(root) -> dict[str, bytes]:
    """The trial run once without checkpoints, in the directory every test runs it in (result.json names it)."""
    out = root / "trial"
    run_trial(spec_in(out), checkpoint_every_s=None)
    files = outputs(out)
    shutil.rmtree(out)
    return files


@pytest.fixture(scope="module")
def killed(root, reference) -> Path:
    """A copy of the checkpoint the trial had when it was killed (SIGKILL) in mid-run."""
    out = root / "trial"
    code = ("import json, sys; from tools.experiments.trials import TrialSpec, run_trial; "
            f"run_trial(TrialSpec.from_json(json.loads(sys.argv[1])), checkpoint_every_s={EVERY_S})")
    child = subprocess.Popen([sys.executable, "-c", code, json.dumps(spec_in(out).to_json())],
                             stdin=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 300
        while _snapshot_tick(out / CHECKPOINT_FILE) < KILL_AFTER_TICK:
            assert child.poll() is None and time.monotonic() < deadline, "the trial ended or hung before a snapshot"
            time.sleep(0.05)
    finally:
        child.send_signal(signal.SIGKILL)
        child.wait()
    assert not (out / RESULT_FILE).exists()
    kept = root / "killed.pkl"
    shutil.copy(out / CHECKPOINT_FILE, kept)
    shutil.copy(arrays_file(out / CHECKPOINT_FILE), arrays_file(kept))   # the journal the snapshot refers to
    shutil.rmtree(out)
    return kept


def _snapshot_tick(path: Path) -> int:
    return read_snapshot(path)["loop"]["world"]["tick"] if path.is_file() else -1


@pytest.fixture
def resumes(monkeypatch) -> list:
    """The tick each in-process trial (inproc_steps, which run_trial runs) resumed from (None: from the start)."""
    seen: list = []
    real = tools.run.inproc.inproc_steps

    def spy(*args, resume=None, **kwargs):
        seen.append(None if resume is None else resume["loop"]["world"]["tick"])
        return real(*args, resume=resume, **kwargs)

    monkeypatch.setattr(tools.run.inproc, "inproc_steps", spy)
    return seen


def placed(root: Path, checkpoint: Path) -> Path:
    """The trial's directory, fresh, with `checkpoint` (and its store) as its checkpoint.pkl."""
    out = root / "trial"
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir()
    shutil.copy(checkpoint, out / CHECKPOINT_FILE)
    shutil.copy(arrays_file(checkpoint), arrays_file(out / CHECKPOINT_FILE))
    return out


def test_a_trial_that_takes_checkpoints_writes_the_bytes_one_without_does_and_leaves_no_checkpoint(root, reference):
    out = root / "trial"
    shutil.rmtree(out, ignore_errors=True)
    run_trial(spec_in(out), checkpoint_every_s=EVERY_S)
    assert outputs(out) == reference
    assert not (out / CHECKPOINT_FILE).exists() and not arrays_file(out / CHECKPOINT_FILE).exists()


def test_a_killed_trial_run_again_goes_on_from_its_checkpoint_to_the_same_bytes(root, reference, killed, resumes):
    out = placed(root, killed)
    run_trial(spec_in(out), checkpoint_every_s=EVERY_S)
    assert resumes and resumes[0] >= KILL_AFTER_TICK
    assert outputs(out) == reference
    assert not (out / CHECKPOINT_FILE).exists() and not arrays_file(out / CHECKPOINT_FILE).exists()


def test_a_local_workers_trial_goes_on_from_the_checkpoint_in_the_clients_directory(root, reference, killed,
                                                                                     resumes):
    out = placed(root, killed)
    spec = spec_in(out)
    unpack(spec, run_packed(pack(spec, own_sources_sha256(), checkpoint=out / CHECKPOINT_FILE)))
    assert resumes and resumes[0] >= KILL_AFTER_TICK
    assert outputs(out) == reference
    assert not (out / CHECKPOINT_FILE).exists() and not arrays_file(out / CHECKPOINT_FILE).exists()


@pytest.mark.parametrize("spoil", ["other code", "not a snapshot"])
def test_a_checkpoint_of_other_code_or_none_at_all_is_not_resumed(root, reference, killed, resumes, spoil):
    out = placed(root, killed)
    if spoil == "other code":
        snapshot = read_snapshot(out / CHECKPOINT_FILE)
        snapshot["kept"]["trial"]["code"] = "0123456789abcdef"
        write_snapshot(out / CHECKPOINT_FILE, snapshot)
    else:
        (out / CHECKPOINT_FILE).write_bytes(b"half a file")
    run_trial(spec_in(out), checkpoint_every_s=EVERY_S)
    assert resumes == [None]
    assert outputs(out) == reference
