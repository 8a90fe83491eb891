"""`vchain experiment three-circuits`: nine robots over three circuits (issue 16) against random and the best static
allocation, then a high-value robot's breakdown and the vacancy chain it sets off up the value order.

Phases, in order, each into OUT/three-circuits/<phase>/<group>/trial-NNN (the layout of every experiment):

    calibrate  static trials of `vchain calibrate`'s allocations of nine robots over the circuits: c(n, m), Eqs. 3, 4
    initial    nine robots: learning (vc), random, and static at the best static allocation over every composition
    high-down  from each initial learning trial's Q-tables, a robot dedicated to the high-value circuit removed (as
               6.2 removes one): learning and random. Does the middle circuit fill the vacancy, and the low one the
               middle's (a chain of length 2)?

OUT/three-circuits/section.md (the report's section), aggregate.json, calibration.json and the figure are rebuilt
after each phase; report.md includes the section.
"""
from __future__ import annotations

import json
import math
from collections import Counter
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from tools.analysis.chains import Move, vacancy_chain_moves
from tools.analysis.states import NS_PER_S, composition_state, state_order, value_order, value_rank
from tools.errors import InputError
from tools.experiments import calibrate, report, stats
from tools.experiments.allocation import best_static_over, circuit_segments
from tools.experiments.experiments import (ExperimentOptions, Phase, _say_failures, _spec, checked_scenario, durations,
                                           initial_phase_meta, run_phases)
from tools.experiments.heterogeneous import _test, fisher, write_section
from tools.experiments.trials import load_events, load_result
from world import protocol as wire
from world.protocol.scenario import scenario_path

if TYPE_CHECKING:
    from tools.experiments.engine import Engine

NAME = "three-circuits"
ROBOTS = 9                                   # three a circuit when split evenly
IDS = tuple(f"r{i}" for i in range(ROBOTS))
GROUPS = ("vc", "random", "static")
BREAKDOWN = "high-down"
SHOWN_STATES = 10                            # of the 55 states of nine robots over three circuits, the most visited
# How long a robot must keep the circuit it moved to for the move to be a link of a chain, simulated s at the
# paper's scale: twice the 6.2 timeline's lasting-move window. In a probe (eight random robots, 3 h, seed 11) 14
# moves were kept for 30 min, enough for a whole chain by chance; 2 were kept for an hour, and made none.
KEEP_S = 3600.0


# ---------------------------------------------------------------- the world
def the_scenario(options: ExperimentOptions):
    """The scenario of the trials, checked to have three circuits or more and start poses for nine robots."""
    scenario = checked_scenario(options, IDS)
    if len(scenario.referee.circuit_values) < 3:
        raise InputError(f"--scenario {options.scenario}: the {NAME} experiment needs three circuits or more, it "
                         f"has {len(scenario.referee.circuit_values)}")
    if len(scenario.start_poses) < ROBOTS:
        raise InputError(f"--scenario {options.scenario}: the {NAME} experiment needs start poses for {ROBOTS} "
                         f"robots, it has {len(scenario.start_poses)}")
    return scenario


def allocation_circuits(best: dict) -> tuple[int, ...]:
    """Each robot's circuit, in robot order, for a best_static_over result: the most valuable circuit's first."""
    counts = [int(m) for m in best["best"].split(":")]
    return tuple(n for n, m in zip(best["order"], counts, strict=True) for _ in range(m))


# ---------------------------------------------------------------- the phases
def calibration_specs(phase: Phase, options: ExperimentOptions) -> tuple[list, dict]:
    """`vchain calibrate`'s allocations of nine robots over the scenario's circuits, options.trials each."""
    circuits = len(the_scenario(options).referee.circuit_values)
    d = durations(phase, options.time_scale)
    specs = []
    for counts in calibrate.allocations(ROBOTS, circuits):
        group = f"static-{calibrate.allocation_name(counts, '-')}"
        specs += [_spec(phase, group, i, options, IDS, d, controller="static",
                        circuits=calibrate.robot_circuits(counts)) for i in range(options.trials)]
    return specs, {"removals": {}}


