"""`vchain bench --checkpoints`: what an in-process trial's checkpoints cost (a snapshot every CHECKPOINT_EVERY_S
simulated s, as every trial of the engine keeps), against the same trial without, same seed.

The two trials of a pair run in turns in one process, a step of tools.run.inproc.STEP_TICKS ticks (20 to
30 ms) each, which goes first swapped every turn, and each step is timed: the shared host's speed, which drifts by
15% and more from one run to the next, is then the same for both to within a step, where whole runs one after the
other differed by -23% to +45%. Both share the process's heap and caches, each disturbing the other alike.

With --instructions, each trial runs in its own process under valgrind's callgrind with its cache simulation,
which counts the instructions it executes and its simulated cache misses: the same counts on a busy shared machine
as on an idle one, where wall and CPU time move by more than the cost measured. The misses weigh in through an
estimate of cycles (ESTIMATED_CYCLES); what the disk adds stays unseen."""
from __future__ import annotations

import json
import math
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Generator
from pathlib import Path

from tools.experiments.trials import CHECKPOINT_EVERY_S, RESULT_FILE, TrialSpec, run_trial, trial_steps

ROBOTS = 6
BASE_SECONDS = 30.0   # the short trial whose count is the fixed cost of a process: imports, set-up, files
COLLECTED = re.compile(r"Collected\s*:\s*([\d ]+)")
EVENTS = re.compile(r"Events\s*:\s*([\w ]+)")
# pythonspeed.com/articles/consistent-benchmarking-in-ci/: an L1 hit costs 1, a last-level hit 5, memory 35
ESTIMATED_CYCLES = "L1 hits + 5 LL hits + 35 memory accesses"


class CheckpointBenchError(RuntimeError):
    """The trials with and without checkpoints wrote different results."""


def _spec(sim_seconds: float, seed: int, out: Path) -> TrialSpec:
    ids = tuple(f"r{i}" for i in range(ROBOTS))
    return TrialSpec(experiment="bench", group="vc", trial=0, seed=seed, robot_ids=ids, controller="vc",
                     sim_seconds=sim_seconds, stable_start=sim_seconds / 4, out_dir=out,
                     bin_s=max(30.0, sim_seconds / 12))


def measure(sim_seconds: float, repeats: int, seed: int, every_s: float = CHECKPOINT_EVERY_S,
            say=lambda text: None) -> dict:
    """Medians of `repeats` pairs, each pair's two trials in turns (run_in_turns), and the cost in % of the trial
    without."""
    runs: dict[str, list[tuple[float, float]]] = {"with": [], "without": []}
    scratch = Path(tempfile.mkdtemp(prefix="vchain-bench-checkpoints-"))
    try:
        results = set()
        run_trial(_spec(60.0, seed, scratch / "warm-up"), checkpoint_every_s=30.0)   # imports, numba's caches
        for i in range(repeats):
            pair = {mode: _spec(sim_seconds, seed, scratch / mode) for mode in ("with", "without")}
            for spec in pair.values():
                shutil.rmtree(spec.out_dir, ignore_errors=True)
            times = run_in_turns({"with": trial_steps(pair["with"], checkpoint_every_s=every_s),
                                  "without": trial_steps(pair["without"], checkpoint_every_s=None)})
            for mode, (wall, cpu) in times.items():
                runs[mode].append((wall, cpu))
                results.add(comparable_result(pair[mode].out_dir))
            say(f"pair {i + 1}/{repeats}: " + ", ".join(f"{mode} checkpoints {wall:.2f} s wall, {cpu:.2f} s CPU"
                                                         for mode, (wall, cpu) in times.items()))
        if len(results) != 1:
            raise CheckpointBenchError("trials with and without checkpoints wrote different result.json")
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    return _summary(runs, sim_seconds, every_s, repeats)


def run_in_turns(trials: dict[str, Generator[object, None, object]]) -> dict[str, tuple[float, float]]:
    """Run the trials (trial_steps generators) a step each in turn, the first of a turn swapped every turn, to
    their ends; each one's wall and CPU seconds, the sums of its own steps'."""
    times = {name: [0.0, 0.0] for name in trials}
    running, turn = list(trials), 0
    while running:
        for name in (running[:] if turn % 2 == 0 else running[::-1]):   # a copy: an ended trial leaves it
            wall, cpu = time.perf_counter(), time.process_time()
            try:
                next(trials[name])
            except StopIteration:
                running.remove(name)
            times[name][0] += time.perf_counter() - wall
            times[name][1] += time.process_time() - cpu
        turn += 1
    return {name: (wall, cpu) for name, (wall, cpu) in times.items()}


def comparable_result(trial_dir: Path) -> bytes:
    """A trial's result.json without the directory it names, as sorted JSON."""
    result = json.loads((trial_dir / RESULT_FILE).read_text())
    result["spec"].pop("out_dir", None)
    return json.dumps(result, sort_keys=True).encode()


