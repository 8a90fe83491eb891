"""One trial of an experiment, and many of them in parallel.

A trial is described completely by a frozen `TrialSpec`; `run_trial(spec)` runs it (in this process with the
in-process transport, or as real processes over Zenoh through `vchain run`) and writes into the spec's directory:

- `result.json`   the summaries (stable period, convergence period, whole trial in bins, extra windows), final
                  Q-tables, each robot's dedicated circuit, avoidances and arrivals per robot (over the whole
                  trial, and over the traversals completed in the stable period: `avoidances_stable`,
                  `arrivals_stable`), occupancy counts for completion-frequency estimates. Fully determined by
                  the spec (no wall-clock data).
- `timing.json`   wall-clock seconds of the trial.
- `qtables/`      each learning robot's final Q-table (`<id>.json`, the project's Q-table format).
- `events.msgpack.gz`  the world's event payloads in publish order, for re-analysis.
- `error.txt`     the traceback, if the trial raised (and then no result.json).
- `checkpoint.pkl` while an in-process trial runs: its snapshot every CHECKPOINT_EVERY_S simulated seconds (with the
                  events and tallies gathered so far). A trial run again without its result.json goes on from there,
                  to the same result.json and events, byte for byte; the file goes once the result is written.
- `checkpoint.arrays` beside it: the world's journal, each packed step written once (world/protocol/checkpoints.py's
                  ArrayStore), so a snapshot costs the same at the end of a trial as at its start.

Batches of trials go through the engine (tools/experiments/engine.py), which runs each trial on a Dask worker
in a scratch directory (tools/experiments/remote.py) and writes its files back here.
"""
from __future__ import annotations

import gzip
import json
import os
import signal
import subprocess
import sys
import time
import zlib
from collections.abc import Generator
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path

import msgpack
import numpy as np

from world import protocol as wire
from world.protocol.checkpoints import arrays_file

RESULT_FILE = "result.json"
ERROR_FILE = "error.txt"
TIMING_FILE = "timing.json"
EVENTS_FILE = "events.msgpack.gz"
CHECKPOINT_FILE = "checkpoint.pkl"
CHECKPOINT_EVERY_S = 600.0   # simulated s; a snapshot of six robots costs milliseconds, an hour of them seconds
RESULT_VERSION = 1
CONTROLLERS = ("vc", "random", "static")
TRANSPORTS = ("inproc", "zenoh")


class ResumeMismatch(ValueError):
    """--resume found a finished trial whose spec differs from the one asked for now."""


