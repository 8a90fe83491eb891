"""Performance split into the state mix and the efficiency within it, per trial, in committed runs' 6.1 and 6.2."""
from __future__ import annotations

import json
import sys
from collections import Counter
from pathlib import Path

from tools.analysis.legs import deliveries_by_pickup
from tools.experiments import stats
from tools.experiments.allocation import load_calibration, state_mix
from tools.experiments.trials import load_events

PHASES = ("initial", "vacancy")
GROUPS = ("vc", "random", "static")
# the runs and the calibration each one's c(n, m) comes from
RUNS = {"paper-2026-12-22": "paper-2026-12-22", "block-1.85": "block-1.85", "block-1.85-alpha-0.2": "block-1.85",
        "block-1.85-t20": "block-1.85-t20"}


def trial_split(result: dict, c: dict) -> tuple[float, float]:
    """(the state mix's prediction, measured / prediction) of one trial's stable period."""
    mix = state_mix(c, stats.shares(result), result["values"])["performance"]
    return mix, stats.performance(result) / mix


def measure(run: Path, c: dict) -> dict:
    """Per phase and group: the mix, the efficiency and the performance, described over the trials."""
    out = {}
    for phase in PHASES:
        for group in GROUPS:
            results = [json.loads(p.read_text()) for p in sorted((run / phase / group).glob("trial-*/result.json"))]
            if not results:
                continue
            split = [trial_split(r, c) for r in results]
            out[f"{phase}/{group}"] = {"mix": [m for m, _ in split], "efficiency": [e for _, e in split],
                                       "performance": [stats.performance(r) for r in results]}
    return out


def legs(run: Path, phase: str, group: str) -> Counter:
    """Deliveries in the stable period by (the circuit of the robot's last pick-up, the circuit delivered on)."""
    counts: Counter = Counter()
    for trial in sorted((run / phase / group).glob("trial-*")):
        stable_ns = json.loads((trial / "result.json").read_text())["spec"]["stable_start"] * 1e9
        for picked, delivery in deliveries_by_pickup(load_events(trial), stable_ns):
            counts[picked, delivery.circuit] += 1
    return counts


def legs_line(counts: Counter) -> str:
    total = sum(counts.values())
    cross = sum(n for (a, b), n in counts.items() if a != b)
    split = ", ".join(f"{a}->{b} {100 * n / total:.1f}%" for (a, b), n in sorted(counts.items()))
    return f"{total} deliveries, {100 * cross / total:.1f}% after a pick-up on the other circuit ({split})"


def line(name: str, values: list[float]) -> str:
    d = stats.describe(values)
    return f"{name} {d['mean']:.3f} +- {d['sd']:.3f}"


def paper_shares(phase: str) -> dict[str, float]:
    """The paper's learners' mean time in each state h:l (its Tables 1-4)."""
    table = stats.PAPER_TABLES[phase]
    robots = table["robots"]
    return {f"{h}:{robots - h}": share for h, share in enumerate(table["A"]["mean"])}


if __name__ == "__main__":
    root = Path(__file__).resolve().parents[1]
    for name in sys.argv[1:] or list(RUNS):
        c = load_calibration(root / RUNS.get(name, name) / "calibration.json")
        groups = measure(root / name, c)
        for key, v in groups.items():
            print(f"{name} {key} (n={len(v['mix'])}): {line('state mix predicts', v['mix'])}, "
                  f"{line('efficiency', v['efficiency'])}, {line('measured', v['performance'])}")
        if "vacancy/vc" in groups:
            need = stats.describe(groups["vacancy/static"]["performance"])["mean"] / stats.describe(
                groups["vacancy/vc"]["efficiency"])["mean"]
            test = stats.welch(groups["vacancy/vc"]["efficiency"], groups["vacancy/static"]["efficiency"])
            print(f"  vacancy: learners' efficiency against static's, Welch p = {test['p']:.2g}; at the learners' "
                  f"efficiency, beating the static group needs a state mix above {need:.2f}")
            paper = state_mix(c, paper_shares("vacancy"), (17.0, 14.0))["performance"]
            print(f"  the paper's Table 2 learners' states, scored by this world's c(n, m): {paper:.2f}")
            for group in GROUPS:
                print(f"  vacancy/{group} stable period: {legs_line(legs(root / name, 'vacancy', group))}")