def _summary(runs: dict, sim_seconds: float, every_s: float, repeats: int) -> dict:
    def median(mode: str, k: int) -> float:
        return statistics.median(r[k] for r in runs[mode])

    def cost(k: int) -> float:
        return round(100.0 * (median("with", k) / median("without", k) - 1.0), 2)

    pairs = [round(100.0 * (w[0] / o[0] - 1.0), 2) for w, o in zip(runs["with"], runs["without"])]
    mean, low, high = paired_cost(runs, 0)
    cpu_mean, cpu_low, cpu_high = paired_cost(runs, 1)
    return {"measure": "checkpoint cost", "robots": ROBOTS, "sim_seconds": sim_seconds, "every_s": every_s,
            "snapshots": int(sim_seconds // every_s), "repeats": repeats,
            "wall_s_with": round(median("with", 0), 3), "wall_s_without": round(median("without", 0), 3),
            "cpu_s_with": round(median("with", 1), 3), "cpu_s_without": round(median("without", 1), 3),
            "cost_pct": cost(0), "cpu_cost_pct": cost(1), "cost_pct_per_pair": pairs,
            "paired_cost_pct": mean, "paired_cost_ci95": [low, high],
            "paired_cpu_cost_pct": cpu_mean, "paired_cpu_cost_ci95": [cpu_low, cpu_high]}


def paired_cost(runs: dict, k: int) -> tuple[float, float, float]:
    """The cost in % as the geometric mean of the pairs' ratios, with its 95% t interval: a pair runs in turns,
    so the machine's drifts cancel within it, and the interval says whether the pairs measured enough."""
    from scipy import stats
    logs = [math.log(w[k] / o[k]) for w, o in zip(runs["with"], runs["without"])]
    if len(logs) < 2:
        only = round(100.0 * math.expm1(logs[0]), 2)
        return only, only, only
    low, high = stats.ttest_1samp(logs, 0.0).confidence_interval(0.95)
    mean, low, high = (round(100.0 * math.expm1(x), 2) for x in (statistics.fmean(logs), low, high))
    return mean, low, high


def format_summary(s: dict) -> str:
    return (f"checkpoints of an in-process trial ({s['robots']} robots, {s['sim_seconds']:g} simulated s, a snapshot "
            f"every {s['every_s']:g} s: {s['snapshots']}), medians of {s['repeats']} pairs run in turns:\n"
            f"  wall  {s['wall_s_with']:.2f} s with, {s['wall_s_without']:.2f} s without: {s['cost_pct']:+.2f}%"
            f" (pairs: {', '.join(f'{p:+.2f}' for p in s['cost_pct_per_pair'])})\n"
            f"  CPU   {s['cpu_s_with']:.2f} s with, {s['cpu_s_without']:.2f} s without: {s['cpu_cost_pct']:+.2f}%\n"
            f"  pairs' geometric mean: wall {s['paired_cost_pct']:+.2f}% (95% CI {_interval(s['paired_cost_ci95'])}), "
            f"CPU {s['paired_cpu_cost_pct']:+.2f}% (95% CI {_interval(s['paired_cpu_cost_ci95'])})")


def _interval(bounds: list[float]) -> str:
    return f"{bounds[0]:+.2f} to {bounds[1]:+.2f}%"


def count_instructions(sim_seconds: float, seed: int, every_s: float = CHECKPOINT_EVERY_S,
                       say=lambda text: None) -> dict:
    """Instructions and estimated cycles of the trial with and without checkpoints, each in its own process under
    callgrind, less those of a BASE_SECONDS trial without (what every process costs before and after its trial).
    A first run fills numba's cache for the CPU valgrind presents, which a process outside valgrind never does; the
    two long trials then run at once, since a count does not depend on what else the machine runs."""
    if shutil.which("valgrind") is None:
        raise CheckpointBenchError("--instructions needs valgrind (callgrind) on the PATH")
    scratch = Path(tempfile.mkdtemp(prefix="vchain-bench-instructions-"))
    try:
        counts, results = {}, {}
        for batch in ([("warm-up", BASE_SECONDS, None)], [("base", BASE_SECONDS, None)],
                      [("without", sim_seconds, None), ("with", sim_seconds, every_s)]):
            running = [(name, seconds, every, _start_callgrind(scratch, name, seconds, seed, every))
                       for name, seconds, every in batch]
            for name, seconds, every, process in running:
                counts[name], results[name] = _finish_callgrind(scratch, name, process)
                say(f"{name}: {seconds:g} simulated s{'' if every is None else f', a snapshot every {every:g} s'}, "
                    f"{counts[name]['Ir']:,} instructions, {estimated_cycles(counts[name]):,} estimated cycles")
        if results["with"] != results["without"]:
            raise CheckpointBenchError("trials with and without checkpoints wrote different result.json")
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    return instruction_summary(counts, sim_seconds, every_s)


def _start_callgrind(scratch: Path, name: str, seconds: float, seed: int, every_s: float | None) -> subprocess.Popen:
    argv = ["valgrind", "--tool=callgrind", "--cache-sim=yes", f"--callgrind-out-file={scratch / name}.out",
            f"--log-file={scratch / name}.log", sys.executable, "-m", "tools.experiments.checkpoint_bench",
            str(seconds), str(seed), str(every_s or 0), str(scratch / f"trial-{name}")]
    with open(scratch / f"{name}.stderr", "w") as stderr:   # a file: two runs at once never block on a full pipe
        return subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=stderr, stdin=subprocess.DEVNULL)