@dataclass(frozen=True)
class TrialSpec:
    experiment: str                          # e.g. "initial"
    group: str                               # "vc" (the learning group A), "random" (R), "static" (S), ...
    trial: int                               # index within the experiment
    seed: int                                # world and agents (agents combine it with their id)
    robot_ids: tuple[str, ...]
    controller: str                          # "vc" | "random" | "static"
    sim_seconds: float
    stable_start: float                      # simulated seconds: the stable period is [stable_start, end]
    out_dir: Path
    circuits: tuple[int, ...] | None = None  # static: each robot's circuit, in robot_ids order
    qtables_in: Path | None = None           # directory of <id>.json to start from; None: random Q-tables
    qtables_out: Path | None = None          # where to save the final tables; None: out_dir/qtables
    values: tuple[float, ...] | None = None  # task values at the start; None: the scenario's
    bin_s: float = 300.0                     # width of the performance bins of the whole-trial summary
    windows: tuple[tuple[str, float, float], ...] = ()   # extra named summaries (name, start s, end s)
    transport: str = "inproc"
    removed: str | None = None               # the robot left out relative to the source trial (bookkeeping)
    source: str | None = None                # the trial whose Q-tables this one starts from (bookkeeping)
    scenario: Path | None = None             # scenario TOML; None: the paper's
    distraction: tuple[float, float, int] | None = None   # (per robot-hour, simulated s, schedule seed)
    legs: bool = False                       # also record avoidances by kind of leg (tools/experiments/margins.py)

    def __post_init__(self):
        if self.controller not in CONTROLLERS:
            raise ValueError(f"unknown controller {self.controller!r}")
        if self.transport not in TRANSPORTS:
            raise ValueError(f"unknown transport {self.transport!r}")
        if not self.robot_ids or not all(wire.valid_robot_id(r) for r in self.robot_ids):
            raise ValueError(f"bad robot ids {self.robot_ids!r}")
        if self.controller == "static" and (self.circuits is None or len(self.circuits) != len(self.robot_ids)):
            raise ValueError("a static trial needs one circuit per robot")
        if not (self.sim_seconds > 0 and 0 <= self.stable_start < self.sim_seconds):
            raise ValueError(f"need 0 <= stable_start < sim_seconds, got {self.stable_start}, {self.sim_seconds}")

    @property
    def qtables_dir(self) -> Path:
        return Path(self.qtables_out) if self.qtables_out is not None else Path(self.out_dir) / "qtables"

    @property
    def name(self) -> str:
        return f"{self.experiment}/{self.group}/trial {self.trial}"

    def to_json(self) -> dict:
        record = asdict(self)
        for key in ("out_dir", "qtables_in", "qtables_out", "scenario"):
            if record[key] is not None:
                record[key] = str(record[key])
        for key in ("robot_ids", "circuits", "values"):
            if record[key] is not None:
                record[key] = list(record[key])
        record["windows"] = [list(w) for w in self.windows]
        if self.distraction is None:   # absent, so that the specs (and results) of other trials stay as they were
            del record["distraction"]
        else:
            record["distraction"] = list(self.distraction)
        if not self.legs:   # likewise
            del record["legs"]
        return record

    @classmethod
    def from_json(cls, record: dict) -> "TrialSpec":
        known = {f.name for f in fields(cls)}
        kw = {k: v for k, v in record.items() if k in known}
        for key in ("out_dir", "qtables_in", "qtables_out", "scenario"):
            if kw.get(key) is not None:
                kw[key] = Path(kw[key])
        for key in ("robot_ids", "circuits", "values", "distraction"):
            if kw.get(key) is not None:
                kw[key] = tuple(kw[key])
        kw["windows"] = tuple((str(n), float(a), float(b)) for n, a, b in kw.get("windows", ()))
        return cls(**kw)


def trial_seed(base_seed: int, experiment: str, trial: int) -> int:
    """A 31-bit seed from the base seed, the experiment's name (and group, e.g. 'initial:random') and the index."""
    entropy = [int(base_seed) % (1 << 63), zlib.crc32(experiment.encode()), int(trial)]
    return int(np.random.SeedSequence(entropy).generate_state(1, np.uint32)[0] >> 1)


# ---------------------------------------------------------------- one trial
def run_trial(spec: TrialSpec, record_as: TrialSpec | None = None, checkpoint: Path | None = None,
              checkpoint_every_s: float | None = CHECKPOINT_EVERY_S) -> dict:
    """Run one trial, write its files (see the module docstring) and return the result record.

    `record_as` is the spec result.json records instead of `spec`: the client's, with its paths, when a worker runs
    the trial in a scratch directory with the same inputs. An in-process trial snapshots itself every
    `checkpoint_every_s` simulated seconds (None: never) into `checkpoint` (default: out_dir/checkpoint.pkl), and
    goes on from a snapshot found there that is of this spec and this code.
    """
    from tools.run.inproc import drain

    return drain(trial_steps(spec, record_as, checkpoint, checkpoint_every_s))


def trial_steps(spec: TrialSpec, record_as: TrialSpec | None = None, checkpoint: Path | None = None,
                checkpoint_every_s: float | None = CHECKPOINT_EVERY_S) -> Generator[None, None, dict]:
    """run_trial as a generator that pauses every few ticks of an in-process trial (inproc_steps), so that two
    trials can run in turns in one process; it returns the result record."""
    out = Path(spec.out_dir)
    checkpoint = Path(checkpoint) if checkpoint is not None else out / CHECKPOINT_FILE
    out.mkdir(parents=True, exist_ok=True)
    for stale in (RESULT_FILE, ERROR_FILE):
        (out / stale).unlink(missing_ok=True)
    if spec.controller == "vc":
        spec.qtables_dir.mkdir(parents=True, exist_ok=True)
    started = time.monotonic()
    scenario = _scenario(spec)
    if spec.transport == "inproc":
        plan = _CheckpointPlan(checkpoint, checkpoint_every_s, _trial_identity(record_as or spec, scenario))
        payloads, avoidances, tallies = yield from _inproc_steps(spec, scenario, plan)
    else:
        payloads, avoidances, tallies = _run_zenoh(spec)
    events = [wire.decode(p) for p in payloads]
    result = build_result(spec, scenario, events, avoidances, tallies)
    if record_as is not None:
        result["spec"] = record_as.to_json()
    with open(out / EVENTS_FILE, "wb") as raw, gzip.GzipFile(fileobj=raw, mode="wb", mtime=0) as f:
        f.write(msgpack.packb(payloads, use_bin_type=True))
    _write_json(out / TIMING_FILE, {"wall_seconds": time.monotonic() - started, "transport": spec.transport})
    _write_json(out / RESULT_FILE, result)
    checkpoint.unlink(missing_ok=True)
    arrays_file(checkpoint).unlink(missing_ok=True)
    return result


