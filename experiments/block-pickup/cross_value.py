"""Where a run's weighted performance comes from after a breakdown: the learners' own-circuit deliveries against
their cross-deliveries (an item picked up on one circuit and delivered on the other), next to the static group;
and the learners' greedy policies at the end of 6.1 ("1->2": pick up on circuit 1, deliver on circuit 2).

Each stable-period delivery of 6.2 (vacancy) counts 10 on the high-value circuit and 1 on the low, as the claims
weigh performance, and is classed by the circuit of the robot's last pick-up. Static robots never cross, so the
learners' own deliveries alone say what their circuits earn; the cross-deliveries what their mixing adds.

    .venv/bin/python experiments/block-pickup/cross_value.py [RUN ...]   (a run directory or a name under
    experiments/; default: the committed runs below)
"""
from __future__ import annotations

import json
import statistics
import sys
from collections import Counter
from pathlib import Path

from scipy import stats

from tools.analysis.legs import deliveries_by_pickup
from tools.experiments.trials import load_events

PHASE, STABLE_START_S = "vacancy", 9000.0   # 6.2's stable period: after its 2.5 h convergence
RUNS = ("paper-2026-12-22", "block-1.85-t20", "block-1.85-alpha-0.2", "block-ends", "block-pickup")


def split(trial: Path) -> tuple[float, float]:
    """(own deliveries, cross-deliveries), weighted per minute of the trial's stable period."""
    result = json.loads((trial / "result.json").read_text())
    high, minutes = result["high_circuit"], (result["spec"]["sim_seconds"] - STABLE_START_S) / 60
    own = cross = 0.0
    for picked, delivery in deliveries_by_pickup(load_events(trial), STABLE_START_S * 1e9):
        weight = (10.0 if delivery.circuit == high else 1.0) / minutes
        if picked == delivery.circuit:
            own += weight
        else:
            cross += weight
    return own, cross


def describe(run: Path) -> str:
    groups = {g: [split(t.parent) for t in sorted((run / PHASE / g).glob("trial-*/result.json"))]
              for g in ("vc", "static")}
    own, cross = [o for o, _ in groups["vc"]], [c for _, c in groups["vc"]]
    static = [o + c for o, c in groups["static"]]
    total = statistics.fmean(own) + statistics.fmean(cross)
    p = stats.ttest_ind(own, static, equal_var=False).pvalue
    return (f"{run.name:22s} learners {total:6.2f} = own {statistics.fmean(own):6.2f} + cross "
            f"{statistics.fmean(cross):5.2f} ({100 * statistics.fmean(cross) / total:4.1f}%); static 2:3 "
            f"{statistics.fmean(static):6.2f}; own alone against static: Welch p = {p:.2g} (n = {len(own)}, "
            f"{len(static)})")


def policies(run: Path) -> str | None:
    """The learners' greedy policies at the end of 6.1, counted over its trials' robots (None: no 6.1 here)."""
    count: Counter[str] = Counter()
    for path in sorted((run / "initial" / "vc").glob("trial-*/result.json")):
        count.update(d["greedy_policy"] for d in json.loads(path.read_text())["dedicated"].values())
    if not count:
        return None
    return f"{run.name:22s} 6.1's greedy policies: " + ", ".join(f"{k} {v}" for k, v in sorted(count.items()))


def main(argv: list[str]) -> None:
    root = Path(__file__).resolve().parents[1]
    runs = [Path(name) if Path(name).is_dir() else root / name for name in argv or RUNS]
    for run in runs:
        print(describe(run))
    for line in filter(None, map(policies, runs)):
        print(line)


if __name__ == "__main__":
    main(sys.argv[1:])