def _finish_callgrind(scratch: Path, name: str, process: subprocess.Popen) -> tuple[dict[str, int], bytes]:
    if process.wait() != 0:
        last = ((scratch / f"{name}.stderr").read_text().strip().splitlines() or ["(no output)"])[-1]
        raise CheckpointBenchError(f"the {name} trial under valgrind exited {process.returncode}: {last}")
    return events((scratch / f"{name}.log").read_text()), comparable_result(scratch / f"trial-{name}")


def collected(log: str) -> int:
    """The instruction count of a callgrind log ("Collected : N ...", instructions first)."""
    return events(log)["Ir"]


def events(log: str) -> dict[str, int]:
    """Every event count of a callgrind log by its name ("Events : Ir Dr ...", "Collected : N N ...")."""
    found, names = COLLECTED.search(log), EVENTS.search(log)
    if found is None:
        raise CheckpointBenchError("callgrind's log holds no instruction count")
    counts = [int(n) for n in found.group(1).split()]
    return dict(zip(names.group(1).split() if names else ["Ir"], counts))


def estimated_cycles(ev: dict[str, int]) -> int:
    """ESTIMATED_CYCLES from the cache simulation's counts (the instruction count alone without them)."""
    if "DLmw" not in ev:
        return ev["Ir"]
    memory = ev["ILmr"] + ev["DLmr"] + ev["DLmw"]
    last_level = ev["I1mr"] + ev["D1mr"] + ev["D1mw"] - memory
    l1 = ev["Ir"] + ev["Dr"] + ev["Dw"] - last_level - memory
    return l1 + 5 * last_level + 35 * memory


def instruction_summary(counts: dict[str, dict[str, int]], sim_seconds: float, every_s: float) -> dict:
    def cost(measure) -> tuple[int, float]:
        trial = measure(counts["without"]) - measure(counts["base"])
        return trial, round(100.0 * (measure(counts["with"]) - measure(counts["without"])) / trial, 3)

    trial, cost_pct = cost(lambda ev: ev["Ir"])
    cycles, cycles_pct = cost(estimated_cycles)
    return {"measure": "checkpoint instructions", "robots": ROBOTS, "sim_seconds": sim_seconds, "every_s": every_s,
            "snapshots": int(sim_seconds // every_s), "base_seconds": BASE_SECONDS,
            "instructions": {name: ev["Ir"] for name, ev in counts.items()}, "events": counts,
            "trial_instructions": trial, "cost_pct": cost_pct,
            "estimated_cycles": {name: estimated_cycles(ev) for name, ev in counts.items()},
            "trial_cycles": cycles, "cycles_cost_pct": cycles_pct, "cycles_formula": ESTIMATED_CYCLES}


def format_instructions(s: dict) -> str:
    n, c = s["instructions"], s["estimated_cycles"]
    return (f"checkpoints of an in-process trial ({s['robots']} robots, {s['sim_seconds']:g} simulated s, a snapshot "
            f"every {s['every_s']:g} s: {s['snapshots']}), instructions under callgrind:\n"
            f"  with {n['with']:,}, without {n['without']:,}, a {s['base_seconds']:g} s trial {n['base']:,}\n"
            f"  cost {s['cost_pct']:+.3f}% of the trial's own {s['trial_instructions']:,} "
            f"(without, less the {s['base_seconds']:g} s trial)\n"
            f"  estimated cycles ({s['cycles_formula']}, from the cache simulation): with {c['with']:,}, "
            f"without {c['without']:,}\n"
            f"  cost {s['cycles_cost_pct']:+.3f}% of the trial's own {s['trial_cycles']:,}")


if __name__ == "__main__":   # one trial, for count_instructions: SECONDS SEED EVERY_S (0: none) OUT
    seconds, seed, every, out = float(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3]), Path(sys.argv[4])
    run_trial(_spec(seconds, seed, out), checkpoint_every_s=every or None)
