"""`vchain sweep SPEC.toml`: a sensitivity sweep over worlds, each calibrated and put through the experiments."""
from __future__ import annotations

import argparse
from pathlib import Path

from tools.cli.args import UsageError, add_engine_options, engine_settings
from tools.errors import InputError
from tools.experiments.engine import Engine
from tools.experiments.sweep import SweepOptions, run_sweep
from tools.experiments.sweep_spec import load_spec

HELP = "calibrate and run the experiments in every world of a sweep; sweep.csv and sensitivity.md"
DESCRIPTION = ("Run a sensitivity sweep: SPEC.toml names a base scenario and the changes that make each world (a "
               "[grid] of values and/or [[points]]); in every world, `vchain calibrate` and the chosen experiments "
               "run as batches of trials on one Dask engine (local worker processes, or a cluster's with "
               "--scheduler). The work goes step by step across all worlds (every calibration, then every 6.1, "
               "...), and after each step OUT/sweep.csv (one row per world: c, i, s, the margins of Eqs. 3 and 4, "
               "the best static allocation, each claim's verdict and p), OUT/figures/ and OUT/sensitivity.md are "
               "written again. The format of SPEC.toml is in tools/experiments/sweep_spec.py; an example is "
               "experiments/sweeps/screen.toml.")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("spec", type=Path, metavar="SPEC.toml", help="the sweep: base scenario, worlds, experiments")
    parser.add_argument("--out", type=Path, default=None, metavar="DIR",
                        help="directory of the sweep's files (default: sweeps/<the spec's name>)")
    add_engine_options(parser)
    parser.add_argument("--resume", action="store_true",
                        help="keep every finished calibration and trial under --out (after Ctrl-C or a failure)")
    parser.add_argument("--report", dest="report_only", action="store_true",
                        help="run nothing: rebuild sweep.csv, the figures and sensitivity.md from the files under "
                             "--out (of a finished or a stopped sweep)")
    parser.add_argument("--transport", choices=("inproc", "zenoh"), default="inproc",
                        help="how each trial runs, as for `vchain experiment` (default: %(default)s)")
    parser.add_argument("--alpha", type=float, default=0.10,
                        help="significance level of the t-tests (default: the paper's 90%% level, 0.10)")


def main(args) -> int:
    if not 0 < args.alpha < 1:
        raise UsageError(f"--alpha must be between 0 and 1, got {args.alpha}")
    try:
        spec = load_spec(args.spec)
    except InputError as exc:
        raise UsageError(str(exc)) from None
    out = args.out if args.out is not None else Path("sweeps") / spec.name
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out} is a file, not a directory")
    if args.report_only and not (out / "sweep.toml").is_file():
        raise UsageError(f"--report: {out} holds no sweep (no sweep.toml)")
    options = SweepOptions(out=out, resume=args.resume or args.report_only, transport=args.transport,
                           alpha=args.alpha, report_only=args.report_only)
    try:
        with Engine(**engine_settings(args)) as engine:
            return run_sweep(spec, args.spec.read_text(), options, engine)
    except InputError as exc:
        raise UsageError(str(exc)) from None
