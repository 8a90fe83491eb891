"""A trial as data, for workers that do not see the client's disk: packed on the client, run in a scratch directory."""
from __future__ import annotations

import os
import tempfile
import traceback
from dataclasses import dataclass, replace
from pathlib import Path

from tools.errors import InputError
from tools.experiments.trials import RESULT_FILE, TrialSpec, failure, load_result, run_trial

SCENARIO_FILE = "scenario.toml"


@dataclass(frozen=True)
class PackedTrial:
    """What a worker needs to run a trial: the spec as the client gave it (result.json records it) and its inputs."""
    spec: TrialSpec
    scenario: str | None               # the scenario file's TOML text; None: the paper's
    qtables: dict[str, bytes] | None   # "<id>.json" -> the bytes of each robot's input Q-table; None: random tables
    code: str                          # the client's provenance.sources_sha256(): a worker with other code refuses
    checkpoint: str | None = None      # where the trial keeps its snapshots when the worker shares the client's disk
                                       # (a local cluster): the client's out_dir/checkpoint.pkl; None: no snapshots


@dataclass(frozen=True)
class TrialFiles:
    """What a worker sends back: the files the trial wrote, by path relative to its directory, or its traceback."""
    out: dict[str, bytes]              # under spec.out_dir; result.json among them
    qtables_out: dict[str, bytes]      # under spec.qtables_out, when the spec names one
    error: str | None = None


# ---------------------------------------------------------------- on the client
def pack(spec: TrialSpec, code: str, checkpoint: Path | None = None) -> PackedTrial:
    """The spec with its input files' contents; a missing input is an InputError naming the client's path.
    `checkpoint`: the trial's snapshots go there (only for a worker that sees the client's disk)."""
    scenario = None
    if spec.scenario is not None:
        try:
            scenario = Path(spec.scenario).read_text()
        except OSError as exc:
            raise InputError(f"{spec.scenario}: cannot read the scenario file: {exc.strerror}") from None
    qtables = None
    if spec.qtables_in is not None:
        qtables = {}
        for rid in spec.robot_ids:
            path = Path(spec.qtables_in) / f"{rid}.json"
            if not path.is_file():
                raise InputError(f"{path}: no such Q-table file")
            qtables[path.name] = path.read_bytes()
    return PackedTrial(spec, scenario, qtables, code, None if checkpoint is None else str(Path(checkpoint).resolve()))


def unpack(spec: TrialSpec, files: TrialFiles) -> dict:
    """Write a worker's files into the spec's directories (result.json last, atomically); the result record."""
    if files.error is not None:
        return failure(spec, files.error)
    out = Path(spec.out_dir)
    for name, data in files.out.items():
        if name != RESULT_FILE:
            _write(out / name, data)
    for name, data in files.qtables_out.items():
        _write(Path(spec.qtables_out) / name, data)   # type: ignore[arg-type]
    tmp = out / (RESULT_FILE + ".tmp")
    _write(tmp, files.out[RESULT_FILE])
    tmp.replace(out / RESULT_FILE)   # resume counts a trial as done only once every other file is in place
    return load_result(out)   # type: ignore[return-value]


def _write(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data)


# ---------------------------------------------------------------- on a worker
def run_packed(task: PackedTrial) -> TrialFiles:
    """The worker's entry: the trial run in a scratch directory, its files read back; a failure as its traceback."""
    from tools.experiments.provenance import own_sources_sha256

    os.environ.setdefault("MPLBACKEND", "Agg")
    if task.code != own_sources_sha256():
        return TrialFiles({}, {}, error=f"the worker on {os.uname().nodename} runs other vchain code than the "
                                        f"client (trial sources {own_sources_sha256()}, the client's {task.code}); "
                                        f"install the same version on every host\n")
    with tempfile.TemporaryDirectory(prefix="vchain-trial-", dir=_scratch_root()) as tmp:
        try:
            local = place(task, Path(tmp))
            if task.checkpoint is None:   # snapshots in the scratch directory would go with it
                run_trial(local, record_as=task.spec, checkpoint_every_s=None)
            else:
                run_trial(local, record_as=task.spec, checkpoint=Path(task.checkpoint))
        except Exception:
            return TrialFiles({}, {}, error=traceback.format_exc())
        qtables_out = _read_tree(local.qtables_out) if local.qtables_out is not None else {}
        return TrialFiles(_read_tree(local.out_dir), qtables_out)


def place(task: PackedTrial, root: Path) -> TrialSpec:
    """Write the task's inputs under root; the spec with root's paths in place of the client's."""
    spec = task.spec
    root.mkdir(parents=True, exist_ok=True)
    local = replace(spec, out_dir=root / "out",
                    qtables_out=None if spec.qtables_out is None else root / "qtables-out")
    if task.scenario is not None:
        (root / SCENARIO_FILE).write_text(task.scenario)
        local = replace(local, scenario=root / SCENARIO_FILE)
    if task.qtables is not None:
        for name, data in task.qtables.items():
            _write(root / "qtables-in" / name, data)
        local = replace(local, qtables_in=root / "qtables-in")
    return local


def _read_tree(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(Path(root).rglob("*")) if p.is_file()}


def _scratch_root() -> str | None:
    """The Dask worker's own directory, which Dask purges when a killed worker leaves it behind; else the temp dir."""
    try:
        from distributed import get_worker

        return get_worker().local_directory
    except (ImportError, ValueError):
        return None