def _scenario(spec: TrialSpec):
    from world.protocol.scenario import load, validate

    scenario = load(spec.scenario)
    if spec.values is not None:
        scenario = validate(scenario.with_values(tuple(float(v) for v in spec.values)))
    return scenario


def _agent_options(spec: TrialSpec) -> list:
    from robot_agent.node import AgentOptions

    circuits = spec.circuits or (1,) * len(spec.robot_ids)
    learning = spec.controller == "vc"
    return [AgentOptions(robot_id=r, controller=spec.controller, circuit=c, seed=spec.seed,
                         qtable=None if spec.qtables_in is None else Path(spec.qtables_in) / f"{r}.json",
                         save_qtable=spec.qtables_dir / f"{r}.json" if learning else None)
            for r, c in zip(spec.robot_ids, circuits)]


Tallies = dict[str, list[tuple[int, int]]]   # robot -> (stamp_ns, avoidances so far) at each of its decisions


@dataclass(frozen=True)
class _CheckpointPlan:
    path: Path
    every_s: float | None   # None: no snapshots (one found at path is still resumed)
    identity: dict          # what a snapshot must have been taken of to be resumed


def _trial_identity(spec: TrialSpec, scenario) -> dict:
    """The spec (without its paths), the scenario's contents and the trial sources' hash."""
    from tools.experiments.provenance import own_sources_sha256

    return {"spec": _comparable(json.loads(json.dumps(spec.to_json()))), "scenario": scenario.to_dict(),
            "code": own_sources_sha256()}


def _resumable(plan: _CheckpointPlan) -> dict | None:
    """The snapshot at plan.path if there is one of this trial; else None (the trial starts from zero)."""
    from world.checkpoint import SnapshotError, read_snapshot

    if not plan.path.is_file():
        return None
    try:
        snapshot = read_snapshot(plan.path)
    except SnapshotError:
        return None
    kept = snapshot.get("kept")
    return snapshot if isinstance(kept, dict) and kept.get("trial") == plan.identity else None


def _inproc_steps(spec: TrialSpec, scenario,
                  plan: _CheckpointPlan) -> Generator[None, None, tuple[list[bytes], dict[str, int], Tallies]]:
    from tools.run.inproc import Checkpoints, inproc_steps

    prefix = f"{wire.DEFAULT_NAMESPACE}/world/event/"
    resume = _resumable(plan)
    payloads: list[bytes] = resume["kept"]["payloads"] if resume else []
    tallies: Tallies = resume["kept"]["tallies"] if resume else {}
    checkpoints = None
    if plan.every_s is not None:
        plan.path.parent.mkdir(parents=True, exist_ok=True)
        checkpoints = Checkpoints(plan.path, plan.every_s,
                                  keep=lambda: {"trial": plan.identity, "payloads": payloads, "tallies": tallies})

    def on_message(key: str, msg) -> None:
        if key.startswith(prefix):
            payloads.append(wire.encode(msg))
        elif key.endswith("/status"):
            tallies.setdefault(msg.robot_id, []).append((msg.stamp_ns, msg.avoidances))

    result = yield from inproc_steps(scenario, _agent_options(spec), spec.seed, spec.sim_seconds,
                                     on_message=on_message, distractions=distractions_of(spec),
                                     checkpoints=checkpoints, resume=resume)
    avoidances = {rid: int(agent.tally.avoidances) for rid, agent in result.agents.items()}
    return payloads, avoidances, tallies


