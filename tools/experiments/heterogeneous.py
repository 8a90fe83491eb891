"""`vchain experiment heterogeneous`: a group of two robot kinds (the paper's future work) against random and the
best static heterogeneous allocation, then a breakdown of a robot of each kind.

Phases, in order, each into OUT/heterogeneous/<phase>/<group>/trial-NNN (the layout of every experiment):

    calibrate    static trials of every mix of kinds on circuit 1 (the rest on circuit 2): c(n, mix)
    initial      six robots: learning (vc), random, and static at the best assignment of robots to circuits
    <kind>-down  from each initial learning trial's Q-tables, a robot of that kind removed (one dedicated to the
                 high-value circuit where there is one): learning and random

OUT/heterogeneous/section.md (the report's section), aggregate.json, calibration.json and the figure are rebuilt
after each phase; report.md includes the section.
"""
from __future__ import annotations

import itertools
import json
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from scipy import stats as st

from tools.errors import InputError
from tools.experiments import report, stats
from tools.experiments.allocation import circuit_segments, share_on
from tools.experiments.experiments import (ExperimentOptions, Phase, _say_failures, _spec, checked_scenario, durations,
                                           initial_phase_meta, removal_rng, run_phases, source_trials)
from tools.experiments.trials import load_result
from world.protocol.scenario import scenario_path

if TYPE_CHECKING:
    from tools.experiments.engine import Engine

NAME = "heterogeneous"
IDS = tuple(f"r{i}" for i in range(6))   # the paper's six robots
DEFAULT_KIND = "default"                 # robots that no kind names


# ---------------------------------------------------------------- the group
def kinds_of(scenario) -> dict[str, str]:
    """Each robot's kind name, in robot order."""
    return {r: (k.name if (k := scenario.kind_of(r)) is not None else DEFAULT_KIND) for r in IDS}


def kind_names(kinds: dict[str, str]) -> list[str]:
    return list(dict.fromkeys(kinds.values()))


def the_scenario(options: ExperimentOptions):
    """The scenario of the trials, checked to have at least two kinds among the six robots."""
    scenario = checked_scenario(options, IDS)
    if len(kind_names(kinds_of(scenario))) < 2:
        raise InputError(f"--scenario {options.scenario}: the heterogeneous experiment needs robot kinds "
                         f"([[robot_kinds]]) that give r0 to r5 at least two kinds")
    return scenario


def high_low(scenario) -> tuple[int, int]:
    values = scenario.referee.circuit_values
    high = 1 + int(np.argmax(values))
    return high, 2 if high == 1 else 1


def mix_name(counts: dict[str, int]) -> str:
    """'2fast+1slow': how many robots of each kind (kinds with none left out; 'none' for no robot)."""
    return "+".join(f"{n}{k}" for k, n in counts.items() if n) or "none"


def mix_of(robots, kinds: dict[str, str]) -> dict[str, int]:
    names = kind_names(kinds)
    return {k: sum(1 for r in robots if kinds[r] == k) for k in names}


# ---------------------------------------------------------------- the phases
def calibration_specs(phase: Phase, options: ExperimentOptions) -> tuple[list, dict]:
    """One static group per mix of kinds on circuit 1: the first robots of each kind there, the rest on circuit 2."""
    kinds = kinds_of(the_scenario(options))
    d = durations(phase, options.time_scale)
    names = kind_names(kinds)
    of_kind = {k: [r for r in IDS if kinds[r] == k] for k in names}
    specs = []
    for counts in itertools.product(*(range(len(of_kind[k]) + 1) for k in names)):
        on_one = {r for k, n in zip(names, counts) for r in of_kind[k][:n]}
        circuits = tuple(1 if r in on_one else 2 for r in IDS)
        group = "c1-" + mix_name(dict(zip(names, counts)))
        specs += [_spec(phase, group, i, options, IDS, d, controller="static", circuits=circuits)
                  for i in range(options.trials)]
    return specs, {"removals": {}}