def initial_specs(phase: Phase, options: ExperimentOptions) -> tuple[list, dict]:
    scenario = the_scenario(options)
    best = best_static_over(completion(calibration(options.out, scenario)), ROBOTS, scenario.referee.circuit_values)
    if best["best"] is None:
        raise InputError(f"{NAME}: no calibration under {options.out / NAME / 'calibrate'} covers a whole "
                         f"allocation; run `vchain experiment {NAME}` (its calibrate phase comes first)")
    d = durations(phase, options.time_scale)
    specs = [_spec(phase, group, i, options, IDS, d, circuits=allocation_circuits(best) if group == "static" else None)
             for i in range(options.trials) for group in phase.groups]
    return specs, {"removals": {}, "best_static": best["best"]}


def phases(options: ExperimentOptions) -> list[Phase]:
    initial = Phase(f"{NAME}/initial", "K.1", ROBOTS, 5.0, 1.25, GROUPS, build=initial_specs,
                    title="Initial task distribution over three circuits")
    # the breakdown is built as 6.2's (experiments.build_specs): from the source's Q-tables, less a high robot
    return [Phase(f"{NAME}/calibrate", "K.0", ROBOTS, 2.0, 0.25, ("static",), build=calibration_specs,
                  title="Calibration: c(n, m) on each of the circuits"), initial,
            Phase(f"{NAME}/{BREAKDOWN}", "K.2", ROBOTS - 1, 7.5, 2.5, ("vc", "random"), source=initial.name,
                  remove="high", title="Breakdown of a high-value robot: a chain through the middle circuit?")]


def run_three_circuits(options: ExperimentOptions, engine: Engine) -> int:
    """Every phase in order (each from the one before, in OUT), the section and report after each; 1 when a
    trial failed (later phases are then not run)."""
    if options.transport != "inproc":   # `vchain run --allocation` splits a static group over two circuits only
        raise InputError(f"{NAME}: static allocations over three circuits run in-process only; use --transport "
                         f"inproc")
    scenario = options.scenario if options.scenario is not None else scenario_path(NAME).resolve()
    options = replace(options, scenario=scenario, source=None)
    the_scenario(options)   # a scenario of two circuits fails here, before any trial
    options.out.mkdir(parents=True, exist_ok=True)
    failed = run_phases(phases(options), options, engine, after=lambda: build_section(options.out, options.alpha))
    _say_failures(failed, later=True)
    print(f"report: {options.out / 'report.md'} (section: {options.out / NAME / SECTION_FILE})")
    return 1 if failed else 0


# ---------------------------------------------------------------- calibration
def calibration(out: Path, scenario) -> dict:
    """c(n, m), i(n, m) and s(n, m) from the calibrate phase's trials, as `vchain calibrate` measures them."""
    found = (load_result(p) for p in sorted((out / NAME / "calibrate").glob("*/trial-*")))
    return calibrate.measure([r for r in found if r is not None], tuple(scenario.referee.circuit_values),
                             scenario.learning.punishment)


def completion(measured: dict) -> dict[int, dict[int, float]]:
    """{circuit: {robots: deliveries per minute}} of the cells measured, for best_static_over."""
    return {n: {m: cell["c"] for m, cell in row.items() if cell["c"] is not None}
            for n, row in measured["table"].items()}