def distractions_of(spec: TrialSpec) -> tuple:
    """The trial's distraction schedule (empty without one): from its seed, as `vchain run` makes it."""
    from tools.run.distraction import schedule

    if spec.distraction is None:
        return ()
    rate, seconds, seed = spec.distraction
    return schedule(spec.robot_ids, rate, seconds, spec.sim_seconds, int(seed))


def _run_zenoh(spec: TrialSpec) -> tuple[list[bytes], dict[str, int], Tallies]:
    """The same trial as real processes: `vchain run --transport zenoh ... --record`, then read its recording."""
    from tools.recording.reader import read_recording

    runs = Path(spec.out_dir) / "zenoh"
    runs.mkdir(exist_ok=True)
    argv = [sys.executable, "-m", "tools", "run", "--transport", "zenoh", "--ids", ",".join(spec.robot_ids),
            "--seed", str(spec.seed), "--sim-seconds", repr(float(spec.sim_seconds)),
            "--controller", spec.controller, "--save-qtables", str(spec.qtables_dir), "--record",
            "--out", str(runs), "--namespace", f"exp_{os.getpid()}_{spec.trial}"]
    if spec.qtables_in is not None:
        argv += ["--qtables", str(spec.qtables_in)]
    if spec.values is not None:
        argv += ["--values", ",".join(repr(float(v)) for v in spec.values)]
    if spec.scenario is not None:
        argv += ["--scenario", str(spec.scenario)]
    if spec.distraction is not None:
        rate, seconds, seed = spec.distraction
        argv += ["--distraction-rate", repr(rate), "--distraction-seconds", repr(seconds),
                 "--distraction-seed", str(int(seed))]
    if spec.controller == "static":
        circuits = list(spec.circuits)
        if circuits != sorted(circuits):
            raise ValueError("over zenoh, static circuits must be in robot order (high-value circuit first)")
        argv += ["--allocation", ":".join(str(circuits.count(c)) for c in range(1, max(circuits) + 1))]
        if max(circuits) < 2:
            argv[-1] += ":0"
    log_path = Path(spec.out_dir) / "zenoh-run.log"
    with open(log_path, "wb") as log:
        child = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                 env=dict(os.environ, PYTHONUNBUFFERED="1"))
        try:
            status = child.wait()
        except BaseException:   # Ctrl-C: let `vchain run` stop its world and robots in order
            child.send_signal(signal.SIGINT)
            try:
                child.wait(30.0)
            except subprocess.TimeoutExpired:
                child.terminate()
                child.wait()
            raise
    text = log_path.read_text(errors="replace")
    if status != 0:
        tail = "\n".join(text.strip().splitlines()[-5:])
        raise RuntimeError(f"vchain run exited with status {status}:\n{tail}")
    run_dir = next((Path(line.split(":", 1)[1].strip()) for line in text.splitlines()
                    if line.startswith("run directory:")), None)
    if run_dir is None or not (run_dir / "run.mcap").is_file():
        raise RuntimeError(f"vchain run did not report a run directory with a recording (log: {log_path})")
    payloads: list[bytes] = []
    avoidances: dict[str, int] = {}
    tallies: Tallies = {}
    for topic, _, payload in read_recording(run_dir / "run.mcap"):
        if "/world/event/" in topic:
            payloads.append(bytes(payload))
        elif topic.endswith("/status"):
            try:
                status_msg = wire.decode(payload, wire.AgentStatus)
            except wire.ProtocolError:
                continue
            avoidances[status_msg.robot_id] = status_msg.avoidances
            tallies.setdefault(status_msg.robot_id, []).append((status_msg.stamp_ns, status_msg.avoidances))
    (run_dir / "run.mcap").unlink()   # sensor data of hours is gigabytes; the events are kept in EVENTS_FILE
    return payloads, avoidances, tallies