def initial_specs(phase: Phase, options: ExperimentOptions) -> tuple[list, dict]:
    scenario = the_scenario(options)
    best = best_assignment(calibration(options.out, scenario), kinds_of(scenario), scenario)
    if best["circuits"] is None:
        raise InputError(f"{NAME}: no calibration under {options.out / NAME / 'calibrate'} covers a whole "
                         f"assignment; run `vchain experiment {NAME}` (its calibrate phase comes first)")
    d = durations(phase, options.time_scale)
    specs = []
    for i in range(options.trials):
        for group in phase.groups:
            circuits = tuple(best["circuits"]) if group == "static" else None
            specs.append(_spec(phase, group, i, options, IDS, d, circuits=circuits))
    return specs, {"removals": {}, "best_static": best}


def breakdown_specs(phase: Phase, options: ExperimentOptions) -> tuple[list, dict]:
    """From each initial learning trial, its robots less one of kind phase.remove, as vacancy's are built."""
    scenario = the_scenario(options)
    kinds = kinds_of(scenario)
    d = durations(phase, options.time_scale)
    specs, removals = [], {}
    for i, (src_dir, src) in enumerate(source_trials(phase, options)):
        removed, why = choose_of_kind(src, phase.remove, kinds, removal_rng(options.seed, phase, i))
        removals[i] = {"robot": removed, "why": why}
        ids = [r for r in src["spec"]["robot_ids"] if r != removed]
        kw = dict(values=tuple(src["values"]), removed=removed, source=str(src_dir))
        specs.append(_spec(phase, "vc", i, options, ids, d, qtables_in=src_dir / "qtables", **kw))
        specs.append(_spec(phase, "random", i, options, ids, d, **kw))
    return specs, {"removals": removals}


def choose_of_kind(result: dict, kind: str | None, kinds: dict[str, str], rng: np.random.Generator
                   ) -> tuple[str, str]:
    """A robot of `kind` dedicated to the high-value circuit, at random; if none, the one of that kind whose Q
    prefers the high-value circuit most (then the breakdown leaves no vacancy there)."""
    high = int(result["high_circuit"])
    mine = [r for r in result["spec"]["robot_ids"] if kinds.get(r) == kind]
    dedicated = result["dedicated"]
    candidates = [r for r in mine if dedicated[r]["greedy_circuit"] == high]
    if candidates:
        return str(rng.choice(candidates)), f"dedicated to the high-value circuit (one of {len(candidates)})"
    def margin(r: str) -> float:
        q = dedicated[r]["q_source"]
        return q[str(high)] - max(v for c, v in q.items() if c != str(high))
    return max(mine, key=margin), "no vacancy: none of its kind was dedicated to the high-value circuit"


def phases(options: ExperimentOptions) -> list[Phase]:
    kinds = kind_names(kinds_of(the_scenario(options)))
    initial = Phase(f"{NAME}/initial", "H.1", 6, 5.0, 1.25, ("vc", "random", "static"),
                    title="Initial task distribution of a heterogeneous group", build=initial_specs)
    return [Phase(f"{NAME}/calibrate", "H.0", 6, 2.0, 0.25, ("static",), build=calibration_specs,
                  title="Calibration: c(n, mix) for every mix of kinds on each circuit"), initial,
            *(Phase(f"{NAME}/{k}-down", "H.2", 5, 7.5, 2.5, ("vc", "random"), source=initial.name, remove=k,
                    build=breakdown_specs, title=f"Breakdown of a {k} robot") for k in kinds)]


def run_heterogeneous(options: ExperimentOptions, engine: Engine) -> int:
    """Every phase in order (each from the one before, in OUT), the section and report after each; 1 when a
    trial failed (later phases are then not run)."""
    if options.transport != "inproc":   # over Zenoh a static group must list its circuits in robot order
        raise InputError(f"{NAME}: static allocations by kind run in-process only; use --transport inproc")
    scenario = options.scenario if options.scenario is not None else scenario_path(NAME).resolve()
    options = replace(options, scenario=scenario, source=None)
    phases(options)   # a scenario without kinds fails here, before any trial
    options.out.mkdir(parents=True, exist_ok=True)
    failed = run_phases(phases(options), options, engine, after=lambda: build_section(options.out, options.alpha))
    _say_failures(failed, later=True)
    print(f"report: {options.out / 'report.md'} (section: {options.out / NAME / SECTION_FILE})")
    return 1 if failed else 0