# ---------------------------------------------------------------- the vacancy chain
def vacancy_chain(events: list, keep_s: float) -> dict:
    """The chain of moves up the value order after a vacancy on the high-value circuit: a move onto it from a less
    valuable circuit, then onto the circuit that move left from a less valuable one still, and so on. Over three
    circuits, middle fills high and then low fills middle is a chain of length 2; low fills high, length 1.

    Moves are vacancy_chain_moves' (MIN_STAY targets in a row on the new circuit). A link is the first kept move,
    after the link before it, onto the circuit that link left from a less valuable one (not from alternating
    circuits: MIXED); a move is kept when the robot makes no other for keep_s after it, within the events.
    """
    values = next((tuple(e.values) for e in events if isinstance(e, wire.ValuesEvent)), ())
    order = value_order(values, len(values))
    rank = {c: k for k, c in enumerate(order)}
    kept = kept_moves(vacancy_chain_moves(events).every_move(), keep_s, events[-1].stamp_ns / NS_PER_S if events
                      else 0.0)
    links: list[Move] = []
    vacancy = order[0] if order else None
    while vacancy is not None:   # each link's origin is less valuable than the last: it ends
        since = links[-1].t if links else -math.inf
        link = next((m for m in kept if m.to == vacancy and m.t > since and rank.get(m.origin, -1) > rank[vacancy]),
                    None)
        if link is None:
            break
        links.append(link)
        vacancy = link.origin
    return {"length": len(links), "from": value_rank(links[0].origin, values) if links else None,
            "links": [{**m.to_json(), "from_rank": value_rank(m.origin, values), "to_rank": value_rank(m.to, values)}
                      for m in links]}


def keep_window(scale: float) -> float:
    """KEEP_S at a time scale, at least two minutes (a few legs)."""
    return max(120.0, KEEP_S * scale)


def kept_moves(moves: list[Move], keep_s: float, end_s: float) -> list[Move]:
    """The moves (in time order) after which the robot made no other move for keep_s, with keep_s left to see it."""
    kept, following = [], {}
    for m in reversed(moves):
        if m.t + keep_s <= min(following.get(m.robot, math.inf), end_s):
            kept.append(m)
        following[m.robot] = m.t
    return kept[::-1]


def dedication(result: dict, when: str) -> str | None:
    """The learners' h:m:l by their dedication (argmax of Q[not carrying]) at the trial's "start" or "end"."""
    key = "greedy_circuit_at_start" if when == "start" else "greedy_circuit"
    order = value_order(result["values"], len(result["values"]))
    return composition_state([d[key] for d in result["dedicated"].values()], order)


# ---------------------------------------------------------------- per trial
def share(result: dict, state: str) -> float:
    return float(result["stable"].get("state_percent", {}).get(state, 0.0))


def mean_counts(result: dict) -> list[float | None]:
    """The mean robots on each circuit, from the most valuable down, over the stable period's assigned time."""
    percent = result["stable"].get("state_percent", {})
    circuits = len(result["values"])
    if not percent:   # no time with every robot at a target yet: no counts, rather than zeros
        return [None] * circuits
    return [sum(int(state.split(":")[k]) * p for state, p in percent.items()) / 100.0 for k in range(circuits)]


def counts_over_time(result: dict, grid: np.ndarray) -> np.ndarray:
    """Robots on each circuit (of their last target), from the most valuable down, at each time of grid (s)."""
    whole, ids = result["whole"], list(result["spec"]["robot_ids"])
    last = {r: result["dedicated"][r]["last_circuit"] for r in ids}
    segments = circuit_segments(whole["moves"], ids, last, whole["duration_s"])
    order = value_order(result["values"], len(result["values"]))
    return np.array([[sum(1 for segs in segments.values() for t0, t1, c in segs if c == n and t0 <= t < t1)
                      for t in grid] for n in order], dtype=float)


# ---------------------------------------------------------------- the aggregate
SECTION_FILE = "section.md"


def _results(out: Path, phase: str, group: str) -> list[dict]:
    found = (load_result(p) for p in sorted((out / NAME / phase / group).glob("trial-*")))
    return [r for r in found if r is not None]


def aggregate(out: Path, alpha: float) -> dict | None:
    """Every number and test of the section, from the trials present; None before the initial phase."""
    found = initial_phase_meta(out, NAME)
    if found is None:
        return None
    meta, scenario = found
    values = tuple(scenario.referee.circuit_values)
    measured = calibration(out, scenario)
    c = completion(measured)
    agg: dict = {"scenario": meta["scenario"], "values": list(values), "order": value_order(values, len(values)),
                 "time_scale": meta.get("time_scale"), "command": meta.get("command"), "seed": meta.get("seed"),
                 "keep_s": keep_window(meta.get("time_scale", 1.0)),
                 "alpha": alpha, "calibration": measured, "verdicts": [v["line"] for v in
                                                                       calibrate.verdicts(measured, ROBOTS)],
                 "best_static": best_static_over(c, ROBOTS, values),
                 "best_static_after": best_static_over(c, ROBOTS - 1, values)}
    agg["initial"] = initial(out, agg)
    if (out / NAME / BREAKDOWN).is_dir():
        agg["breakdown"] = breakdown(out, agg)
    return agg


