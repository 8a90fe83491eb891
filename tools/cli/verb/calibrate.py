"""`vchain calibrate`: measure c(n, m), the interference i(n, m) and the slot values of the static allocations,
and check the paper's Eqs. 3 and 4 (tools/experiments/calibrate.py)."""
from __future__ import annotations

import argparse
from pathlib import Path

from tools.cli.args import (UsageError, add_engine_options, engine_settings, load_scenario, non_negative_float,
                            positive_float, positive_int)
from tools.experiments import margins
from tools.experiments.calibrate import ROBOTS, CalibrationOptions, check_group, print_calibration, run_calibration
from tools.experiments.engine import Engine

HELP = "measure c(n, m), interference i(n, m) and slot values; check Eqs. 3 and 4"
DESCRIPTION = (
    "Run the static allocations m:6-m of six robots (m = 1..5), --repeats times each, in parallel (on local "
    "Dask worker processes, or on a Dask cluster's with --scheduler); with --robots N over the scenario's C "
    "circuits, m = 1..N-C+1 robots on each circuit in turn and the rest spread evenly over the others. Then "
    "measure per circuit n and robot count m after the warm-up: deliveries per minute c(n, m), avoidances per "
    "traversal i(n, m), the slot value s(n, m) = r_n - p i(n, m) (Eq. 2) and the marginal slot value (c(n, m) - "
    "c(n, m-1)) r_n (Eq. 1). Prints the table and PASS/FAIL for Eq. 3, Eq. 4 and i(n, 3), i(n, 4) within 25% of "
    "the paper's 4 and 6 (N/A when no allocation puts 3 or 4 robots on a circuit); --out writes the calibration "
    "file that `vchain experiment ... --calibration FILE` reads.")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    duration = parser.add_mutually_exclusive_group()
    duration.add_argument("--sim-hours", type=positive_float, default=None, metavar="H",
                          help="simulated hours per trial, warm-up included (default: 1)")
    duration.add_argument("--sim-seconds", type=positive_float, default=None, help=argparse.SUPPRESS)  # tests
    parser.add_argument("--warmup-minutes", type=non_negative_float, default=5.0, metavar="W",
                        help="simulated minutes at the start of each trial left out of c and i (default: "
                             "%(default)g)")
    parser.add_argument("--robots", type=positive_int, default=ROBOTS, metavar="N",
                        help="robots in every static allocation, at least one per circuit (default: %(default)s)")
    parser.add_argument("--repeats", type=positive_int, default=2, metavar="K",
                        help="trials per allocation, each with its own seed (default: %(default)s)")
    add_engine_options(parser)
    parser.add_argument("--seed", type=int, default=0, metavar="S",
                        help="base seed; each trial's seed derives from it, the allocation and the repeat "
                             "(default: %(default)s)")
    parser.add_argument("--json", action="store_true", help="print the measurements and verdicts as JSON")
    parser.add_argument("--out", type=Path, default=None, metavar="FILE.json",
                        help="write the calibration file for `vchain experiment ... --calibration FILE` "
                             "(c(n, m) for the best static allocation, with i and s)")
    parser.add_argument("--scenario", type=Path, default=None, metavar="FILE",
                        help="scenario TOML file; r_n and p are taken from it (default: the paper's world, "
                             "r = 17, 14 and p = 3)")
    parser.add_argument("--trials-dir", type=Path, default=None, metavar="DIR",
                        help="where the trials' files go (default: runs/calibrate-<date>-<time>)")
    parser.add_argument("--margins", action="store_true",
                        help="also measure the learners' decision margins: in 3:3, 4:2, 2:3 and 3:2, with Q-tables "
                             "fixed at each robot's circuit and the scenario's epsilon, what a change of circuit "
                             "earns against an own leg, and whether the robots move or stay as the paper's claims "
                             "need (tools/experiments/margins.py)")
    parser.add_argument("--margin-repeats", type=positive_int, default=8, metavar="K",
                        help="trials per allocation of --margins (default: %(default)s)")
    parser.add_argument("--resume", action="store_true",
                        help="keep the trials under --trials-dir that finished (after Ctrl-C or a failure)")


# ---------------------------------------------------------------- the trials


def _validate(args) -> tuple[float, float]:
    sim_seconds = args.sim_seconds if args.sim_seconds is not None else (args.sim_hours or 1.0) * 3600.0
    warmup_s = args.warmup_minutes * 60.0
    if warmup_s >= sim_seconds:
        raise UsageError(f"--warmup-minutes {args.warmup_minutes:g} leaves nothing of a {sim_seconds / 3600:g} h "
                         f"trial to measure")
    if args.out is not None:
        if args.out.is_dir():
            raise UsageError(f"--out {args.out} is a directory; give a file name such as calibration.json")
        if not args.out.parent.is_dir():
            raise UsageError(f"--out {args.out}: no such directory {args.out.parent}")
    if args.trials_dir is not None and args.trials_dir.exists() and not args.trials_dir.is_dir():
        raise UsageError(f"--trials-dir {args.trials_dir} is a file, not a directory")
    args.values = None
    scenario = load_scenario(args)   # a bad scenario is a UsageError naming the field
    check_group(args.robots, scenario.circuits, args.margins)
    robots = max(args.robots, *(sum(a) for a in margins.ALLOCATIONS)) if args.margins else args.robots
    if len(scenario.start_poses) < robots:
        named = args.scenario if args.scenario is not None else "the paper's scenario"
        raise UsageError(f"calibration needs start poses for {robots} robots, {named} has "
                         f"{len(scenario.start_poses)}")
    return sim_seconds, warmup_s


def main(args) -> int:
    sim_seconds, warmup_s = _validate(args)
    options = CalibrationOptions(sim_seconds=sim_seconds, warmup_s=warmup_s, repeats=args.repeats, seed=args.seed,
                                 trials_dir=args.trials_dir, scenario=args.scenario, out=args.out,
                                 resume=args.resume, margins=args.margins, margin_repeats=args.margin_repeats,
                                 robots=args.robots)
    with Engine(**engine_settings(args)) as engine:
        record = run_calibration(options, engine)
    return print_calibration(record, as_json=args.json, out=args.out)
