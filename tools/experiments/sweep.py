"""`vchain sweep`: every world of a SweepSpec calibrated and put through the chosen experiments, on one Engine.

The work goes phase by phase across the worlds (every calibration, then every world's 6.1, then 6.2, ...), so
that a sweep stopped early has the cheap answers for every world rather than every answer for a few. After each
step the table (sweep.csv), the figures and sensitivity.md are written again from the files on disk.

    OUT/sweep.toml                       the spec as given
    OUT/points/<point>/scenario.toml     the world: the base scenario with the point's changes
    OUT/points/<point>/calibration.json  `vchain calibrate` in it (its trials under calibrate/)
    OUT/points/<point>/experiments/      `vchain experiment` in it (report.md, claims.csv, trials)
    OUT/sweep.csv, OUT/sensitivity.md, OUT/figures/
"""
from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import tomli_w

from tools.errors import InputError
from tools.experiments.calibrate import CalibrationOptions, run_calibration
from tools.experiments.engine import Engine
from tools.experiments.experiments import ExperimentOptions, command_line, run_experiment
from tools.experiments.sweep_report import point_row, write_report
from tools.experiments.sweep_spec import Point, SweepSpec


@dataclass(frozen=True)
class SweepOptions:
    out: Path
    resume: bool = False
    transport: str = "inproc"
    alpha: float = 0.10
    report_only: bool = False   # rebuild sweep.csv, the figures and sensitivity.md from the files; run nothing


def point_dir(out: Path, point: Point) -> Path:
    return out / "points" / point.name


def run_sweep(spec: SweepSpec, spec_text: str, options: SweepOptions, engine: Engine) -> int:
    """The whole sweep into options.out; 1 when a trial failed (that world's later phases are then skipped)."""
    _prepare(spec, spec_text, options)
    command = _command(options)
    failed: set[str] = set()
    steps = [("calibrate", None), *((phase, phase) for phase in spec.experiments)] if not options.report_only else []
    report = write_report(options.out, spec, rows(spec, options.out), command)
    for step, (label, phase) in enumerate(steps, 1):
        for n, point in enumerate(spec.points, 1):
            if point.name in failed:
                continue
            print(f"vchain sweep: step {step}/{len(steps)} ({label}), world {n}/{len(spec.points)}: {point.name}",
                  file=sys.stderr)
            ok = _calibrate(spec, point, options, engine) if phase is None else \
                _experiment(spec, point, phase, options, engine)
            if not ok:
                failed.add(point.name)
            report = write_report(options.out, spec, rows(spec, options.out), command)
    print(f"report: {report}")
    if failed:
        print(f"vchain sweep: trials failed in {len(failed)} world(s): {', '.join(sorted(failed))}", file=sys.stderr)
    return 1 if failed else 0


def rows(spec: SweepSpec, out: Path) -> list[dict]:
    return [point_row(spec, point, point_dir(out, point)) for point in spec.points]


def _command(options: SweepOptions) -> str:
    """The command line that runs the sweep, as the report quotes it: the first one, kept in OUT/command.txt."""
    path = options.out / "command.txt"
    if not path.exists() and not options.report_only:
        path.write_text(command_line() + "\n")
    return path.read_text().strip() if path.exists() else command_line()


def _prepare(spec: SweepSpec, spec_text: str, options: SweepOptions) -> None:
    """The spec and each world's scenario on disk; with resume they must be the ones already there."""
    options.out.mkdir(parents=True, exist_ok=True)
    _write_or_check(options.out / "sweep.toml", spec_text, options.resume)
    for point in spec.points:
        directory = point_dir(options.out, point)
        directory.mkdir(parents=True, exist_ok=True)
        _write_or_check(directory / "scenario.toml", tomli_w.dumps(spec.scenario_table(point)), options.resume)


def _write_or_check(path: Path, text: str, resume: bool) -> None:
    if path.exists() and path.read_text() != text:
        if resume:
            raise InputError(f"{path} differs from this sweep's; resume it with the spec it was started with, "
                             f"or give another --out")
        raise InputError(f"{path} is from another sweep; give another --out, or --resume with the same spec")
    if not path.exists():
        path.write_text(text)


def _calibrate(spec: SweepSpec, point: Point, options: SweepOptions, engine: Engine) -> bool:
    directory = point_dir(options.out, point)
    if options.resume and (directory / "calibration.json").exists():
        return True
    c = spec.calibration
    record = run_calibration(CalibrationOptions(sim_seconds=c.sim_hours * 3600.0, warmup_s=c.warmup_minutes * 60.0,
                                                repeats=c.repeats, seed=spec.seed, trials_dir=directory / "calibrate",
                                                scenario=directory / "scenario.toml",
                                                out=directory / "calibration.json", resume=options.resume,
                                                margins=c.margins, margin_repeats=c.margin_repeats), engine)
    return not record["failures"]


def _experiment(spec: SweepSpec, point: Point, phase: str, options: SweepOptions, engine: Engine) -> bool:
    directory = point_dir(options.out, point)
    return run_experiment(ExperimentOptions(name=phase, trials=spec.trials, seed=spec.seed,
                                            out=directory / "experiments", time_scale=spec.time_scale,
                                            transport=options.transport, resume=options.resume,
                                            calibration=directory / "calibration.json", alpha=options.alpha,
                                            scenario=directory / "scenario.toml"), engine) == 0