def initial(out: Path, agg: dict) -> dict:
    """Time per h:m:l state against random and T, and performance against random and the best static allocation."""
    groups = {g: _results(out, "initial", g) for g in GROUPS}
    circuits = len(agg["values"])
    names = state_order(ROBOTS, circuits)
    t = stats.multinomial_t(ROBOTS, circuits)
    states = {g: {s: stats.describe([share(r, s) for r in rs]) for s in names} for g, rs in groups.items()}
    mode = max(names, key=lambda s: (states["vc"][s]["mean"] or 0.0, -names.index(s)))
    best = agg["best_static"]["best"] or mode   # none only if the calibration's trials went after the initial ran
    perf = {g: [stats.performance(r) for r in rs] for g, rs in groups.items()}
    a, r = groups["vc"], groups["random"]
    tests = {"best_state_vs_random": stats.welch([share(x, best) for x in a], [share(x, best) for x in r]),
             "best_state_vs_t": stats.one_sample([share(x, best) for x in a], t[best]),
             "mode_vs_random": stats.welch([share(x, mode) for x in a], [share(x, mode) for x in r]),
             "mode_vs_t": stats.one_sample([share(x, mode) for x in a], t[mode]),
             "random_mode_vs_t": stats.one_sample([share(x, mode) for x in r], t[mode]),
             "vc_vs_random": stats.welch(perf["vc"], perf["random"]),
             "vc_vs_static": stats.welch(perf["vc"], perf["static"]),
             "vc_vs_predicted": against(perf["vc"], agg["best_static"]["performance"])}
    trial_modes = Counter(max(names, key=lambda s, x=x: share(x, s)) for x in a if x["stable"].get("state_percent"))
    return {"states": states, "t": t, "mode": mode, "trial_modes": dict(trial_modes.most_common()),
            "counts": {g: describe_columns([mean_counts(x) for x in rs]) for g, rs in groups.items()},
            "performance": {g: stats.describe(v) for g, v in perf.items()}, "tests": tests,
            "dedicated_end": dict(Counter(dedication(x, "end") for x in a).most_common())}


def breakdown(out: Path, agg: dict) -> dict:
    """Per group: each trial's vacancy chain (from its events), time on each circuit, performance; the learners'
    change of robots on each circuit from their initial trial; and the tests."""
    removed = removals(out)
    rows = {g: [breakdown_row(out, g, r, agg["keep_s"], removed) for r in _results(out, BREAKDOWN, g)]
            for g in ("vc", "random")}
    full = len(agg["values"]) - 1
    perf = {g: [x["performance"] for x in rs] for g, rs in rows.items()}
    filled = {g: [x["chain"]["length"] > 0 for x in rs] for g, rs in rows.items()}
    chained = {g: [x["chain"]["length"] == full for x in rs] for g, rs in rows.items()}
    before = {r["spec"]["trial"]: mean_counts(r) for r in _results(out, "initial", "vc")}
    changes = [[a - b for a, b in zip(x["counts"], before[x["trial"]], strict=True)] for x in rows["vc"]
               if x["trial"] in before and None not in x["counts"] + before[x["trial"]]]
    by_circuit = [list(column) for column in zip(*changes)] or [[] for _ in agg["values"]]
    predicted = agg["best_static_after"]["performance"]   # from the nine-robot calibration's c(n, m)
    return {"rows": rows, "full_length": full, "performance": {g: stats.describe(v) for g, v in perf.items()},
            "counts": {g: describe_columns([x["counts"] for x in rs]) for g, rs in rows.items()},
            "changes": describe_columns(changes) or [stats.describe([]) for _ in agg["values"]],
            "tests": {"high_vs_open": stats.one_sample(by_circuit[0], -1.0),
                      "change": [stats.one_sample(d, 0.0) for d in by_circuit],
                      "filled": fisher(filled["vc"], filled["random"]),
                      "chain": fisher(chained["vc"], chained["random"]),
                      "vc_vs_random": stats.welch(perf["vc"], perf["random"]),
                      "vc_vs_predicted": against(perf["vc"], predicted)}}


