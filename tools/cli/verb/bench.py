"""`vchain bench`: ticks per second and real-time factor on this machine, in-process, over Zenoh and on the bare
Zenoh floor; recorder throughput; an agent's peak memory. `vchain bench --engine`: trials per hour through the
trial engine against bare processes. `vchain bench --marl`: the PettingZoo environment against the bare runner."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from tools.bench.scaling import (DEFAULT_INPROC, DEFAULT_REPEATS, DEFAULT_ZENOH, MIN_SIM_SECONDS, PAPER_ROBOTS,
                                 QUICK_INPROC, QUICK_SIM_SECONDS, QUICK_ZENOH, BenchError, BenchPlan, format_table,
                                 plot_scaling, run_benchmark)
from tools.cli.args import UsageError, positive_float, positive_int
from tools.experiments import throughput

HELP = "ticks per second and real-time factor on this machine"
DESCRIPTION = ("Ticks per second and real-time factor in-process, over Zenoh lockstep (agents as processes) and on "
               "the bare Zenoh lockstep floor for several robot counts; recorder throughput; an agent's peak "
               "memory. With --engine instead: trials per hour through the trial engine (Dask, a local cluster) "
               "against the same trials in bare spawned processes, and the engine's cost in %. Progress on stderr.")


def robot_counts(text: str) -> tuple[int, ...]:
    """A comma-separated list of robot counts such as 6,12,24."""
    try:
        counts = tuple(int(part) for part in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected robot counts such as 6,12,24; got {text!r}") from None
    if any(n < 1 for n in counts):
        raise argparse.ArgumentTypeError(f"robot counts must be at least 1, got {text!r}")
    return counts


def add_arguments(parser) -> None:
    parser.add_argument("--json", action="store_true", help="one JSON record per configuration instead of the table")
    parser.add_argument("--png", type=Path, metavar="FILE", help="also draw the scaling curves into this PNG")
    parser.add_argument("--robots", type=robot_counts, metavar="N,N,...",
                        help="robot counts for both in-process and Zenoh runs (overrides the two below)")
    parser.add_argument("--inproc-robots", type=robot_counts, metavar="N,N,...",
                        help=f"in-process robot counts (default: {','.join(map(str, DEFAULT_INPROC))})")
    parser.add_argument("--zenoh-robots", type=robot_counts, metavar="N,N,...",
                        help="agent-process counts over Zenoh, each also measured on the bare Zenoh floor "
                             f"(default: {','.join(map(str, DEFAULT_ZENOH))})")
    parser.add_argument("--sim-seconds", type=positive_float,
                        help=f"simulated seconds of a run of up to {PAPER_ROBOTS} robots; a run of N robots "
                             f"simulates {PAPER_ROBOTS}/N of it, at least {MIN_SIM_SECONDS:g} s "
                             f"(default: {BenchPlan.sim_seconds:g}, with --quick {QUICK_SIM_SECONDS:g})")
    parser.add_argument("--quick", action="store_true",
                        help=f"a small run: in-process {','.join(map(str, QUICK_INPROC))}, Zenoh "
                             f"{','.join(map(str, QUICK_ZENOH))}, {QUICK_SIM_SECONDS:g} simulated s")
    parser.add_argument("--repeats", type=positive_int, metavar="N",
                        help="runs of each Zenoh configuration and of its floor, alternately; the table gives "
                             f"the median (default: {DEFAULT_REPEATS}, with --quick 1)")
    parser.add_argument("--no-recorder", action="store_true", help="skip the recorder throughput run")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default: %(default)s)")
    parser.add_argument("--marl", action="store_true",
                        help="measure the PettingZoo environment (tools/marl) against the bare in-process runner "
                             "instead: six Q-learning robots over --sim-seconds (default 600), medians of --repeats "
                             "(default 5) alternating runs, and the environment's cost in %%")
    parser.add_argument("--checkpoints", action="store_true",
                        help="measure what an in-process trial's checkpoints cost instead (a snapshot every 600 "
                             "simulated s, as the engine's trials keep): six learners over --sim-seconds (default "
                             "7200), medians of --repeats (default 3) pairs with and without, in %%, the two trials of "
                             "a pair run in turns in one process, 10 simulated s each, so that the machine's drifts "
                             "cancel; the two must write the same result.json")
    parser.add_argument("--instructions", action="store_true",
                        help="with --checkpoints: count the instructions of each trial under valgrind's callgrind, "
                             "with its cache simulation for an estimate of cycles, instead of timing it (the same "
                             "counts on a busy machine; about 100 times slower, so --sim-seconds defaults to 1800), "
                             "as a %% of the trial's own, less a 30 s trial's")
    engine = parser.add_argument_group("trials per hour (--engine)")
    engine.add_argument("--engine", action="store_true",
                        help="measure trials per hour through the trial engine against bare processes instead; "
                             "--sim-seconds is then per trial (default: "
                             f"{throughput.DEFAULT_SIM_SECONDS:g}) and --repeats counts the runs of each "
                             "(default: 3)")
    engine.add_argument("--trials", type=positive_int, default=None, metavar="N",
                        help=f"with --engine: trials per run (default: {throughput.DEFAULT_TRIALS})")
    engine.add_argument("--jobs", type=positive_int, default=None, metavar="N",
                        help="with --engine: worker processes of each runner (default: the CPU count)")


TICKS_ONLY = ("png", "robots", "inproc_robots", "zenoh_robots", "quick", "no_recorder")


def throughput_plan(args) -> throughput.ThroughputPlan:
    given = [name for name in TICKS_ONLY if getattr(args, name)]
    if given:
        raise UsageError(f"--{given[0].replace('_', '-')} is for the ticks bench, not for --engine")
    defaults = throughput.ThroughputPlan()
    return throughput.ThroughputPlan(jobs=args.jobs or defaults.jobs, trials=args.trials or defaults.trials,
                                     sim_seconds=args.sim_seconds or defaults.sim_seconds,
                                     repeats=args.repeats or defaults.repeats, seed=args.seed)


def engine_main(args) -> int:
    plan = throughput_plan(args)
    try:
        records = throughput.measure(plan, say=lambda text: print(f"bench: {text}", file=sys.stderr, flush=True))
    except throughput.ThroughputError as exc:
        print(f"vchain bench: error: {exc}", file=sys.stderr)
        return 1
    print("\n".join(json.dumps(r) for r in records) if args.json else throughput.format_table(records))
    return 0


def plan_from_args(args) -> BenchPlan:
    quick = args.quick
    inproc = args.robots or args.inproc_robots or (QUICK_INPROC if quick else DEFAULT_INPROC)
    zenoh = args.robots or args.zenoh_robots or (QUICK_ZENOH if quick else DEFAULT_ZENOH)
    seconds = args.sim_seconds or (QUICK_SIM_SECONDS if quick else BenchPlan.sim_seconds)
    repeats = args.repeats or (1 if quick else DEFAULT_REPEATS)
    return BenchPlan(tuple(inproc), tuple(zenoh), seconds, not args.no_recorder, args.seed, repeats)


def marl_main(args) -> int:
    from tools.marl import bench as marl_bench   # imports PettingZoo: only for this bench

    given = [name for name in (*TICKS_ONLY, "trials", "jobs", "engine") if getattr(args, name)]
    if given:
        raise UsageError(f"--{given[0].replace('_', '-')} is not for --marl")
    result = marl_bench.bench(args.sim_seconds or 600.0, args.repeats or 5, args.seed)
    print(json.dumps(result) if args.json else marl_bench.format_bench(result))
    return 0


def checkpoints_main(args) -> int:
    from tools.experiments import checkpoint_bench as checkpoints

    given = [name for name in (*TICKS_ONLY, "trials", "jobs", "engine", "marl") if getattr(args, name)]
    if given:
        raise UsageError(f"--{given[0].replace('_', '-')} is not for --checkpoints")
    def say(text: str) -> None:
        print(f"bench: {text}", file=sys.stderr, flush=True)

    if args.instructions and args.repeats:
        raise UsageError("--repeats is not for --instructions: a count is the same every run")
    try:
        if args.instructions:
            summary = checkpoints.count_instructions(args.sim_seconds or 1800.0, args.seed, say=say)
        else:
            summary = checkpoints.measure(args.sim_seconds or 7200.0, args.repeats or 3, args.seed, say=say)
    except checkpoints.CheckpointBenchError as exc:
        print(f"vchain bench: error: {exc}", file=sys.stderr)
        return 1
    formatted = checkpoints.format_instructions if args.instructions else checkpoints.format_summary
    print(json.dumps(summary) if args.json else formatted(summary))
    return 0


def main(args) -> int:
    if args.instructions and not args.checkpoints:
        raise UsageError("--instructions is for --checkpoints")
    if args.checkpoints:
        return checkpoints_main(args)
    if args.marl:
        return marl_main(args)
    if args.engine:
        return engine_main(args)
    if args.trials is not None or args.jobs is not None:
        raise UsageError("--trials and --jobs are for --engine")
    if args.png is not None and not args.png.parent.is_dir():
        raise UsageError(f"--png {args.png}: no such directory {args.png.parent}")
    plan = plan_from_args(args)
    try:
        records = run_benchmark(plan, say=lambda text: print(f"bench: {text}", file=sys.stderr, flush=True))
    except BenchError as exc:
        print(f"vchain bench: error: {exc}", file=sys.stderr)
        return 1
    if args.json:
        for record in records:
            print(json.dumps(record))
    else:
        print(format_table(records))
    if args.png is not None:
        plot_scaling(records, args.png)
        print(f"bench: scaling curves in {args.png}", file=sys.stderr)
    return 0
