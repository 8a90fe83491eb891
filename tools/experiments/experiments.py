"""`vchain experiment NAME`: the paper's experiments (Sections 6.1-6.4) as batches of trials, then the report.

Layout of OUT (default ./experiments):

    OUT/<experiment>/<group>/trial-NNN/   one trial (result.json, qtables/, events.msgpack.gz, error.txt)
    OUT/<experiment>/experiment.json      how it was run (command, seed, trials, transport, time scale, machine)
    OUT/<experiment>/trials.csv           one row per trial
    OUT/aggregate.json, aggregate.csv     means, sds and tests of every experiment
    OUT/figures/*.png, OUT/report.md      the figures and the report

Groups: vc (the learning group, the paper's A), random (R), static (S).
"""
from __future__ import annotations

import json
import os
import platform
import shutil
import sys
import time
from dataclasses import dataclass, replace
from datetime import datetime, UTC
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from tools.errors import InputError
from tools.experiments import distraction
from tools.experiments.provenance import code_fingerprint
from tools.experiments.trials import ResumeMismatch, TrialSpec, failures, load_result, trial_seed
from world.protocol.scenario import Scenario, ScenarioError, load

if TYPE_CHECKING:
    from tools.experiments.engine import Engine

TIME_SCALES = {"paper": 1.0, "medium": 0.2, "small": 0.02, "tiny": 0.002}
SWAPPED_HOURS = 5.0   # the paper gives 6.4's convergence period (50 min) but not its duration


@dataclass(frozen=True)
class Phase:
    name: str
    section: str
    robots: int                 # robots in the arena
    hours: float                # trial duration at the paper's scale
    convergence_hours: float    # the stable period is the rest
    groups: tuple[str, ...]
    source: str | None = None   # the phase whose final Q-tables this one starts from
    remove: str | None = None   # "high" or "low": which dedicated robot of the source trial to leave out
    swap_values: bool = False
    static_high: int | None = None   # static baseline: robots on the high-value circuit
    title: str = ""
    build: Callable | None = None    # (phase, options) -> (specs, notes) for a phase beyond the paper's


PHASES = {
    "initial": Phase("initial", "6.1", 6, 5.0, 1.25, ("vc", "random"), title="Initial task distribution"),
    "vacancy": Phase("vacancy", "6.2", 5, 7.5, 2.5, ("vc", "random", "static"), source="initial", remove="high",
                     static_high=2, title="Vacancy from robot breakdown"),
    "no-vacancy": Phase("no-vacancy", "6.3", 5, 7.5, 2.5, ("vc", "random", "static"), source="initial",
                        remove="low", static_high=3, title="Breakdown without vacancy"),
    "swap": Phase("swap", "6.4", 5, SWAPPED_HOURS, 50.0 / 60.0, ("vc", "random"), source="vacancy",
                  swap_values=True, title="Changing sub-task values"),
}
PHASES["distraction"] = Phase("distraction", "ext.", 6, 5.0, 1.0, ("vc", "random", "static"), source="initial",
                              static_high=3, title="Distractions: robots that leave and come back")
CALIBRATE = Phase("calibrate", "-", 6, 2.0, 0.25, (), title="Calibration: every static allocation")
ORDER = ("initial", "vacancy", "no-vacancy", "swap")
NAMES = (*ORDER, "all", "distraction", "calibrate")


@dataclass(frozen=True)
class ExperimentOptions:
    """What `vchain experiment` runs: every option but where (the engine's)."""
    name: str                        # one of NAMES
    trials: int = 20                 # per group
    seed: int = 0                    # base seed: each trial's derives from it, the phase, the group and the index
    out: Path = Path("experiments")
    time_scale: float = 1.0          # every duration, convergence period and bin width times this
    transport: str = "inproc"        # "inproc" | "zenoh"
    resume: bool = False
    source: Path | None = None       # where the earlier phase's trials are; None: out
    calibration: Path | None = None  # measured c(n, m), copied to out/calibration.json
    alpha: float = 0.10              # significance level of the t-tests
    scenario: Path | None = None     # scenario TOML of every trial; None: the paper's
    distraction_rate: float = distraction.RATE        # per robot-hour at the paper's scale (phase distraction)
    distraction_seconds: float = distraction.SECONDS  # simulated s at the paper's scale