def removals(out: Path) -> dict:
    """The breakdown phase's removals by trial ("robot", "why"), as its experiment.json notes them."""
    meta_path = out / NAME / BREAKDOWN / "experiment.json"
    return json.loads(meta_path.read_text()).get("removals", {}) if meta_path.is_file() else {}


def breakdown_row(out: Path, group: str, result: dict, keep_s: float, removed: dict) -> dict:
    trial = result["spec"]["trial"]
    events = load_events(out / NAME / BREAKDOWN / group / f"trial-{trial:03d}")
    return {"trial": trial, "removed": result["spec"].get("removed"),
            "vacancy": not removed.get(str(trial), {}).get("why", "").startswith("no robot"),
            "chain": vacancy_chain(events, keep_s), "counts": mean_counts(result),
            "performance": stats.performance(result),
            "dedicated": [dedication(result, "start"), dedication(result, "end")] if group == "vc" else None}


def describe_columns(rows: list[list]) -> list[dict]:
    """stats.describe of each column of rows (one row a trial); none without rows."""
    return [stats.describe(column) for column in zip(*rows)]


def against(sample: list, predicted: float | None) -> dict:
    """The one-sample t-test of sample against a predicted value, or a note that there is none."""
    if predicted is None:
        return {"test": "one-sample t-test", "statistic": None, "p": None, "note": "no prediction (calibration)"}
    return stats.one_sample(sample, predicted)


def build_section(out: Path, alpha: float = stats.ALPHA) -> Path | None:
    """Write OUT/three-circuits/aggregate.json, calibration.json, the figure and section.md from the trials there."""
    agg = aggregate(out, alpha)
    if agg is None:
        return None
    calibrated = {"completion_per_min": {str(n): {str(m): v for m, v in row.items()}
                                         for n, row in completion(agg["calibration"]).items()},
                  "best_static": agg["best_static"]["best"], "verdicts": agg["verdicts"]}
    return write_section(out, NAME, agg, calibrated, lambda path: figure(path, out, agg), section_lines(agg))


# ---------------------------------------------------------------- the figure
RANK_COLORS = ("#1f5fa8", "#7a4fa0", "#d08a1e")   # high, middle, low


def shown_states(ini: dict, extra: tuple[str | None, ...] = ()) -> list[str]:
    """The states the learners or random spent most time in, most first, with any of `extra` not among them."""
    def most(s: str) -> float:
        return max(ini["states"][g][s]["mean"] or 0.0 for g in ("vc", "random"))
    shown = sorted(ini["t"], key=lambda s: -most(s))[:SHOWN_STATES]
    return shown + [s for s in extra if s is not None and s not in shown]


