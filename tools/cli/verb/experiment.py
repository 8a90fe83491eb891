"""`vchain experiment NAME`: the paper's experiments (Sections 6.1-6.4) as batches of trials in parallel, then the
report."""
from __future__ import annotations

import argparse
from pathlib import Path

from tools.cli.args import (UsageError, add_engine_options, engine_settings, positive_float, positive_int,
                            scenario_file)
from tools.experiments import distraction
from tools.experiments.allocation import load_calibration
from tools.experiments.engine import Engine
from tools.experiments.experiments import NAMES, PHASES, TIME_SCALES, ExperimentOptions, run_experiment

HETEROGENEOUS = "heterogeneous"   # beyond the paper: tools/experiments/heterogeneous.py
THREE_CIRCUITS = "three-circuits"  # beyond the paper: tools/experiments/three_circuits.py

HELP = "the paper's experiments (6.1-6.4) in parallel, with report"
DESCRIPTION = ("Run the paper's experiments as batches of trials in parallel (on local Dask worker processes, or on "
               "a Dask cluster's with --scheduler), then write per-trial JSON, CSVs, "
               "figures and report.md (the paper's numbers next to ours, with a t-test per claim) into --out.")


def time_scale(text: str) -> float:
    if text in TIME_SCALES:
        return TIME_SCALES[text]
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number or one of {', '.join(TIME_SCALES)}; got {text!r}") \
            from None
    if not 0 < value <= 10:
        raise argparse.ArgumentTypeError(f"must be in (0, 10], got {text}")
    return value


def hours_to_scale(text: str) -> float:
    try:
        hours = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected simulated hours, got {text!r}") from None
    longest = 10 * PHASES["initial"].hours
    if not 0 < hours <= longest:
        raise argparse.ArgumentTypeError(f"must be in (0, {longest:g}] simulated hours, got {text}")
    return hours / PHASES["initial"].hours


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("name", choices=(*NAMES, HETEROGENEOUS, THREE_CIRCUITS), metavar="NAME",
                        help="initial (6.1), vacancy (6.2), no-vacancy (6.3), swap (6.4), all (the four in "
                             "order, each from the Q-tables of the one before), calibrate (every static "
                             "allocation of 6 and 5 robots, for c(n, m) and the best static line), "
                             "heterogeneous (fast and slow robots, the scenario 'heterogeneous' unless --scenario: "
                             "calibration by mix of kinds, learning against random and the best static, a "
                             "breakdown of each kind), three-circuits (nine robots over three circuits, the "
                             "scenario 'three-circuits' unless --scenario: calibration of c(n, m) on each circuit, "
                             "learning against random and the best static allocation, then a high-value robot's "
                             "breakdown and the vacancy chain through the middle circuit; trials of 2, 5 and 7.5 "
                             "simulated h at --time-scale 1), or distraction (robots distracted at random, from "
                             "initial's Q-tables)")
    parser.add_argument("--trials", type=positive_int, default=20, help="trials per group (default: %(default)s)")
    add_engine_options(parser)
    parser.add_argument("--seed", type=int, default=0,
                        help="base seed; each trial's seed derives from it, the experiment, the group and the "
                             "trial index (default: %(default)s)")
    parser.add_argument("--out", type=Path, default=Path("experiments"),
                        help="directory for trials, figures and report.md (default: %(default)s)")
    scale = parser.add_mutually_exclusive_group()
    scale.add_argument("--hours", type=hours_to_scale, dest="time_scale", metavar="H", default=argparse.SUPPRESS,
                       help="the initial experiment's trial length in simulated hours (the paper's: 5); every "
                            "other duration scales with it, e.g. --hours 1 is --time-scale 0.2")
    scale.add_argument("--time-scale", type=time_scale, default=1.0, metavar="F",
                        help="multiply every duration, convergence period and bin width by F; a number or "
                             + ", ".join(f"{k} (={v:g})" for k, v in TIME_SCALES.items())
                             + ". The paper's durations (F=1): initial 5 h (convergence 1.25 h), vacancy and "
                               "no-vacancy 7.5 h (2.5 h), swap 5 h (50 min; the paper gives no duration). "
                               "(default: 1 = paper)")
    parser.add_argument("--transport", choices=("inproc", "zenoh"), default="inproc",
                        help="inproc: each trial in one process (fast, deterministic); zenoh: each trial as real "
                             "processes through `vchain run` (default: %(default)s)")
    parser.add_argument("--resume", action="store_true",
                        help="skip trials whose result.json exists (after Ctrl-C or a failure)")
    parser.add_argument("--from", dest="source", type=Path, default=None, metavar="DIR",
                        help="where the earlier phase's trials are, for vacancy, no-vacancy and swap "
                             "(default: --out)")
    parser.add_argument("--calibration", type=Path, default=None, metavar="FILE",
                        help="JSON of measured completion frequencies c(n, m) for the best static allocation "
                             "(copied to OUT/calibration.json); default: OUT/calibration.json if present, else "
                             "estimated from the static and random trials")
    parser.add_argument("--scenario", type=Path, default=None, metavar="FILE",
                        help="scenario TOML file of every trial, or a packaged scenario's name (default: the "
                             "paper's world)")
    parser.add_argument("--distraction-rate", type=positive_float, default=distraction.RATE, metavar="PER_HOUR",
                        help="distraction: each robot's distractions per hour of work at the paper's time scale "
                             "(scaled with --time-scale; default: %(default)s)")
    parser.add_argument("--distraction-seconds", type=positive_float, default=distraction.SECONDS, metavar="D",
                        help="distraction: how long each lasts, simulated s at the paper's time scale "
                             "(default: %(default)s)")
    parser.add_argument("--alpha", type=float, default=0.10,
                        help="significance level of the t-tests (default: the paper's 90%% level, 0.10)")


def main(args) -> int:
    if args.out.exists() and not args.out.is_dir():
        raise UsageError(f"--out {args.out} is a file, not a directory")
    if args.source is not None and not args.source.is_dir():
        raise UsageError(f"--from {args.source}: no such directory")
    if not 0 < args.alpha < 1:
        raise UsageError(f"--alpha must be between 0 and 1, got {args.alpha}")
    if args.calibration is not None:
        try:
            load_calibration(args.calibration)
        except ValueError as exc:
            raise UsageError(str(exc)) from None
    if args.scenario is not None:
        args.scenario = scenario_file(args.scenario)
    with Engine(**engine_settings(args)) as engine:
        return runner(args.name)(options_from(args), engine)


def runner(name: str):
    """The experiment's entry point; those beyond the paper (scipy, matplotlib) are imported only when they run."""
    if name == HETEROGENEOUS:
        from tools.experiments.heterogeneous import run_heterogeneous
        return run_heterogeneous
    if name == THREE_CIRCUITS:
        from tools.experiments.three_circuits import run_three_circuits
        return run_three_circuits
    return run_experiment


def options_from(args) -> ExperimentOptions:
    return ExperimentOptions(name=args.name, trials=args.trials, seed=args.seed, out=args.out,
                             time_scale=args.time_scale, transport=args.transport, resume=args.resume,
                             source=args.source, calibration=args.calibration, alpha=args.alpha,
                             scenario=args.scenario, distraction_rate=args.distraction_rate,
                             distraction_seconds=args.distraction_seconds)