# ---------------------------------------------------------------- building the specs
def durations(phase: Phase, scale: float) -> dict[str, float]:
    seconds = phase.hours * 3600.0 * scale
    stable = phase.convergence_hours * 3600.0 * scale
    return {"sim_seconds": seconds, "stable_start": stable, "bin_s": max(30.0, 300.0 * scale),
            "early_s": min(stable, max(60.0, 1800.0 * scale)), "scale": scale}


def trial_dir(out: Path, experiment: str, group: str, trial: int) -> Path:
    return out / experiment / group / f"trial-{trial:03d}"


def _spec(phase: Phase, group: str, trial: int, options: ExperimentOptions, ids, d, **kw) -> TrialSpec:
    return TrialSpec(experiment=phase.name, group=group, trial=trial,
                     seed=trial_seed(options.seed, f"{phase.name}:{group}", trial), robot_ids=tuple(ids),
                     controller=kw.pop("controller", group), sim_seconds=d["sim_seconds"],
                     stable_start=d["stable_start"], out_dir=trial_dir(options.out, phase.name, group, trial),
                     bin_s=d["bin_s"], windows=(("early", 0.0, d["early_s"]),), transport=options.transport,
                     scenario=options.scenario, **kw)


def source_trials(phase: Phase, options: ExperimentOptions) -> list[tuple[Path, dict]]:
    """The earlier phase's finished learning trials 0..trials-1, or an InputError naming what is missing."""
    root = options.source or options.out
    found, lacking = [], []
    for i in range(options.trials):
        d = trial_dir(root, phase.source, "vc", i)
        result = load_result(d)
        ids = result["spec"]["robot_ids"] if result else []
        if result is None or not all((d / "qtables" / f"{r}.json").is_file() for r in ids):
            lacking.append(i)
        else:
            found.append((d, result))
    if lacking:
        shown = ", ".join(str(i) for i in lacking[:8]) + (" ..." if len(lacking) > 8 else "")
        raise InputError(f"{phase.name} starts from the Q-tables that {phase.source} trials 0..{options.trials - 1} "
                         f"ended with, but {root / phase.source / 'vc'} lacks trial(s) {shown}; run `vchain "
                         f"experiment {phase.source} --trials {options.trials} --out {root}` first")
    return found


def choose_removal(result: dict, which: str, rng: np.random.Generator) -> tuple[str, str]:
    """A robot dedicated to the high (or low) value circuit, at random; if none, the one leaning most that way."""
    high = int(result["high_circuit"])
    ids = list(result["spec"]["robot_ids"])
    dedicated = result["dedicated"]
    low = next(c for c in sorted({int(c) for r in ids for c in (dedicated[r]["q_source"] or {})}) if c != high)
    target = high if which == "high" else low
    candidates = [r for r in ids if dedicated[r]["greedy_circuit"] == target]
    if candidates:
        return str(rng.choice(candidates)), f"dedicated to the {which}-value circuit (chosen at random among " \
                                            f"{len(candidates)})"
    # over three circuits or more, against the best of the others
    margin = {r: dedicated[r]["q_source"][str(target)] - max(v for c, v in dedicated[r]["q_source"].items()
                                                             if c != str(target)) for r in ids}
    best = max(ids, key=lambda r: (margin[r], -ids.index(r)))
    return best, f"no robot was dedicated to the {which}-value circuit; removed the one whose Q prefers it most"


def removal_rng(seed: int, phase: Phase, trial: int) -> np.random.Generator:
    """What picks the robot that trial `trial` of `phase` starts without: one generator per phase and trial."""
    return np.random.default_rng(trial_seed(seed, f"{phase.name}:removal", trial))


def static_circuits(values, on_high: int, robots: int) -> tuple[int, ...]:
    """A static group's circuits: `on_high` robots on the high-value circuit of `values`, the rest on the other."""
    high = 1 + int(np.argmax(values))
    low = 2 if high == 1 else 1
    return tuple([high] * on_high + [low] * (robots - on_high))