def figure(path: Path, out: Path, agg: dict) -> None:
    plt = report._plt()
    fig, (left, middle, right) = plt.subplots(1, 3, figsize=(15, 3.8))
    ini = agg["initial"]
    states = shown_states(ini, (agg["best_static"]["best"],))
    x = np.arange(len(states))
    for k, g in enumerate(("vc", "random")):
        left.bar(x + k * 0.28, [ini["states"][g][s]["mean"] or 0 for s in states], 0.28,
                 yerr=[ini["states"][g][s]["sd"] or 0 for s in states], color=report.COLORS[g], capsize=2,
                 label=report.GROUP_NAMES[g])
    left.bar(x + 0.56, [ini["t"][s] for s in states], 0.28, color="#999999", label="T (multinomial)")
    left.set_xticks(x + 0.28, states, rotation=60, fontsize=7)
    left.set_ylabel("% of the stable period")
    left.set_title("initial: time in each h:m:l state")
    left.legend(fontsize=7)
    rows = [("initial", g, ini["performance"][g]) for g in GROUPS if ini["performance"][g]["n"]]
    rows += [("breakdown", g, d) for g, d in agg.get("breakdown", {}).get("performance", {}).items() if d["n"]]
    middle.bar(range(len(rows)), [r[2]["mean"] or 0 for r in rows], yerr=[r[2]["sd"] or 0 for r in rows],
               color=[report.COLORS[r[1]] for r in rows], capsize=3)
    for name, style in (("best_static", "-"), ("best_static_after", ":")):
        if agg[name]["performance"] is not None:
            middle.axhline(agg[name]["performance"], color=report.COLORS["static"], ls=style, lw=1,
                           label=f"best static {agg[name]['best']}, predicted")
    middle.set_xticks(range(len(rows)), [f"{p}\n{g}" for p, g, _ in rows], fontsize=7)
    middle.set_ylabel("weighted deliveries / min (stable period)")
    middle.set_title("performance")
    middle.legend(fontsize=7)
    timeline_panel(right, out, agg)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def timeline_panel(ax, out: Path, agg: dict) -> None:
    """Mean robots on each circuit over the breakdown trials, learning solid, random dashed."""
    ax.set_title("after the breakdown: robots on each circuit")
    ax.set_xlabel("simulated h")
    for group, style in (("vc", "-"), ("random", "--")):
        results = _results(out, BREAKDOWN, group)
        if not results:
            continue
        end = min(r["whole"]["duration_s"] for r in results)
        grid = np.linspace(0.0, end, 120, endpoint=False)
        mean = np.mean([counts_over_time(r, grid) for r in results], axis=0)
        for k, row in enumerate(mean):
            color = RANK_COLORS[0 if k == 0 else 2 if k == len(mean) - 1 else 1]
            ax.plot(grid / 3600.0, row, style, color=color, lw=1.2,
                    label=f"{report.GROUP_NAMES[group]}, {value_rank(agg['order'][k], agg['values'])}")
    if ax.lines:
        ax.legend(fontsize=6)


# ---------------------------------------------------------------- the section
def section_lines(agg: dict) -> list[str]:
    values, order = agg["values"], agg["order"]
    ranks = [value_rank(n, values) for n in order]
    L = ["## Beyond the paper: three circuits", "",
         f"Scenario `{Path(agg['scenario']).name}`: circuits " + ", ".join(
             f"{n} ({r}, {values[n - 1]:g})" for n, r in zip(order, ranks, strict=True))
         + f"; {ROBOTS} robots, each learning as in the paper with one source and one sink action per circuit. "
         f"A state h:m:l counts the robots whose last target was on each circuit, from the most valuable down. "
         f"Time scale {agg['time_scale']:g}, seed {agg['seed']}, command `{agg['command']}`.", ""]
    if agg["time_scale"] != 1.0:
        L += [f"> **Time scale {agg['time_scale']:g}**: the trials are far shorter than the paper's; the answers "
              "below say little until the experiment is run at scale 1.", ""]
    L += composition_lines(agg) + performance_lines(agg) + calibration_lines(agg)
    if "breakdown" in agg:
        L += breakdown_lines(agg)
    L += ["", f"![three circuits](figures/{NAME}.png)", ""]
    return L


