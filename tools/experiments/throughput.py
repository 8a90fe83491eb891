"""Trials per hour through the engine against the bare runner on the same cores (`vchain bench --engine`).

The bare runner is what the engine must not cost much more than: the same specs, each `run_trial` in one of
`jobs` plain spawned processes (multiprocessing's spawn Pool), writing straight into the trial's directory. The
engine runs them as a batch does, through `Engine.run` on a local cluster of `jobs` workers: packed, run in a
worker's scratch directory, the files sent back and written by the client.

Start-up is timed apart and left out of the rate: starting the runner's processes until each has imported the
trial code and loaded the compiled sensor kernels (`warm_up`; for the engine also Dask, its scheduler and
nannies), so that the batch time of both is trials alone. Runs alternate, engine first, so that both see the same
moods of the machine. CPU seconds per trial are given beside trials per hour: on a shared machine they move much
less with the neighbours' load.
"""
from __future__ import annotations

import multiprocessing
import os
import shutil
import statistics
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from tools.experiments.engine import Engine
from tools.experiments.trials import TIMING_FILE, TrialSpec, failures, run_trial, trial_seed

DEFAULT_TRIALS = 24
DEFAULT_SIM_SECONDS = 1800.0   # a trial of six learning robots, a few seconds' work (the paper's are 5 to 7.5 h)
ROBOTS = 6


@dataclass(frozen=True)
class ThroughputPlan:
    jobs: int = os.cpu_count() or 1
    trials: int = DEFAULT_TRIALS
    sim_seconds: float = DEFAULT_SIM_SECONDS
    repeats: int = 3
    seed: int = 0


class ThroughputError(RuntimeError):
    """The two runners did not finish every trial, or their results differ."""


def bench_specs(plan: ThroughputPlan, out: Path) -> list[TrialSpec]:
    """Learning trials of six robots, as the initial experiment's, each with its own seed."""
    ids = tuple(f"r{i}" for i in range(ROBOTS))
    return [TrialSpec(experiment="bench", group="vc", trial=i, seed=trial_seed(plan.seed, "bench:vc", i),
                      robot_ids=ids, controller="vc", sim_seconds=plan.sim_seconds,
                      stable_start=plan.sim_seconds / 4, out_dir=out / f"trial-{i:03d}",
                      bin_s=max(30.0, plan.sim_seconds / 12)) for i in range(plan.trials)]


@dataclass
class Timing:
    """One run of a runner: wall seconds to start it and of the batch, and the CPU seconds of the batch."""
    startup_s: float = 0.0
    batch_s: float = 0.0
    batch_cpu_s: float = 0.0


class _Clock:
    def __init__(self):
        self.timing = Timing()
        self._started = time.monotonic()

    def ready(self) -> None:
        self._ready, self._cpu = time.monotonic(), cpu_seconds()
        self.timing.startup_s = self._ready - self._started

    def finished(self) -> None:
        self.timing.batch_s = time.monotonic() - self._ready
        self.timing.batch_cpu_s = cpu_seconds() - self._cpu


def cpu_seconds() -> float:
    """User and system CPU seconds so far of this process and every live process under it.

    On a shared machine the wall clock moves with the neighbours' load; the CPU a batch takes moves much less.
    """
    import psutil   # a dependency of distributed

    total = 0.0
    me = psutil.Process()
    for process in (me, *me.children(recursive=True)):
        try:
            times = process.cpu_times()
        except psutil.NoSuchProcess:
            continue
        total += times.user + times.system
    return total


def warm_up(*_) -> None:
    """Import what a trial runs and load the compiled sensor kernels, as a worker's first trial would."""
    import tools.analysis.states  # noqa: F401
    import tools.experiments.allocation  # noqa: F401
    import tools.experiments.remote  # noqa: F401
    import tools.run.inproc  # noqa: F401
    from world.sensors import compile_kernels

    compile_kernels()


def _warm_then_report(ready) -> None:
    warm_up()
    ready.put(os.getpid())


def run_engine(specs: list[TrialSpec], jobs: int) -> tuple[Timing, list[dict]]:
    """The timing and results of the batch through a fresh engine's local cluster."""
    clock = _Clock()
    with Engine(jobs=jobs) as engine:
        engine.start().run(warm_up)   # on every worker
        clock.ready()
        results = engine.run(specs, desc="bench: engine")
        clock.finished()   # before the cluster closes: its workers' CPU is read while they live
    return clock.timing, results


def run_bare(specs: list[TrialSpec], jobs: int) -> tuple[Timing, list[dict]]:
    """The timing and results of run_trial in `jobs` spawned processes, no Dask."""
    context = multiprocessing.get_context("spawn")
    clock = _Clock()
    ready = context.SimpleQueue()
    with context.Pool(jobs, initializer=_warm_then_report, initargs=(ready,)) as pool:
        for _ in range(jobs):   # every process has warmed up
            ready.get()
        clock.ready()
        results = list(pool.imap(run_trial, specs, chunksize=1))
        clock.finished()
    return clock.timing, results


RUNNERS = {"engine": run_engine, "bare": run_bare}


