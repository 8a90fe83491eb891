"""Decision margins: what a learner gains by changing circuit, leg by leg, in the allocations the claims rest on.

The learners' state is the carrying bit alone, so both actions open at a decision lead to the same next state and
Q(s, a) - Q(s, b) is the difference of the two legs' expected rewards (docs/sensitivity.md). At an empty robot's
decision the legs are "to a source of my circuit" (own) and "to a source of the other" (change); at a loaded
robot's, likewise to a sink. The margin of a decision, in reward units, is

    margin = (r_other - p * a(change leg)) - (r_home - p * a(own leg))

with a() the mean avoidances sensed on such legs: positive, the change pays and a robot that has sampled it
moves; negative, it stays. A robot moves if either of its decisions has a positive margin (a change at one
decision is followed by own legs of the new circuit, which then look better), so an allocation's verdict uses the
larger of the two.

The legs are measured where they happen: in each allocation h:l (h robots dedicated to the high-value circuit,
l to the low), with Q-tables fixed (alpha = 0) at a greedy choice of the robot's circuit and the scenario's
epsilon, so robots explore change legs as converged learners do and the allocation stays put. What the claims
need:

    3:3   neither circuit's robots gain by moving       (6.1: the group holds 3:3, no fourth robot is drawn up)
    4:2   the high-value robots gain by moving down     (6.1: 4:2 dissolves into 3:3)
    2:3   the low-value robots gain by moving up        (6.2: the vacancy a breakdown opens is filled)
    3:2   neither circuit's robots gain by moving       (6.2, 6.3: the group holds 3:2)
"""
from __future__ import annotations

import math
import statistics
from pathlib import Path

import numpy as np

ALLOCATIONS = ((3, 3), (4, 2), (2, 3), (3, 2))      # (robots on the high-value circuit, on the low-value one)
WANTED = {(3, 3): ("stay", "stay", "6.1: 3:3 holds"), (4, 2): ("move", None, "6.1: 4:2 dissolves"),
          (2, 3): (None, "move", "6.2: the vacancy is filled"), (3, 2): ("stay", "stay", "6.2: 3:2 holds")}
DECISIONS = (("empty", "source"), ("loaded", "sink"))   # (decision, role of the legs it chooses between)
SCENARIO_FILE = "margins-scenario.toml"


# ---------------------------------------------------------------- the trials
def fixed_scenario_table(scenario_path: Path | None) -> dict:
    """The scenario's TOML table with learning.alpha = 0: the Q-tables stay as dedicated."""
    import tomllib

    from world.protocol.scenario import scenario_path as packaged

    table = tomllib.loads(packaged(scenario_path).read_text()) if scenario_path is not None else {}
    table.setdefault("learning", {})["alpha"] = 0.0
    return table


def dedicated_tables(scenario, circuits: list[int], directory: Path) -> tuple[str, ...]:
    """Q-tables r0, r1, ... each greedy for its circuit in both states (1 for its circuit's actions, 0 for the
    rest), written to directory; returns the robot ids."""
    from robot_agent.agent import actions_of
    from robot_agent.policies import save_qtable

    actions = actions_of(scenario)
    directory.mkdir(parents=True, exist_ok=True)
    ids = []
    for i, circuit in enumerate(circuits):
        q = np.zeros((2, len(actions)))
        for a in actions:
            q[0 if a.role == "source" else 1, a.index] = 1.0 if a.circuit == circuit else 0.0
        rid = f"r{i}"
        save_qtable(directory / f"{rid}.json", rid, actions, q, 0)
        ids.append(rid)
    return tuple(ids)


def build_specs(sim_seconds: float, warmup_s: float, repeats: int, seed: int, trials_dir: Path,
                scenario_path: Path | None) -> list:
    """The trials of every allocation in ALLOCATIONS, `repeats` each, under trials_dir/margins/."""
    import tomli_w

    from tools.experiments.trials import TrialSpec, trial_seed
    from world.protocol.scenario import from_dict

    root = Path(trials_dir) / "margins"
    root.mkdir(parents=True, exist_ok=True)
    table = fixed_scenario_table(scenario_path)
    fixed = root / SCENARIO_FILE
    fixed.write_text(tomli_w.dumps(table))
    scenario = from_dict(table)
    high = 1 + int(np.argmax(scenario.referee.circuit_values))
    low = 3 - high
    specs = []
    for h, lo in ALLOCATIONS:
        group = f"dedicated-{h}-{lo}"
        ids = dedicated_tables(scenario, [high] * h + [low] * lo, root / group / "qtables-in")
        for k in range(repeats):
            out = root / group / f"trial-{k:03d}"
            specs.append(TrialSpec(
                experiment="margins", group=group, trial=k, seed=trial_seed(seed, f"margins:{group}", k),
                robot_ids=ids, controller="vc", sim_seconds=sim_seconds, stable_start=warmup_s, out_dir=out,
                qtables_in=root / group / "qtables-in", bin_s=max(30.0, min(300.0, sim_seconds / 4)),
                scenario=fixed, legs=True))
    return specs