# ---------------------------------------------------------------- calibration and the best static allocation
def calibration(out: Path, scenario) -> dict[int, dict[str, float]]:
    """c(n, mix): deliveries per simulated minute on circuit n in the stable periods of the calibration trials,
    pooled (total deliveries / total minutes) by the mix of kinds on n."""
    kinds = kinds_of(scenario)
    pooled: dict[tuple[int, str], list[float]] = {}
    for path in sorted((out / NAME / "calibrate").glob("*/trial-*")):
        result = load_result(path)
        if result is None:
            continue
        minutes = float(result["stable"]["duration_s"]) / 60.0
        for n in (1, 2):
            on = [r for r, c in zip(result["spec"]["robot_ids"], result["spec"]["circuits"]) if c == n]
            cell = pooled.setdefault((n, mix_name(mix_of(on, kinds))), [0.0, 0.0])
            cell[0] += minutes
            cell[1] += float(result["stable"]["deliveries"].get(str(n), 0))
    table: dict[int, dict[str, float]] = {}
    for (n, mix), (minutes, deliveries) in sorted(pooled.items()):
        if minutes > 0:
            table.setdefault(n, {})[mix] = deliveries / minutes
    return table


def best_assignment(c: dict[int, dict[str, float]], kinds: dict[str, str], scenario) -> dict:
    """Exhaustive over which robot serves which circuit (2^6 assignments): the one with the highest predicted
    weighted delivery rate w_high c(high, its mix) + w_low c(low, its mix); the first in robot order of equals."""
    high, low = high_low(scenario)
    weights = scenario.referee.performance_weights
    best, evaluated, missing = None, 0, set()
    for circuits in itertools.product((high, low), repeat=len(IDS)):
        mixes = {n: mix_name(mix_of([r for r, x in zip(IDS, circuits) if x == n], kinds)) for n in (high, low)}
        rates = [c.get(n, {}).get(mixes[n], 0.0 if mixes[n] == "none" else None) for n in (high, low)]
        if rates[0] is None or rates[1] is None:
            missing.add(f"{mixes[high]} | {mixes[low]}")
            continue
        evaluated += 1
        predicted = weights[0] * rates[0] + weights[1] * rates[1]
        if best is None or predicted > best["performance"]:
            best = {"circuits": list(circuits), "high_mix": mixes[high], "low_mix": mixes[low],
                    "performance": predicted}
    out = best or {"circuits": None, "high_mix": None, "low_mix": None, "performance": None}
    return {**out, "evaluated": evaluated, "missing": sorted(missing)}


# ---------------------------------------------------------------- per trial
def on_high_by_kind(result: dict, kinds: dict[str, str]) -> dict[str, float]:
    """Mean number of robots of each kind whose last target was on the high-value circuit, over the stable
    period."""
    whole, spec, high = result["whole"], result["spec"], int(result["high_circuit"])
    ids = list(spec["robot_ids"])
    last = {r: result["dedicated"][r]["last_circuit"] for r in ids}
    segments = circuit_segments(whole["moves"], ids, last, whole["duration_s"])
    start, end = float(spec["stable_start"]), float(whole["duration_s"])
    out = dict.fromkeys(kind_names(kinds), 0.0)
    for r in ids:
        out[kinds[r]] += share_on(segments[r], high, start, end)
    return out


def mean_high(result: dict) -> float:
    """The mean h of the h:l state over the stable period's assigned time."""
    percent = result["stable"].get("state_percent", {})
    return sum(int(state.split(":")[0]) * share for state, share in percent.items()) / 100.0


def chain(result: dict, kinds: dict[str, str]) -> dict:
    """A breakdown trial's vacancy chain from the learners' dedications (argmax of Q[not carrying]) at start and end."""
    high = int(result["high_circuit"])
    ids = list(result["spec"]["robot_ids"])
    start = {r: result["dedicated"][r]["greedy_circuit_at_start"] for r in ids}
    end = {r: result["dedicated"][r]["greedy_circuit"] for r in ids}
    up = [r for r in ids if start[r] not in (None, high) and end[r] == high]
    return {"high_start": sum(1 for r in ids if start[r] == high), "high_end": sum(1 for r in ids if end[r] == high),
            "up": up, "up_kinds": [kinds[r] for r in up]}


# ---------------------------------------------------------------- the section
SECTION_FILE = "section.md"


def _results(out: Path, phase: str, group: str) -> list[dict]:
    found = (load_result(p) for p in sorted((out / NAME / phase / group).glob("trial-*")))
    return [r for r in found if r is not None]


