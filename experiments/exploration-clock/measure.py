"""The exploration clock, measured in committed runs: change sampling and the time to the first low->high move."""
from __future__ import annotations

import math
import statistics
import sys
from pathlib import Path

from tools.analysis.chains import vacancy_chain_moves
from tools.analysis.exploration import change_sampling, samples_to_cross
from tools.experiments.trials import load_events

EPSILON = 0.1
MARGINS = (-0.96, 0.87)   # block-1.85's margins of a change, in 3:3 before the breakdown and 2:3 after (sensitivity.md)
LOW = 2   # circuit 2 (r2 = 14) is the low-value circuit in both phases measured
PHASES = (("initial", 4500.0, 18000.0), ("vacancy", 0.0, 9000.0))   # initial: its stable period; vacancy: 2.5 h


def first_fill_hours(events) -> float | None:
    """Hours from the phase's start, the breakdown (the broken robot never joins the vacancy phase), to the first
    low->high move (None: none in the trial)."""
    moves = [m for m in vacancy_chain_moves(events).every_move() if m.direction == "low->high"]
    return round(moves[0].t / 3600, 2) if moves else None


def measure(run: Path) -> float:
    """Print the change sampling of both phases; return the vacancy phase's decisions per robot-hour."""
    rate = math.nan
    for phase, start_s, end_s in PHASES:
        trials = sorted((run / phase / "vc").glob("trial-*/result.json"))
        if not trials:   # a run of the vacancy phase alone (its initial phase is another run's)
            continue
        trials = [t.parent for t in trials]
        total = [0, 0, 0.0]
        fills = []
        for trial in trials:
            events = load_events(trial)
            ex = change_sampling(events, LOW, start_s, end_s)
            total[0] += ex.decisions
            total[1] += ex.changes
            total[2] += ex.robot_hours
            if phase == "vacancy":
                fills.append(first_fill_hours(events))
        d, c, h = total
        print(f"{run.name} {phase} {start_s:.0f}-{end_s:.0f} s, {len(trials)} trials: decisions {d}, changes {c}, "
              f"share {c / d:.3f}, robot-hours at the low circuit {h:.1f}, changes/h {c / h:.2f}, "
              f"decisions/h {d / h:.1f}")
        if phase == "vacancy":
            rate = d / h
        if fills:
            done = [f for f in fills if f is not None]
            print(f"  first low->high move after the breakdown, h: {fills}; "
                  f"median of {len(done)} {statistics.median(done):.2f}, none in {len(fills) - len(done)}")
    return rate


if __name__ == "__main__":
    root = Path(__file__).resolve().parents[1]
    rates = {name: measure(root / name) for name in sys.argv[1:] or ["paper-2026-12-22", "block-1.85"]}
    for alpha in (0.1, 0.2):
        k = samples_to_cross(*MARGINS, alpha)
        print(f"block-1.85 margins ({MARGINS[0]:+.2f} in 3:3, {MARGINS[1]:+.2f} in 2:3): k* = {k:.2f} "
              f"explored change legs at alpha {alpha}")
        for name, rate in rates.items():
            print(f"  {name}: explored changes at epsilon/2 of {rate:.1f} decisions/h = {EPSILON / 2 * rate:.2f}/h, "
                  f"mean-free first fill {k / (EPSILON / 2 * rate):.2f} h")