# ---------------------------------------------------------------- the arithmetic
def _decision_margin(results: list[dict], home: int, role: str, values, punishment: float) -> dict:
    """Pooled own and change leg avoidances of the robots dedicated to `home`, and the margin, with its standard
    error over the trials."""
    other = 3 - home
    own, change, per_trial = [0, 0], [0, 0], []
    for result in results:
        t_own, t_change = [0, 0], [0, 0]
        for rid, d in result["dedicated"].items():
            if d["greedy_circuit_at_start"] != home:
                continue
            legs = result.get("legs_stable", {}).get(rid, {})
            for kind, cell in (("own", t_own), ("change", t_change)):
                n, a = legs.get(f"{kind} {role}", (0, 0))
                cell[0] += n
                cell[1] += a
        for total, part in ((own, t_own), (change, t_change)):
            total[0] += part[0]
            total[1] += part[1]
        if t_own[0] and t_change[0]:
            per_trial.append(_margin(t_own, t_change, home, other, values, punishment))
    margin = _margin(own, change, home, other, values, punishment) if own[0] and change[0] else None
    se = statistics.stdev(per_trial) / math.sqrt(len(per_trial)) if len(per_trial) > 1 else None
    return {"own_legs": own[0], "own_avoidances": own[1] / own[0] if own[0] else None,
            "change_legs": change[0], "change_avoidances": change[1] / change[0] if change[0] else None,
            "margin": margin, "margin_se": se}


def _margin(own, change, home: int, other: int, values, punishment: float) -> float:
    return (values[other - 1] - punishment * change[1] / change[0]) - (values[home - 1] - punishment * own[1] / own[0])


def measure(results: list[dict], values, punishment: float) -> dict:
    """{"h:l": {"high": {"empty": cell, "loaded": cell, "best": margin}, "low": {...}}} from finished trials."""
    high = 1 + int(np.argmax(values))
    out: dict[str, dict] = {}
    for h, lo in ALLOCATIONS:
        group = [r for r in results if r["spec"]["group"] == f"dedicated-{h}-{lo}"]
        row: dict[str, dict] = {}
        for name, home, count in (("high", high, h), ("low", 3 - high, lo)):
            cells = {d: _decision_margin(group, home, role, values, punishment) for d, role in DECISIONS}
            known = [c["margin"] for c in cells.values() if c["margin"] is not None]
            row[name] = {**cells, "robots": count, "best": max(known) if known else None}
        out[f"{h}:{lo}"] = {"trials": len(group), **row}
    return out


def verdicts(margins: dict) -> list[dict]:
    """One PASS/FAIL line per allocation: do its robots move, or stay, as the claims need?"""
    out = []
    for (h, lo), (high_wants, low_wants, claim) in WANTED.items():
        row = margins.get(f"{h}:{lo}", {})
        parts, ok = [], True
        for name, wants in (("high", high_wants), ("low", low_wants)):
            if wants is None:
                continue
            best = row.get(name, {}).get("best")
            if best is None:
                parts.append(f"{name}-value robots: not measured")
                ok = False
                continue
            good = best > 0 if wants == "move" else best < 0
            ok = ok and good
            parts.append(f"{name}-value robots {'gain' if best > 0 else 'lose'} {abs(best):.2f} by moving "
                         f"(should {wants})")
        out.append({"check": f"margins {h}:{lo}", "pass": ok,
                    "line": f"{'PASS' if ok else 'FAIL'}  {claim}: in {h}:{lo}, {'; '.join(parts)}"})
    return out


def format_table(margins: dict) -> list[str]:
    """The margins as text lines: per allocation and circuit, each decision's own and change legs and margin."""
    lines = ["decision margins (reward of the change leg less that of the own leg; + means the change pays):",
             f"{'':8}{'robots':<14}{'decision':<10}{'own a':>8}{'change a':>10}{'legs':>6}{'margin':>9}{'se':>7}"]
    for key, row in margins.items():
        for name in ("high", "low"):
            for decision, _ in DECISIONS:
                c = row[name][decision]
                lines.append(f"{key:<8}{row[name]['robots']} {name + '-value':<12}{decision:<10}"
                             f"{_num(c['own_avoidances']):>8}{_num(c['change_avoidances']):>10}"
                             f"{c['change_legs']:>6}{_num(c['margin'], sign=True):>9}{_num(c['margin_se']):>7}")
    return lines


def _num(v: float | None, sign: bool = False) -> str:
    return "-" if v is None else (f"{v:+.2f}" if sign else f"{v:.2f}")