def _test(test: dict, alpha: float) -> str:
    if test.get("p") is None:
        return f"{test['test']}: {test.get('note', 'n/a')}"
    t = test.get("statistic")
    verdict = "significant" if test["p"] < alpha else "not significant"
    return f"{test['test']}, {'t' if 'odds' not in test else 'odds ratio'} = {report._f(t, 2)}, " \
           f"p = {report._p(test['p'])}: {verdict} at alpha = {alpha:g}"


def fisher(a: list[bool], b: list[bool]) -> dict:
    if not a or not b:
        return {"test": "Fisher's exact test", "statistic": None, "p": None, "note": "needs trials in both"}
    table = [[sum(a), len(a) - sum(a)], [sum(b), len(b) - sum(b)]]
    r = st.fisher_exact(table)
    return {"test": "Fisher's exact test", "statistic": stats._finite(r.statistic), "p": stats._finite(r.pvalue),
            "odds": True, "table": table}


def aggregate(out: Path, alpha: float) -> dict | None:
    """Every number and test of the section, from the trials present; None before the initial phase."""
    found = initial_phase_meta(out, NAME)
    if found is None:
        return None
    meta, scenario = found
    kinds = kinds_of(scenario)
    names = kind_names(kinds)
    c = calibration(out, scenario)
    agg: dict = {"scenario": meta["scenario"], "kinds": kinds, "time_scale": meta.get("time_scale"),
                 "command": meta.get("command"), "seed": meta.get("seed"), "calibration": c,
                 "best_static": best_assignment(c, kinds, scenario), "alpha": alpha,
                 "bodies": {k.name: {"max_speed": k.max_speed, "max_turn_rate": k.max_turn_rate,
                                     "length": k.length, "width": k.width} for k in scenario.robot_kinds}}
    groups = {g: _results(out, "initial", g) for g in ("vc", "random", "static")}
    agg["initial"] = initial = {"performance": {g: stats.describe([stats.performance(r) for r in rs])
                                                for g, rs in groups.items()},
                                "on_high": {g: {k: stats.describe([on_high_by_kind(r, kinds)[k] for r in rs])
                                                for k in names} for g, rs in groups.items()}}
    perf = {g: [stats.performance(r) for r in rs] for g, rs in groups.items()}
    first, second = names[0], names[1]
    initial["tests"] = {
        "kind_on_high_vc": stats.paired([on_high_by_kind(r, kinds)[first] for r in groups["vc"]],
                                        [on_high_by_kind(r, kinds)[second] for r in groups["vc"]]),
        "kind_on_high_random": stats.paired([on_high_by_kind(r, kinds)[first] for r in groups["random"]],
                                            [on_high_by_kind(r, kinds)[second] for r in groups["random"]]),
        "vc_vs_random": stats.welch(perf["vc"], perf["random"]),
        "vc_vs_static": stats.welch(perf["vc"], perf["static"])}
    initial["dedicated_high_end"] = {k: stats.describe(
        [sum(1 for r, d in res["dedicated"].items() if kinds[r] == k and d["greedy_circuit"] == res["high_circuit"])
         for res in groups["vc"]]) for k in names}
    agg["breakdowns"] = {k: breakdown(out, k, kinds) for k in names if (out / NAME / f"{k}-down").is_dir()}
    if len(agg["breakdowns"]) >= 2:
        (ka, a), (kb, b) = list(agg["breakdowns"].items())[:2]
        agg["breakdown_tests"] = {"kinds": [ka, kb],
                                  "performance": stats.welch(a["vc_perf"], b["vc_perf"]),
                                  "mean_high": stats.welch(a["vc_mean_high"], b["vc_mean_high"]),
                                  "filled": fisher(a["filled"], b["filled"])}
    return agg