def build_specs(phase: Phase, options: ExperimentOptions) -> tuple[list[TrialSpec], dict]:
    d = durations(phase, options.time_scale)
    specs: list[TrialSpec] = []
    notes: dict = {"removals": {}}
    if phase.name == "initial":
        ids = [f"r{i}" for i in range(phase.robots)]
        for i in range(options.trials):
            for group in phase.groups:
                specs.append(_spec(phase, group, i, options, ids, d))
        return specs, notes
    if phase.name == "calibrate":
        for robots in (6, 5):
            ids = [f"r{i}" for i in range(robots)]
            for h in range(robots + 1):
                group = f"static-{h}-{robots - h}"
                for i in range(options.trials):
                    specs.append(_spec(phase, group, i, options, ids, d, controller="static",
                                       circuits=tuple([1] * h + [2] * (robots - h))))
        return specs, notes
    for i, (src_dir, src) in enumerate(source_trials(phase, options)):
        ids = list(src["spec"]["robot_ids"])
        values = list(src["values"])
        removed = None
        if phase.remove:
            removed, why = choose_removal(src, phase.remove, removal_rng(options.seed, phase, i))
            ids.remove(removed)
            notes["removals"][i] = {"robot": removed, "why": why}
        if phase.swap_values:
            values = values[::-1]
        kw = dict(values=tuple(values), removed=removed, source=str(src_dir))
        if phase.name == "distraction":
            kw["distraction"] = (*distraction.scaled(options.distraction_rate, options.distraction_seconds, d["scale"]),
                                 trial_seed(options.seed, "distraction:schedule", i))   # one for the trial's groups
        for group in phase.groups:
            if group == "vc":
                specs.append(_spec(phase, group, i, options, ids, d, qtables_in=src_dir / "qtables", **kw))
            elif group == "random":
                specs.append(_spec(phase, group, i, options, ids, d, **kw))
            else:
                circuits = static_circuits(values, phase.static_high, len(ids))
                specs.append(_spec(phase, group, i, options, ids, d, circuits=circuits, **kw))
    return specs, notes


# ---------------------------------------------------------------- running
def checked_scenario(options: ExperimentOptions, robot_ids) -> Scenario:
    """The scenario of --scenario (the paper's without), checked to have start poses for robot_ids."""
    try:
        scenario = load(options.scenario)
        scenario.check_robots(list(robot_ids))
    except ScenarioError as exc:
        raise InputError(f"--scenario: {exc}") from None
    return scenario


def initial_phase_meta(out: Path, name: str) -> tuple[dict, Scenario] | None:
    """An experiment's initial-phase record (OUT/<name>/initial/experiment.json) and the scenario it names; None
    before that phase has run."""
    meta_path = out / name / "initial" / "experiment.json"
    if not meta_path.is_file():
        return None
    meta = json.loads(meta_path.read_text())
    return meta, load(meta["scenario"])


def machine() -> dict:
    return {"platform": platform.platform(), "python": platform.python_version(), "cpus": os.cpu_count(),
            "processor": platform.processor() or platform.machine()}


def command_line() -> str:
    argv = sys.argv[:]
    if argv and (argv[0].endswith("vchain") or argv[0].endswith("__main__.py") or argv[0] in ("-m", "-c")):
        argv = ["vchain", *argv[1:]]
    return " ".join(argv)


def run_phase(phase: Phase, options: ExperimentOptions, engine: Engine) -> list[dict]:
    specs, notes = (phase.build or build_specs)(phase, options)
    started = time.monotonic()
    meta = {"name": phase.name, "section": phase.section, "title": phase.title, "command": command_line(),
            "seed": options.seed, "trials": options.trials, "jobs": engine.jobs, "scheduler": engine.scheduler,
            "transport": options.transport, "time_scale": options.time_scale,
            "durations": durations(phase, options.time_scale), "robots": phase.robots, "groups": list(phase.groups),
            "source": phase.source, "scenario": None if options.scenario is None else str(options.scenario),
            "started": datetime.now(UTC).isoformat(timespec="seconds"), "machine": machine(),
            "code": code_fingerprint(), "removals": notes["removals"], "alpha": options.alpha}
    (options.out / phase.name).mkdir(parents=True, exist_ok=True)
    earlier = earlier_record(options.out / phase.name / "experiment.json") if options.resume else {}
    meta.update(first_sitting(earlier, meta))
    try:
        results = engine.run(specs, desc=f"{phase.name} ({phase.section})", resume=options.resume)
    except ResumeMismatch as exc:
        raise InputError(str(exc)) from None
    meta["wall_seconds"] = earlier.get("wall_seconds", 0.0) + time.monotonic() - started
    meta["failures"] = len(failures(results))
    (options.out / phase.name / "experiment.json").write_text(json.dumps(meta, indent=1))
    if phase.name == "calibrate":
        write_calibration(options.out, results)
    return results