def composition_lines(agg: dict) -> list[str]:
    ms, alpha, ini = report._ms, agg["alpha"], agg["initial"]
    best, mode, tests = agg["best_static"]["best"], ini["mode"], ini["tests"]
    ranks = [value_rank(n, agg["values"]) for n in agg["order"]]
    states = shown_states(ini, (best, mode))
    L = ["### Which composition do the learners spend most time in?", "",
         "| state (h:m:l) | learning (A) | random (R) | T (multinomial) |", "|---|---|---|---|"]
    L += [f"| {s}{' (best static)' if s == best else ''} | {ms(ini['states']['vc'][s])} | "
          f"{ms(ini['states']['random'][s])} | {report._f(ini['t'][s])} |" for s in states]
    L += ["", f"Percent of the stable period's assigned time, in the {SHOWN_STATES} states that learning or random "
          f"visited most of the {len(ini['t'])}, and the best static allocation's. T: the share of the "
          f"{len(ranks)}^{ROBOTS} equally likely assignments of robots to circuits that give the state.", "",
          "| group | " + " | ".join(f"robots on {r}" for r in ranks) + " |", "|---|" + "---|" * len(ranks)]
    L += [f"| {report.GROUP_NAMES[g]} | " + " | ".join(ms(d, 2) for d in counts) + " |"
          for g, counts in ini["counts"].items() if counts]
    modes = ", ".join(f"{s} in {n}" for s, n in ini["trial_modes"].items()) or "–"
    ends = ", ".join(f"{s} in {n}" for s, n in ini["dedicated_end"].items()) or "–"
    return L + ["", f"The learners' most visited state is **{mode}** (each learning trial's own: {modes}); the best "
                f"static allocation is **{best}**. Learners' dedications at the end (argmax of Q[not carrying]) as "
                f"h:m:l: {ends}.", "",
                f"- learning against random, time in the best static state {best}: "
                f"{_test(tests['best_state_vs_random'], alpha)}.",
                f"- learning against T there: {_test(tests['best_state_vs_t'], alpha)}.",
                f"- learning against random in the learners' most visited state {mode} (chosen from the learners' "
                f"means, so the test leans their way): {_test(tests['mode_vs_random'], alpha)}.",
                f"- learning against T there: {_test(tests['mode_vs_t'], alpha)}; random against T there: "
                f"{_test(tests['random_mode_vs_t'], alpha)}.", ""]


def performance_lines(agg: dict) -> list[str]:
    ms, alpha, ini, best = report._ms, agg["alpha"], agg["initial"], agg["best_static"]
    L = ["### Performance against random and the best static allocation", "",
         "| group | performance (stable) |", "|---|---|"]
    L += [f"| {report.GROUP_NAMES[g]} | {ms(d, 2)} |" for g, d in ini["performance"].items() if d["n"]]
    L.append("")
    if best["best"] is not None:
        L += [f"Best static allocation, exhaustive over every composition of {ROBOTS} robots "
              f"({len(best['candidates'])} of {len(best['candidates']) + len(best['missing'])} have calibrated "
              f"rates; the others put more robots on a circuit than any calibration allocation did): "
              f"**{best['best']}**, predicted {report._f(best['performance'], 2)} weighted deliveries /min "
              f"(weights {', '.join(f'{w:g}' for w in best['weights'])} from the most valuable circuit down); "
              f"the static group runs it.", ""]
    t = ini["tests"]
    return L + [f"- learning against random: {_test(t['vc_vs_random'], alpha)}.",
                f"- learning against the static group at the best allocation: {_test(t['vc_vs_static'], alpha)}.",
                f"- learning against the best static allocation's prediction: {_test(t['vc_vs_predicted'], alpha)}.",
                ""]


def calibration_lines(agg: dict) -> list[str]:
    table = agg["calibration"]["table"]
    most = calibrate.most_on_one(ROBOTS, len(agg["values"]))
    L = [f"Calibration ({NAME}/calibrate: `vchain calibrate`'s static allocations of {ROBOTS} robots, m = 1..{most} "
         f"on one circuit and the rest spread evenly): c(n, m) deliveries per simulated minute, i(n, m) avoidances "
         f"per traversal and s(n, m) = r_n - p i(n, m), with m robots on circuit n.", "",
         "| | " + " | ".join(f"m={m}" for m in range(1, most + 1)) + " |", "|---|" + "---|" * most]
    for key in ("c", "i", "s"):
        L += [f"| {key}({n}, m) | " + " | ".join(report._f(table.get(n, {}).get(m, {}).get(key), 2)
                                                  for m in range(1, most + 1)) + " |" for n in sorted(table)]
    return L + [""] + [f"- `{line}`" for line in agg["verdicts"]] + [""]