# ---------------------------------------------------------------- the record
def build_result(spec: TrialSpec, scenario, events: list, avoidances: dict[str, int],
                 tallies: Tallies | None = None) -> dict:
    from robot_agent.agent import actions_of
    from robot_agent.policies import load_qtable
    from tools.analysis.states import summarize
    from tools.experiments.allocation import occupancy

    actions = actions_of(scenario)
    values = tuple(scenario.referee.circuit_values)
    high = 1 + int(np.argmax(values))
    stable = summarize(events, start_s=spec.stable_start, bin_s=spec.bin_s)
    convergence = summarize(events, start_s=0.0, end_s=spec.stable_start, bin_s=spec.bin_s)
    whole = summarize(events, bin_s=spec.bin_s)
    windows = {name: summarize(events, start_s=a, end_s=b, bin_s=spec.bin_s).to_json()
               for name, a, b in spec.windows}
    stable_ns = int(spec.stable_start * 1_000_000_000)
    arrivals = {r: {"pickups": 0, "deliveries": 0} for r in spec.robot_ids}
    arrivals_stable = {r: {"pickups": 0, "deliveries": 0} for r in spec.robot_ids}
    last_circuit: dict[str, int] = {}
    for e in events:
        if isinstance(e, wire.ArrivalEvent):
            kind = "deliveries" if e.delivery else "pickups"
            arrivals.setdefault(e.robot_id, {"pickups": 0, "deliveries": 0})[kind] += 1
            if e.stamp_ns >= stable_ns:
                arrivals_stable.setdefault(e.robot_id, {"pickups": 0, "deliveries": 0})[kind] += 1
            last_circuit[e.robot_id] = e.circuit
    qtables, dedicated = {}, {}
    for i, rid in enumerate(spec.robot_ids):
        start_q = load_qtable(Path(spec.qtables_in) / f"{rid}.json", actions) if spec.qtables_in else None
        end_q = None
        if spec.controller == "vc":
            end_q = load_qtable(spec.qtables_dir / f"{rid}.json", actions)
            qtables[rid] = end_q.tolist()
        dedicated[rid] = {
            "greedy_circuit": greedy_circuit(end_q, actions) if end_q is not None else
            (spec.circuits[i] if spec.controller == "static" else None),
            "greedy_circuit_at_start": greedy_circuit(start_q, actions) if start_q is not None else None,
            "greedy_policy": greedy_policy(end_q, actions) if end_q is not None else None,
            "greedy_policy_at_start": greedy_policy(start_q, actions) if start_q is not None else None,
            "q_source": source_values(end_q, actions) if end_q is not None else None,
            "last_circuit": last_circuit.get(rid),
        }
    return {
        "version": RESULT_VERSION,
        "spec": spec.to_json(),
        "values": list(values),
        "high_circuit": high,
        "stable": stable.to_json(),
        "convergence": convergence.to_json(),
        "whole": whole.to_json(),
        "windows": windows,
        "qtables": qtables,
        "actions": [a.name for a in actions],
        "dedicated": dedicated,
        "avoidances": {r: int(avoidances.get(r, 0)) for r in spec.robot_ids},
        "arrivals": arrivals,
        "avoidances_stable": None if tallies is None else
        {r: avoidances_between_decisions(tallies.get(r, []), stable_ns) for r in spec.robot_ids},
        "arrivals_stable": arrivals_stable,
        "occupancy_stable": occupancy(events, start_s=spec.stable_start),
        **({"legs_stable": leg_avoidances(events, tallies, stable_ns)} if spec.legs and tallies is not None else {}),
    }


def leg_avoidances(events: list, tallies: Tallies, start_ns: int) -> dict[str, dict[str, list[int]]]:
    """Per robot, its legs that ended at or after start_ns by kind, as [legs, avoidances]: "own source" (a leg from
    an arrival on one circuit to a source of the same), "change source" (to a source of the other), "own sink" and
    "change sink". A leg's avoidances are the robot's count at the decision that ended it less the count at the
    decision that began it (its status at each arrival, `tallies`)."""
    count_at = {rid: dict(tally) for rid, tally in tallies.items()}
    last: dict[str, tuple[int, int]] = {}   # robot -> (circuit of its last arrival, when)
    out: dict[str, dict[str, list[int]]] = {}
    for e in events:
        if not isinstance(e, wire.ArrivalEvent):
            continue
        before, counts = last.get(e.robot_id), count_at.get(e.robot_id, {})
        last[e.robot_id] = (e.circuit, e.stamp_ns)
        if before is None or e.stamp_ns < start_ns or e.stamp_ns not in counts or before[1] not in counts:
            continue
        kind = f"{'own' if before[0] == e.circuit else 'change'} {'sink' if e.delivery else 'source'}"
        cell = out.setdefault(e.robot_id, {}).setdefault(kind, [0, 0])
        cell[0] += 1
        cell[1] += int(counts[e.stamp_ns] - counts[before[1]])
    return out


