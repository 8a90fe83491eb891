"""The environment's cost over the bare in-process runner at six robots: `python -m tools.marl.bench [SECONDS [N]]`."""
from __future__ import annotations

import json
import statistics
import sys
import time

from tools.marl.env import VacancyChainEnv
from tools.marl.train import paper_learners, run_episode
from tools.run.inproc import default_agents, run_inproc
from world.protocol.scenario import Scenario

ROBOTS = 6
USAGE = "usage: python -m tools.marl.bench [SIM_SECONDS [REPEATS]]"


def time_inproc(sim_seconds: float, seed: int) -> float:
    started = time.perf_counter()
    run_inproc(Scenario(), default_agents(ROBOTS, seed=seed), seed, sim_seconds)
    return time.perf_counter() - started


def time_env(sim_seconds: float, seed: int, sensors: bool = False) -> float:
    started = time.perf_counter()
    env = VacancyChainEnv(ROBOTS, sim_seconds, sensors=sensors)
    run_episode(env, paper_learners(env, seed), seed)
    return time.perf_counter() - started


def bench(sim_seconds: float = 600.0, repeats: int = 5, seed: int = 0) -> dict:
    """Wall seconds per configuration (medians of `repeats` alternating runs), ticks per second and the overheads.

    Both run the paper's Q-learning with one seed, so both simulate the same run tick for tick (tests/tools/marl
    checks that): what differs is the environment's own cost."""
    timers = {"inproc": lambda: time_inproc(sim_seconds, seed), "env": lambda: time_env(sim_seconds, seed),
              "env --sensors": lambda: time_env(sim_seconds, seed, sensors=True)}
    time_inproc(10.0, seed), time_env(10.0, seed)   # warm: imports, the sensors' compiled kernels, caches
    runs: dict[str, list[float]] = {name: [] for name in timers}
    names = list(timers)
    for k in range(repeats):
        for name in names[k % 3:] + names[:k % 3]:   # each goes first in turn
            runs[name].append(timers[name]())
    ticks = round(sim_seconds / Scenario().clock.dt)
    medians = {name: statistics.median(walls) for name, walls in runs.items()}
    return {"robots": ROBOTS, "ticks": ticks, "repeats": repeats,
            "rows": [{"runner": name, "wall_s": round(wall, 3), "ticks_per_s": round(ticks / wall),
                      "spread": round((max(runs[name]) - min(runs[name])) / 2 / wall, 3),
                      "over_inproc": round(wall / medians["inproc"] - 1.0, 3)}
                     for name, wall in medians.items()]}


def format_bench(result: dict) -> str:
    lines = [f"{result['robots']} robots, {result['ticks']} ticks, medians of {result['repeats']} alternating runs",
             f"{'runner':<15}{'wall s':>8}{'ticks/s':>9}{'spread':>8}{'over inproc':>13}"]
    for row in result["rows"]:
        lines.append(f"{row['runner']:<15}{row['wall_s']:>8.2f}{row['ticks_per_s']:>9}{row['spread']:>7.0%} "
                     f"{row['over_inproc']:>+12.1%}")
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    try:
        seconds, repeats = float(argv[0]) if argv else 600.0, int(argv[1]) if len(argv) > 1 else 5
        if len(argv) > 2 or seconds <= 0 or repeats <= 0:
            raise ValueError
    except ValueError:
        print(USAGE, file=sys.stderr)
        return 2
    result = bench(seconds, repeats)
    print(format_bench(result))
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