def breakdown(out: Path, kind: str, kinds: dict[str, str]) -> dict:
    phase = f"{kind}-down"
    vc, random = _results(out, phase, "vc"), _results(out, phase, "random")
    meta_path = out / NAME / phase / "experiment.json"
    removals = json.loads(meta_path.read_text()).get("removals", {}) if meta_path.is_file() else {}
    chains = [chain(r, kinds) for r in vc]
    vacancy = [not removals.get(str(r["spec"]["trial"]), {}).get("why", "").startswith("no vacancy") for r in vc]
    return {"vc_perf": [stats.performance(r) for r in vc], "random_perf": [stats.performance(r) for r in random],
            "vc_mean_high": [mean_high(r) for r in vc], "random_mean_high": [mean_high(r) for r in random],
            "vacancy": vacancy, "filled": [ch["high_end"] > ch["high_start"] for ch in chains],
            "up_kinds": [k for ch in chains for k in ch["up_kinds"]], "chains": chains, "removals": removals,
            "vc_vs_random": stats.welch([stats.performance(r) for r in vc], [stats.performance(r) for r in random])}


def build_section(out: Path, alpha: float = stats.ALPHA) -> Path | None:
    """Write OUT/heterogeneous/aggregate.json, calibration.json, the figure and section.md from the trials there."""
    agg = aggregate(out, alpha)
    if agg is None:
        return None
    return write_section(out, NAME, agg, {"completion_per_mix_per_min": agg["calibration"],
                                          "best_static": agg["best_static"]},
                         lambda path: figure(path, agg), section_lines(agg))


def write_section(out: Path, name: str, agg: dict, calibration: dict, draw, lines: list[str]) -> Path:
    """OUT/<name>/aggregate.json, calibration.json and section.md, and the figure OUT/figures/<name>.png."""
    root = out / name
    (root / "aggregate.json").write_text(json.dumps(agg, indent=1, default=str))
    (root / "calibration.json").write_text(json.dumps(calibration, indent=1))
    (out / "figures").mkdir(exist_ok=True)
    draw(out / "figures" / f"{name}.png")
    path = root / SECTION_FILE
    path.write_text("\n".join(lines) + "\n")
    return path


