"""How far a learner's untried source lags its own at the breakdown, and whether that decides the vacancy chain.

For each committed vacancy trial (6.2): the robots left on the low-value circuit start from the Q-tables their
6.1 trial ended with; their stale gap is Q(empty, own source) - Q(empty, the high-value circuit's source), and the
same of their sinks, in reward units (a change pays at most r1 - r2 + p * (avoidances saved), about 3 in the
paper's own numbers). The smallest gap among them is set against the trial's stable share of 3:2. Run from the
repository root:

    .venv/bin/python experiments/congestion-model/stale_gap.py experiments/paper-2026-12-22 experiments/block-1.85-t20

With --model it prints the same median gap for the congestion model's learners (its default world, 10 trials of
six robots) after the paper's 5 h of 6.1 and after 20 h.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
from scipy import stats


def gaps(run: Path) -> list[tuple[float, float, float]]:
    """(smallest low-robot gap, median gap of every robot and decision, 3:2 share) per vacancy trial that left two
    robots greedy for the high-value source; a low robot's gap is the larger of its source and sink gaps."""
    rows = []
    for trial in sorted((run / "vacancy" / "vc").glob("trial-*")):
        result = json.loads((trial / "result.json").read_text())
        source = run / "initial" / "vc" / trial.name / "qtables"
        high = int(result["high_circuit"])
        own_source, high_source = (2, 0) if high == 1 else (0, 2)   # action indexes: source 1, sink 1, source 2, ...
        own_sink, high_sink = own_source + 1, high_source + 1
        low_gaps, every, highs = [], [], 0
        for robot in result["spec"]["robot_ids"]:
            q = np.array(json.loads((source / f"{robot}.json").read_text())["q"])
            every += table_gaps([q])
            if q[0, own_source] > q[0, high_source]:   # greedy for the low-value source: must flip both decisions
                low_gaps.append(max(q[0, own_source] - q[0, high_source], q[1, own_sink] - q[1, high_sink]))
            else:
                highs += 1
        if highs != 2:   # no vacancy to fill (three still greedy for the high-value circuit), or an odd start
            continue
        share = result["stable"]["state_percent"].get("3:2", 0.0)
        rows.append((min(low_gaps), float(np.median(every)), share))
    return rows


def table_gaps(qtables) -> list[float]:
    """|Q(empty, source 1) - Q(empty, source 2)| and the same of the sinks, for every table."""
    return [g for q in map(np.array, qtables) for g in (abs(q[0, 0] - q[0, 2]), abs(q[1, 1] - q[1, 3]))]


def model_gaps(hours: float, trials: int = 10) -> list[float]:
    from dataclasses import replace
    from tools.experiments.congestion import CongestionWorld, phase_trials, run_model_trial
    specs = [replace(s, sim_seconds=hours * 3600.0) for s in phase_trials("initial", trials, 0, {}) if s.group == "vc"]
    return table_gaps(q for s in specs for q in run_model_trial(s, CongestionWorld())["qtables"].values())


def main(runs: list[str]) -> int:
    if runs == ["--model"]:
        for hours in (5.0, 20.0):
            g = np.array(model_gaps(hours))
            print(f"congestion model, 6.1 after {hours:g} h: gap between a robot's two sources or sinks, median "
                  f"{np.median(g):.1f} (IQR {np.percentile(g, 25):.1f} to {np.percentile(g, 75):.1f}), {len(g)} gaps")
        return 0
    for run in map(Path, runs):
        tables = sorted((run / "initial" / "vc").glob("trial-*/qtables/*.json"))
        every = table_gaps(np.array(json.loads(t.read_text())["q"]) for t in tables)
        print(f"{run}: every 6.1 learner's final table ({len(tables)}): gap between its two sources or sinks, "
              f"median {np.median(every):.1f} (IQR {np.percentile(every, 25):.1f} to {np.percentile(every, 75):.1f})")
        rows = gaps(run)
        smallest, medians, share = (np.array(c) for c in zip(*rows))
        rho = stats.spearmanr(smallest, share)
        print(f"{run}: {len(rows)} vacancy trials with two robots left on the high-value circuit; gap between "
              f"a robot's two sources or sinks at the breakdown, "
              f"median {np.median(medians):.1f} reward units; smallest low-robot gap median {np.median(smallest):.1f} "
              f"(range {smallest.min():.1f} to {smallest.max():.1f}); Spearman rho(smallest gap, stable 3:2 share) "
              f"= {rho.statistic:.2f}, p = {rho.pvalue:.3g}")
        for g, s in sorted(zip(smallest, share)):
            print(f"  smallest gap {g:6.1f}  3:2 {s:5.1f}%")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