def earlier_record(meta_path: Path) -> dict:
    """The phase's record from its earlier sittings ({} without a readable one): a resumed phase reports its whole
    wall time, not the last sitting's."""
    try:
        record = json.loads(meta_path.read_text())
    except (OSError, ValueError):
        return {}
    if not isinstance(record, dict):
        return {}
    wall = record.get("wall_seconds")
    return {**record, "wall_seconds": float(wall) if isinstance(wall, int | float) else 0.0}


SITTING_KEYS = ("command", "jobs", "started", "machine", "code")


def first_sitting(earlier: dict, meta: dict) -> dict:
    """What a resumed phase's record keeps: the first sitting's command, machine and code, which made its first
    trials, and every sitting's in "sittings" (a resume that runs no trial still adds one)."""
    if not earlier:
        return {}
    before = earlier.get("sittings") or [{k: earlier.get(k) for k in SITTING_KEYS}]
    return {**{k: earlier[k] for k in SITTING_KEYS if k in earlier},
            "sittings": [*before, {k: meta[k] for k in SITTING_KEYS}]}


def write_calibration(out: Path, results: list[dict]) -> None:
    from tools.experiments.allocation import completion_table, table_to_json

    ok = [r for r in results if "error" not in r]
    table = completion_table([r["occupancy_stable"] for r in ok])
    record = {"completion_per_min": table_to_json(table),
              "source": f"vchain experiment calibrate: static allocations of 6 and 5 robots, {len(ok)} trials, "
                        f"stable periods, deliveries per simulated minute"}
    (out / "calibration.json").write_text(json.dumps(record, indent=1))


def run_experiment(options: ExperimentOptions, engine: Engine) -> int:
    """`vchain experiment NAME` once its options are checked: the phases in order into options.out, the report
    after each; 1 when a trial failed (later phases are then not run)."""
    names = list(ORDER) if options.name == "all" else [options.name]
    first = PHASES.get(names[0])
    if first is not None and first.source is not None:
        source_trials(first, options)   # fail early, before any work, if the earlier phase is missing
    options.out.mkdir(parents=True, exist_ok=True)
    if options.calibration is not None and \
            options.calibration.resolve() != (options.out / "calibration.json").resolve():
        shutil.copyfile(options.calibration, options.out / "calibration.json")
    if options.name == "all":
        options = replace(options, source=None)   # each phase starts from the one before it, in OUT
    failed_all = run_phases([PHASES.get(name, CALIBRATE) for name in names], options, engine)
    _say_failures(failed_all, later=options.name == "all")
    print(f"report: {options.out / 'report.md'}")
    return 1 if failed_all else 0


def run_phases(phases: list[Phase], options: ExperimentOptions, engine: Engine, after=None) -> list[dict]:
    """The phases in order, `after()` and the report after each; the failed trials (a failure stops the phases)."""
    from tools.experiments import report

    failed: list[dict] = []
    try:
        for phase in phases:
            failed = failures(run_phase(phase, options, engine))
            if after is not None:
                after()
            report.build(options.out, alpha=options.alpha)
            if failed:
                break
    except KeyboardInterrupt:
        print(f"vchain experiment: interrupted; finished trials are kept under {options.out} "
              f"(run again with --resume)", file=sys.stderr)
        raise
    return failed


def _say_failures(failed: list[dict], later: bool) -> None:
    for f in failed:
        spec = f["spec"]
        last = f["error"].strip().splitlines()[-1] if f["error"].strip() else "?"
        print(f"FAILED {spec['experiment']}/{spec['group']}/trial {spec['trial']}: {last} "
              f"(traceback: {Path(spec['out_dir']) / 'error.txt'})", file=sys.stderr)
    if failed:
        skipped = "; later phases were not run" if later and ORDER[-1] != failed[-1]["spec"]["experiment"] else ""
        print(f"vchain experiment: {len(failed)} trial(s) failed{skipped}", file=sys.stderr)