def breakdown_lines(agg: dict) -> list[str]:
    ms, alpha, b = report._ms, agg["alpha"], agg["breakdown"]
    ranks = [value_rank(n, agg["values"]) for n in agg["order"]]
    full, after, t = b["full_length"], agg["best_static_after"], b["tests"]
    steps = " then ".join(f"{ranks[k + 1]} fills {ranks[k]}" for k in range(full))
    origins = list(dict.fromkeys(ranks[1:]))   # beyond three circuits every one between is "middle"
    L = ["### After a high-value robot's breakdown: a vacancy chain through the middle circuit?", "",
         "Each breakdown trial starts from an initial learning trial's Q-tables with a robot dedicated to the "
         "high-value circuit removed (where none was, the one whose Q prefers it most: no vacancy); the random group "
         "loses the same robot.", "",
         "Where the missing robot ends up missing: the learners' mean robots on each circuit in the stable period, "
         "less those of the initial trial their Q-tables come from. Left open, the vacancy is -1 on high; filled "
         f"by a whole chain ({steps}), high and middle are unchanged and low is -1.", "",
         "| | " + " | ".join(ranks) + " |", "|---|" + "---|" * len(ranks),
         "| change of robots, learning | " + " | ".join(ms(d, 2) for d in b["changes"]) + " |", "",
         f"- high: against -1 (the vacancy left open): {_test(t['high_vs_open'], alpha)}."]
    L += [f"- {r}: against 0 (unchanged): {_test(test, alpha)}." for r, test in zip(ranks, t["change"], strict=True)]
    L += ["", f"The chain move by move: a link is the first move (MIN_STAY targets in a row on the new circuit, as "
          "`vchain analyze` counts moves) onto the circuit the previous link left, from a less valuable one, after "
          f"which the robot moved no more for {report._f(agg['keep_s'], 0)} simulated s. Random's robots move by "
          "chance: its chains are what chance and the move filter give.", "",
          "| group | trials with a vacancy | high filled | from " + " | from ".join(origins)
          + f" | chain of length {full} | " + " | ".join(f"robots on {r}" for r in ranks) + " | performance |",
          "|---|---|---|" + "---|" * len(origins) + "---|" + "---|" * len(ranks) + "---|"]
    for g, rows in b["rows"].items():
        if not rows:
            continue
        came = Counter(x["chain"]["from"] for x in rows)
        L.append(f"| {report.GROUP_NAMES[g]} | {sum(x['vacancy'] for x in rows)} of {len(rows)} | "
                 f"{sum(x['chain']['length'] > 0 for x in rows)} | " + " | ".join(str(came.get(r, 0)) for r in origins)
                 + f" | {sum(x['chain']['length'] == full for x in rows)} | "
                 + " | ".join(ms(d, 2) for d in b["counts"][g]) + f" | {ms(b['performance'][g], 2)} |")
    L += ["", "Robots on each circuit: the mean over the stable period.", "",
          f"- high filled, learning against random (chance): {_test(t['filled'], alpha)}.",
          f"- a chain of length {full}, learning against random (chance): {_test(t['chain'], alpha)}.",
          f"- performance, learning against random: {_test(t['vc_vs_random'], alpha)}.",
          f"- performance, learning against the best static allocation of {ROBOTS - 1} robots, **{after['best']}** "
          f"predicted {report._f(after['performance'], 2)} /min from the {ROBOTS}-robot calibration: "
          f"{_test(t['vc_vs_predicted'], alpha)}.", "",
          "| learning trial | removed | dedicated h:m:l at start → end | chain |", "|---|---|---|---|"]
    L += [f"| {x['trial']} | {x['removed']}{'' if x['vacancy'] else ' (no vacancy)'} | "
          f"{x['dedicated'][0] or '–'} → {x['dedicated'][1] or '–'} | {chain_text(x['chain'])} |"
          for x in b["rows"].get("vc", [])]
    return L


def chain_text(chain: dict) -> str:
    return ", then ".join(f"{k['robot']} {k['from_rank']} → {k['to_rank']} at {k['t']:.0f} s"
                          for k in chain["links"]) or "–"