def avoidances_between_decisions(tally: list[tuple[int, int]], start_ns: int) -> int:
    """Avoidances during the traversals that ended at or after start_ns, up to the robot's last decision.

    `tally` is the robot's (stamp_ns, avoidances so far) at each decision (its status messages, one per arrival and
    one at the start). A traversal runs from one decision to the next, so the traversals ending at or after
    start_ns begin at the last decision before it; the count there is subtracted from the count at the last
    decision. The avoidances of the unfinished last traversal are left out, as its arrival is.
    """
    if not tally:
        return 0
    before = [count for stamp, count in tally if stamp < start_ns]
    return int(tally[-1][1] - (before[-1] if before else 0))


def greedy_circuit(q: np.ndarray | None, actions) -> int | None:
    """The circuit of the greedy action when not carrying: argmax over the applicable (source) actions of Q[0]."""
    if q is None:
        return None
    sources = [a for a in actions if a.role == "source"]
    return max(sources, key=lambda a: (q[0, a.index], -a.index)).circuit


def greedy_policy(q: np.ndarray | None, actions) -> str | None:
    """'s->k': the circuit of the greedy source action (not carrying) and of the greedy sink action (carrying).

    With the paper's one-bit state a policy may pick up on one circuit and deliver on the other ('2->1').
    """
    if q is None:
        return None
    def best(role: str, state: int) -> int:
        return max((a for a in actions if a.role == role), key=lambda a: (q[state, a.index], -a.index)).circuit
    return f"{best('source', 0)}->{best('sink', 1)}"


def source_values(q: np.ndarray, actions) -> dict[str, float]:
    """Q[not carrying, approach source n] per circuit n."""
    return {str(a.circuit): float(q[0, a.index]) for a in actions if a.role == "source"}


def _write_json(path: Path, record) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(record, indent=1))
    tmp.replace(path)


def load_result(trial_dir: Path) -> dict | None:
    path = Path(trial_dir) / RESULT_FILE
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text())
    except ValueError:
        return None


def load_events(trial_dir: Path) -> list:
    with gzip.open(Path(trial_dir) / EVENTS_FILE, "rb") as f:
        return [wire.decode(p) for p in msgpack.unpackb(f.read(), raw=False)]


# ---------------------------------------------------------------- many trials
def failure(spec: TrialSpec, text: str) -> dict:
    """The record of a trial that did not finish; its text (a traceback) also goes to the trial's error.txt."""
    try:
        Path(spec.out_dir).mkdir(parents=True, exist_ok=True)
        (Path(spec.out_dir) / ERROR_FILE).write_text(text)
    except OSError:
        pass
    return {"spec": spec.to_json(), "error": text}


def finished_result(spec: TrialSpec) -> dict | None:
    """The stored result of this spec, if the trial finished before; a different stored spec is an error."""
    result = load_result(spec.out_dir)
    if result is None:
        return None
    if _comparable(result.get("spec") or {}) != _comparable(json.loads(json.dumps(spec.to_json()))):
        raise ResumeMismatch(f"{spec.out_dir} holds a finished trial with other settings "
                             f"(seed, duration, robots or inputs differ); use another --out or drop --resume")
    return result


_PATH_FIELDS = ("out_dir", "qtables_in", "qtables_out", "source")


def _comparable(record: dict) -> dict:
    """A stored spec without its paths, so that a moved or differently spelt --out still resumes; a packaged
    scenario by its name, so that trials run in another checkout (a worktree, a fresh clone) resume too."""
    comparable = {k: v for k, v in record.items() if k not in _PATH_FIELDS}
    scenario = comparable.get("scenario")
    if scenario is not None and Path(scenario).parent.parts[-2:] == ("world", "scenarios"):
        comparable["scenario"] = f"packaged:{Path(scenario).name}"
    return comparable


def failures(results: list[dict]) -> list[dict]:
    return [r for r in results if "error" in r]


def with_dir(spec: TrialSpec, out_dir: Path) -> TrialSpec:
    return replace(spec, out_dir=Path(out_dir))