def figure(path: Path, agg: dict) -> None:
    plt = report._plt()
    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 3.8))
    names = kind_names(agg["kinds"])
    groups = [g for g in ("vc", "random", "static") if agg["initial"]["performance"][g]["n"]]
    for i, k in enumerate(names):
        d = [agg["initial"]["on_high"][g][k] for g in groups]
        left.bar(np.arange(len(groups)) + i * 0.8 / len(names), [x["mean"] or 0 for x in d], 0.8 / len(names),
                 yerr=[x["sd"] or 0 for x in d], label=k, capsize=3)
    left.set_xticks(np.arange(len(groups)) + 0.4 - 0.4 / len(names), [report.GROUP_NAMES[g] for g in groups])
    left.set_ylabel("robots on the high-value circuit")
    left.set_title("initial: which kind serves the high-value circuit")
    left.legend()
    rows = [("initial", g, agg["initial"]["performance"][g]) for g in groups]
    rows += [(f"{k} down", g, stats.describe(b[f"{g}_perf"])) for k, b in agg["breakdowns"].items()
             for g in ("vc", "random")]
    right.bar(range(len(rows)), [r[2]["mean"] or 0 for r in rows], yerr=[r[2]["sd"] or 0 for r in rows],
              color=[report.COLORS[r[1]] for r in rows], capsize=3)
    right.set_xticks(range(len(rows)), [f"{p}\n{g}" for p, g, _ in rows], fontsize=7)
    right.set_ylabel("weighted deliveries / min (stable period)")
    right.set_title("performance")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def section_lines(agg: dict) -> list[str]:
    f, ms, alpha = report._f, report._ms, agg["alpha"]
    names = kind_names(agg["kinds"])
    ini, best = agg["initial"], agg["best_static"]
    L = ["## Beyond the paper: a heterogeneous group", "",
         f"Scenario `{Path(agg['scenario']).name}`: " + "; ".join(
             f"{k} {', '.join(r for r, x in agg['kinds'].items() if x == k)}"
             + (f" (max {b['max_speed']:g} m/s, {np.degrees(b['max_turn_rate']):.0f} deg/s, "
                f"{b['length']:g} x {b['width']:g} m)" if (b := agg["bodies"].get(k)) else "")
             for k in names) + ". The robots are not told their kind: the world caps each body at its kind's "
         f"limits and each learns as in the paper. Time scale {agg['time_scale']:g}, seed {agg['seed']}, "
         f"command `{agg['command']}`.", ""]
    if agg["time_scale"] != 1.0:
        L += [f"> **Time scale {agg['time_scale']:g}**: the trials are far shorter than the paper's; the answers "
              "below say little until the experiment is run at scale 1.", ""]
    L += ["### Which kind ends up on the high-value circuit?", "",
          "| group | " + " | ".join(f"{k} robots on high" for k in names) + " | performance (stable) |",
          "|---|" + "---|" * (len(names) + 1)]
    for g, perf in ini["performance"].items():
        if perf["n"]:
            L.append(f"| {report.GROUP_NAMES[g]} | " + " | ".join(ms(ini["on_high"][g][k], 2) for k in names)
                     + f" | {ms(perf, 2)} |")
    L += ["", "Robots on high: the mean number of robots of the kind whose last target was on the high-value "
          "circuit, over the stable period. Learners dedicated to the high-value circuit at the end (argmax of "
          "Q[not carrying]): " + ", ".join(f"{k} {ms(ini['dedicated_high_end'][k], 2)}" for k in names) + ".", "",
          f"- {names[0]} against {names[1]} on the high-value circuit, learning group: "
          f"{_test(ini['tests']['kind_on_high_vc'], alpha)}.",
          f"- the same in the random group (no kind can prefer a circuit there): "
          f"{_test(ini['tests']['kind_on_high_random'], alpha)}.", "",
          "### Performance against random and the best static heterogeneous allocation", ""]
    if best["circuits"]:
        L += [f"Best static allocation, exhaustive over which robot serves which circuit ({best['evaluated']} of "
              f"{2 ** len(IDS)} assignments have calibrated rates): high-value circuit **{best['high_mix']}**, "
              f"low-value **{best['low_mix']}** (circuits {best['circuits']}), predicted "
              f"{f(best['performance'], 2)} /min; the static group runs it."]
    L += ["", f"- learning against random: {_test(ini['tests']['vc_vs_random'], alpha)}.",
          f"- learning against the best static: {_test(ini['tests']['vc_vs_static'], alpha)}.", "",
          "Calibration c(n, mix), deliveries per simulated minute with that mix of kinds on circuit n:", "",
          "| circuit | " + " | ".join(sorted({m for row in agg["calibration"].values() for m in row})) + " |"]
    mixes = sorted({m for row in agg["calibration"].values() for m in row})
    L += ["|---|" + "---|" * len(mixes)]
    L += [f"| {n} | " + " | ".join(f(agg["calibration"][n].get(m), 2) for m in mixes) + " |"
          for n in sorted(agg["calibration"])]
    L += ["", "### The vacancy chain when a robot of each kind breaks down", "",
          "Each breakdown trial starts from an initial learning trial's Q-tables with one robot of the kind removed: "
          "one dedicated to the high-value circuit (a vacancy), else the one of its kind leaning most that way.", "",
          "| removed | trials with a vacancy | vacancy filled (learning) | kinds that moved up | mean h, learning "
          "| mean h, random | performance, learning | performance, random | learning against random |",
          "|---|---|---|---|---|---|---|---|---|"]
    for k, b in agg["breakdowns"].items():
        up = {u: b["up_kinds"].count(u) for u in names if u in b["up_kinds"]}
        L.append(f"| a {k} robot | {sum(b['vacancy'])} of {len(b['vacancy'])} | {sum(b['filled'])} of "
                 f"{len(b['filled'])} | {', '.join(f'{u} {n}' for u, n in up.items()) or '–'} | "
                 f"{ms(stats.describe(b['vc_mean_high']), 2)} | {ms(stats.describe(b['random_mean_high']), 2)} | "
                 f"{ms(stats.describe(b['vc_perf']), 2)} | {ms(stats.describe(b['random_perf']), 2)} | "
                 f"{_test(b['vc_vs_random'], alpha)} |")
    if agg.get("breakdown_tests"):
        bt = agg["breakdown_tests"]
        ka, kb = bt["kinds"]
        L += ["", f"A {ka} robot's breakdown against a {kb} robot's, learning groups:",
              f"- performance in the stable period: {_test(bt['performance'], alpha)}.",
              f"- mean h (robots on the high-value circuit): {_test(bt['mean_high'], alpha)}.",
              f"- vacancy filled (more learners dedicated to the high-value circuit at the end than at the start): "
              f"{_test(bt['filled'], alpha)}."]
    L += ["", f"![heterogeneous group](figures/{NAME}.png)", ""]
    return L