def measure(plan: ThroughputPlan, say=lambda text: None) -> list[dict]:
    """One record per runner (the median of its runs) and one comparing them; the results must be identical."""
    runs: dict[str, list[dict]] = {name: [] for name in RUNNERS}
    with tempfile.TemporaryDirectory(prefix="vchain-bench-engine-") as tmp:
        out = Path(tmp) / "trials"
        specs = bench_specs(plan, out)
        for repeat in range(plan.repeats):
            for name, runner in RUNNERS.items():
                say(f"{name}: {plan.trials} trials of {plan.sim_seconds:g} simulated s on {plan.jobs} processes "
                    f"({repeat + 1} of {plan.repeats}) ...")
                shutil.rmtree(out, ignore_errors=True)
                timing, results = runner(specs, plan.jobs)
                if failures(results):
                    raise ThroughputError(f"{name}: {len(failures(results))} trial(s) failed: "
                                          f"{failures(results)[0]['error'].strip().splitlines()[-1]}")
                runs[name].append(_run(timing, plan.trials))
                say(f"  {runs[name][-1]['trials_per_hour']:.0f} trials/h, {runs[name][-1]['cpu_s_per_trial']:.2f} "
                    f"CPU s/trial (start-up {timing.startup_s:.2f} s, batch {timing.batch_s:.1f} s)")
                _check_identical(name, out, Path(tmp) / "first")
    records = [_median(name, r, plan) for name, r in runs.items()]
    return [*records, _cost(*records)]


def _run(timing: Timing, trials: int) -> dict:
    return {"startup_s": round(timing.startup_s, 3), "batch_s": round(timing.batch_s, 3),
            "trials_per_hour": round(trials / timing.batch_s * 3600.0, 1),
            "trials_per_hour_with_startup": round(trials / (timing.startup_s + timing.batch_s) * 3600.0, 1),
            "cpu_s_per_trial": round(timing.batch_cpu_s / trials, 4)}


def _median(runner: str, runs: list[dict], plan: ThroughputPlan) -> dict:
    rates = [r["trials_per_hour"] for r in runs]
    middle = dict(sorted(runs, key=lambda r: r["trials_per_hour"])[(len(runs) - 1) // 2])
    return {"measure": "trials", "runner": runner, "jobs": plan.jobs, "trials": plan.trials,
            "sim_seconds": plan.sim_seconds, **middle, "cpu_s_per_trial": statistics.median(r["cpu_s_per_trial"]
                                                                                            for r in runs),
            "runs_trials_per_hour": rates, "runs_cpu_s_per_trial": [r["cpu_s_per_trial"] for r in runs],
            "spread": round((max(rates) - min(rates)) / 2 / middle["trials_per_hour"], 3)}


def _cost(engine: dict, bare: dict) -> dict:
    """The engine's cost: how much fewer trials an hour it does than the bare runner, in % of the bare runner's."""
    def cost(key: str) -> float:
        return round(100.0 * (1.0 - engine[key] / bare[key]), 1)

    pairs = [round(100.0 * (1.0 - e / b), 1) for e, b in
             zip(engine["runs_trials_per_hour"], bare["runs_trials_per_hour"])]
    cpu_pairs = [round(100.0 * (e / b - 1.0), 1) for e, b in
                 zip(engine["runs_cpu_s_per_trial"], bare["runs_cpu_s_per_trial"])]
    return {"measure": "engine cost", "cost_pct": cost("trials_per_hour"),
            "cost_with_startup_pct": cost("trials_per_hour_with_startup"), "cost_pct_per_pair": pairs,
            "cost_pct_median_pair": statistics.median(pairs),
            "cpu_cost_pct": round(100.0 * (engine["cpu_s_per_trial"] / bare["cpu_s_per_trial"] - 1.0), 1),
            "cpu_cost_pct_per_pair": cpu_pairs}


def _check_identical(name: str, out: Path, first: Path) -> None:
    """Every run's files but timing.json byte for byte those of the first run: the runner changes nothing."""
    files = {p.relative_to(out): p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file()
             and p.name != TIMING_FILE}
    if not first.exists():
        out.rename(first)
        return
    kept = {p.relative_to(first): p.read_bytes() for p in sorted(first.rglob("*")) if p.is_file()
            and p.name != TIMING_FILE}
    if files != kept:
        differ = sorted(str(k) for k in set(files) | set(kept) if files.get(k) != kept.get(k))
        raise ThroughputError(f"{name}: the trial files differ from the first run's: {', '.join(differ[:4])}")


def format_table(records: list[dict]) -> str:
    lines = [f"{'runner':<8}{'jobs':>5}{'trials':>8}{'sim s':>8}{'start-up s':>12}{'batch s':>9}{'trials/h':>10}"
             f"{'spread':>8}{'with start-up':>15}{'CPU s/trial':>13}"]
    for r in (r for r in records if r["measure"] == "trials"):
        lines.append(f"{r['runner']:<8}{r['jobs']:>5}{r['trials']:>8}{r['sim_seconds']:>8g}{r['startup_s']:>12.2f}"
                     f"{r['batch_s']:>9.1f}{r['trials_per_hour']:>10.0f}{'±' + format(r['spread'], '.0%'):>8}"
                     f"{r['trials_per_hour_with_startup']:>15.0f}{r['cpu_s_per_trial']:>13.2f}")
    cost = next(r for r in records if r["measure"] == "engine cost")

    def listed(values: list[float]) -> str:
        return ", ".join(f"{v:+.1f}%" for v in values)

    lines.append(f"engine cost: {cost['cost_pct']:+.1f}% of the bare runner's trials/h (per pair of runs "
                 f"{listed(cost['cost_pct_per_pair'])}; median {cost['cost_pct_median_pair']:+.1f}%), "
                 f"{cost['cost_with_startup_pct']:+.1f}% counting start-up; CPU per trial {cost['cpu_cost_pct']:+.1f}%"
                 f" (per pair {listed(cost['cpu_cost_pct_per_pair'])})")
    lines.append(f"(rows: the median of {len(cost['cost_pct_per_pair'])} runs, engine and bare alternately; spread: "
                 "half the range of trials/h over the median; start-up: starting the runner, left out of trials/h; "
                 "CPU s/trial: user + system seconds of the batch in the runner's processes; the trial files of every "
                 "run were byte-identical)")
    return "\n".join(lines)
