"""`vchain bench --checkpoints`: what an in-process trial's checkpoints cost (a snapshot every CHECKPOINT_EVERY_S
simulated s, as every trial of the engine keeps), against the same trial without, alternating, same seed."""
from __future__ import annotations

import shutil
import statistics
import tempfile
import time
from pathlib import Path

from tools.experiments.trials import CHECKPOINT_EVERY_S, RESULT_FILE, TrialSpec, run_trial

ROBOTS = 6


class CheckpointBenchError(RuntimeError):
    """The trials with and without checkpoints wrote different results."""


def _spec(sim_seconds: float, seed: int, out: Path) -> TrialSpec:
    ids = tuple(f"r{i}" for i in range(ROBOTS))
    return TrialSpec(experiment="bench", group="vc", trial=0, seed=seed, robot_ids=ids, controller="vc",
                     sim_seconds=sim_seconds, stable_start=sim_seconds / 4, out_dir=out,
                     bin_s=max(30.0, sim_seconds / 12))


def _timed(spec: TrialSpec, every_s: float | None) -> tuple[float, float, bytes]:
    wall, cpu = time.perf_counter(), time.process_time()
    run_trial(spec, checkpoint_every_s=every_s)
    return time.perf_counter() - wall, time.process_time() - cpu, (spec.out_dir / RESULT_FILE).read_bytes()


def measure(sim_seconds: float, repeats: int, seed: int, every_s: float = CHECKPOINT_EVERY_S,
            say=lambda text: None) -> dict:
    """Medians of `repeats` pairs (the order flipped each pair), and the cost in % of the trial without."""
    runs: dict[str, list[tuple[float, float]]] = {"with": [], "without": []}
    scratch = Path(tempfile.mkdtemp(prefix="vchain-bench-checkpoints-"))
    try:
        results = set()
        run_trial(_spec(60.0, seed, scratch / "warm-up"), checkpoint_every_s=30.0)   # imports, numba's caches
        for i in range(repeats):
            for mode in (("with", "without") if i % 2 == 0 else ("without", "with")):
                spec = _spec(sim_seconds, seed, scratch / "trial")   # one directory: result.json names it
                shutil.rmtree(spec.out_dir, ignore_errors=True)
                wall, cpu, result = _timed(spec, every_s if mode == "with" else None)
                runs[mode].append((wall, cpu))
                results.add(result)
                say(f"pair {i + 1}/{repeats}, {mode} checkpoints: {wall:.2f} s wall, {cpu:.2f} s CPU")
        if len(results) != 1:
            raise CheckpointBenchError("trials with and without checkpoints wrote different result.json")
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    return _summary(runs, sim_seconds, every_s, repeats)


def _summary(runs: dict, sim_seconds: float, every_s: float, repeats: int) -> dict:
    def median(mode: str, k: int) -> float:
        return statistics.median(r[k] for r in runs[mode])

    def cost(k: int) -> float:
        return round(100.0 * (median("with", k) / median("without", k) - 1.0), 2)

    pairs = [round(100.0 * (w[0] / o[0] - 1.0), 2) for w, o in zip(runs["with"], runs["without"])]
    return {"measure": "checkpoint cost", "robots": ROBOTS, "sim_seconds": sim_seconds, "every_s": every_s,
            "snapshots": int(sim_seconds // every_s), "repeats": repeats,
            "wall_s_with": round(median("with", 0), 3), "wall_s_without": round(median("without", 0), 3),
            "cpu_s_with": round(median("with", 1), 3), "cpu_s_without": round(median("without", 1), 3),
            "cost_pct": cost(0), "cpu_cost_pct": cost(1), "cost_pct_per_pair": pairs}


def format_summary(s: dict) -> str:
    return (f"checkpoints of an in-process trial ({s['robots']} robots, {s['sim_seconds']:g} simulated s, a snapshot "
            f"every {s['every_s']:g} s: {s['snapshots']}), medians of {s['repeats']} alternating pairs:\n"
            f"  wall  {s['wall_s_with']:.2f} s with, {s['wall_s_without']:.2f} s without: {s['cost_pct']:+.2f}%"
            f" (pairs: {', '.join(f'{p:+.2f}' for p in s['cost_pct_per_pair'])})\n"
            f"  CPU   {s['cpu_s_with']:.2f} s with, {s['cpu_s_without']:.2f} s without: {s['cpu_cost_pct']:+.2f}%")
