"""Experiment `distraction`: who fills a distracted robot's slot, how that unwinds on its return, and what it costs."""
from __future__ import annotations

import statistics
from dataclasses import asdict, dataclass
from pathlib import Path

from tools.analysis.chains import MIN_STAY, Move, vacancy_chain_moves
from tools.analysis.states import NS_PER_S, PERFORMANCE_WEIGHTS
from tools.experiments import stats
from tools.experiments.trials import load_events
from world import protocol as wire

RATE = 1.0        # distractions per robot and hour of work, at the paper's time scale
SECONDS = 600.0   # each lasts ten simulated minutes, at the paper's time scale
GROUPS = {"vc": "A (learning)", "random": "R (random)", "static": "S (static)"}


def scaled(rate: float, seconds: float, scale: float) -> tuple[float, float]:
    """The trial's (rate per hour, seconds) at a time scale: as many distractions per trial and the same share
    of time away as at the paper's scale."""
    return rate / scale, seconds * scale


def unwind_window(scale: float) -> float:
    """Simulated s after a return in which the unwinding is looked for (the timeline's lasting-move window)."""
    return max(120.0, 1800.0 * scale)


@dataclass
class Absence:
    """One distraction as the world saw it: a robot removed, maybe back, and what the others did meanwhile."""
    robot: str
    left: float                     # simulated s
    back: float | None              # None: still away at the end
    circuit: int | None             # of its last target before leaving: the slot it left (None: no target yet)
    high: bool                      # that slot was on the high-value circuit
    filler: str | None = None       # the first other robot to move onto that circuit while it was away
    filled_after: float | None = None   # s from leaving to the filler's first target there
    settled_on: int | None = None   # the returner's circuit after its return (MIN_STAY targets in a row)
    filler_left: str | None = None  # "before return", "after return" (within the window) or None: it stayed
    outcome: str = ""               # see _outcome


def absences(events: list, window_s: float) -> list[Absence]:
    """Every removal of the trial with its return, its filler and what happened after the return."""
    moves = _all_moves(events)
    end = events[-1].stamp_ns / NS_PER_S if events else 0.0
    high = None
    last: dict[str, int] = {}
    arrivals: dict[str, list[tuple[float, int]]] = {}
    out: list[Absence] = []
    for e in events:
        t = e.stamp_ns / NS_PER_S
        if isinstance(e, wire.ValuesEvent):
            high = 1 + max(range(len(e.values)), key=lambda i: (e.values[i], -i))
        elif isinstance(e, wire.ArrivalEvent):
            last[e.robot_id] = e.circuit
            arrivals.setdefault(e.robot_id, []).append((t, e.circuit))
        elif isinstance(e, wire.RemovalEvent):
            c = last.pop(e.robot_id, None)
            out.append(Absence(e.robot_id, t, None, c, c is not None and c == high))
        elif isinstance(e, wire.JoinEvent):
            away = next((a for a in reversed(out) if a.robot == e.robot_id and a.back is None), None)
            if away is not None:
                away.back = t
    for a in out:
        _follow(a, moves, arrivals.get(a.robot, []), window_s, end)
    return out


def _all_moves(events: list) -> list[Move]:
    return vacancy_chain_moves(events).every_move()


def _follow(a: Absence, moves: list[Move], arrivals: list[tuple[float, int]], window_s: float, end: float) -> None:
    if a.circuit is None:
        a.outcome = "no slot"
        return
    until = a.back if a.back is not None else end
    fill = next((m for m in moves if m.robot != a.robot and m.to == a.circuit and m.origin != a.circuit
                 and a.left < m.t <= until), None)
    if fill is not None:
        a.filler, a.filled_after = fill.robot, fill.t - a.left
        off = next((m for m in moves if m.robot == fill.robot and m.origin == a.circuit and m.t > fill.t), None)
        if off is not None and (a.back is None or off.t <= a.back):
            a.filler_left = "before return"
        elif off is not None and off.t <= a.back + window_s:
            a.filler_left = "after return"
    if a.back is not None:
        a.settled_on = _settled([x for x in arrivals if a.back < x[0] <= a.back + window_s])
    a.outcome = _outcome(a)


def _settled(arrivals: list[tuple[float, int]]) -> int | None:
    """The first circuit with MIN_STAY targets in a row."""
    run_circuit, run = None, 0
    for _, circuit in arrivals:
        run = run + 1 if circuit == run_circuit else 1
        run_circuit = circuit
        if run == MIN_STAY:
            return circuit
    return None


def _outcome(a: Absence) -> str:
    """How a filled slot unwound: the filler went back, the returner took the filler's old circuit, or both
    stayed on the slot's circuit (a chain that did not unwind); 'not filled' and 'away at the end' otherwise."""
    if a.filler is None:
        return "not filled"
    if a.back is None:
        return "away at the end"
    if a.filler_left is not None:
        return "filler went back"
    if a.settled_on is not None and a.settled_on != a.circuit:
        return "returner moved"
    return "both stayed" if a.settled_on == a.circuit else "unsettled"


# ---------------------------------------------------------------- time and performance while robots are away
def away_profile(events: list, start_s: float) -> dict:
    """From start_s on: simulated s with k robots away, and weighted deliveries per minute with none and with
    some away (the world's own presence: removals and joins)."""
    present: set[str] = set()
    start_ns = int(start_s * NS_PER_S)
    seconds: dict[int, float] = {}
    weighted = {"none away": 0.0, "some away": 0.0}
    everyone = 0
    last_ns, high = start_ns, 1
    for e in events:
        if e.stamp_ns > last_ns and e.stamp_ns >= start_ns:
            away = everyone - len(present)
            seconds[away] = seconds.get(away, 0.0) + (e.stamp_ns - max(last_ns, start_ns)) / NS_PER_S
            last_ns = e.stamp_ns
        if isinstance(e, wire.ValuesEvent):
            high = 1 + max(range(len(e.values)), key=lambda i: (e.values[i], -i))
        elif isinstance(e, wire.JoinEvent):
            present.add(e.robot_id)
            everyone = max(everyone, len(present))
        elif isinstance(e, wire.RemovalEvent):
            present.discard(e.robot_id)
        elif isinstance(e, wire.ArrivalEvent) and e.delivery and e.stamp_ns >= start_ns:
            key = "none away" if len(present) == everyone else "some away"
            weighted[key] += PERFORMANCE_WEIGHTS[0 if e.circuit == high else 1]
    time_none = seconds.get(0, 0.0)
    time_some = sum(v for k, v in seconds.items() if k > 0)
    return {"seconds_away": {str(k): v for k, v in sorted(seconds.items())},
            "per_min": {"none away": _rate(weighted["none away"], time_none),
                        "some away": _rate(weighted["some away"], time_some)}}


def _rate(weighted: float, seconds: float) -> float | None:
    return 60.0 * weighted / seconds if seconds > 0 else None


# ---------------------------------------------------------------- the experiment's aggregate and report
def trial_summary(events: list, start_s: float, window_s: float) -> dict:
    return {"absences": [asdict(a) for a in absences(events, window_s)], "away": away_profile(events, start_s)}


def aggregate(out: Path, groups: dict[str, list[dict]], scale: float, alpha: float) -> dict:
    """Per group: the absences of every trial (read from each trial's events), their fill and unwinding, time
    and performance with robots away; and the abstract's claim tested (learning above random and static)."""
    window = unwind_window(scale)
    per_group = {}
    for group, results in groups.items():
        trials = [trial_summary(load_events(out / "distraction" / group / f"trial-{r['spec']['trial']:03d}"),
                                r["spec"]["stable_start"], window) for r in results]
        per_group[group] = _group_numbers(trials, results)
    return {"window_s": window, "groups": per_group, "claims": claims(groups, alpha),
            "schedule": groups[next(iter(groups))][0]["spec"].get("distraction")}


def _group_numbers(trials: list[dict], results: list[dict]) -> dict:
    every = [a for t in trials for a in t["absences"]]
    high = [a for a in every if a["high"]]
    low = [a for a in every if a["circuit"] is not None and not a["high"]]
    filled = [a for a in high if a["filler"] is not None]
    outcomes: dict[str, int] = {}
    for a in filled:
        outcomes[a["outcome"]] = outcomes.get(a["outcome"], 0) + 1
    shares = [_away_share(t["away"]["seconds_away"]) for t in trials]
    return {"trials": len(trials), "absences": len(every), "per_trial": _mean([len(t["absences"]) for t in trials]),
            "from_high": len(high), "from_low": len(low), "high_filled": len(filled),
            "low_filled": sum(1 for a in low if a["filler"] is not None),
            "fill_delay_median_s": statistics.median([a["filled_after"] for a in filled]) if filled else None,
            "outcomes": outcomes, "away_share": stats.describe(shares),
            "per_min_none_away": stats.describe([t["away"]["per_min"]["none away"] for t in trials]),
            "per_min_some_away": stats.describe([t["away"]["per_min"]["some away"] for t in trials]),
            "performance": stats.describe([stats.performance(r) for r in results]),
            "one_away_states": _one_away_states(results)}


def _one_away_states(results: list[dict]) -> dict[str, float | None]:
    """Mean percent of the stable period's assigned time in each state of the group less one robot."""
    if not results:
        return {}
    names = stats.state_names(stats.robots_of(results[0]) - 1)
    return {s: stats.describe([r["stable"]["state_percent"].get(s, 0.0) for r in results])["mean"] for s in names}


def _away_share(seconds_away: dict[str, float]) -> float:
    total = sum(seconds_away.values())
    return 100.0 * sum(v for k, v in seconds_away.items() if k != "0") / total if total else 0.0


def _mean(xs: list) -> float | None:
    return sum(xs) / len(xs) if xs else None


def claims(groups: dict[str, list[dict]], alpha: float) -> list[dict]:
    """The abstract: the algorithm wins 'when individual robots are prone to distractions or breakdowns'."""
    perf = {g: [v for v in (stats.performance(r) for r in rs) if v is not None] for g, rs in groups.items()}
    out = []
    for other, cid in (("random", "ext.-a"), ("static", "ext.-b")):
        if perf.get("vc") and perf.get(other):
            out.append(stats.claim(cid, "ext.", f"Under distractions, the learning group performs better than the "
                                   f"{other} group (the abstract).", "greater", "welch",
                                   ("A performance /min", perf["vc"]),
                                   (f"{stats.GROUP_LABELS[other]} performance /min", perf[other]), None, alpha))
    return out


def report_lines(agg: dict) -> list[str]:
    """The section's own tables: time away and performance, the fill of high-value slots and how it unwound."""
    groups = agg["groups"]
    rate, seconds, _ = agg.get("schedule") or (None, None, None)
    head = (f"Each robot is distracted on its own Poisson schedule (seeded by the trial): {rate:g} per hour of "
            f"work, {seconds:g} simulated s each; the three groups of a trial share one schedule." if rate else "")
    L = ["### Time away and performance", "", head, "",
         "| group | distractions per trial | time with a robot away % | performance, stable | "
         "/min, none away | /min, some away |", "|---|---|---|---|---|---|"]
    for g, n in groups.items():
        L.append(f"| {GROUPS.get(g, g)} | {_fmt(n['per_trial'])} | {_ms(n['away_share'])} | "
                 f"{_ms(n['performance'], 2)} | {_ms(n['per_min_none_away'], 2)} | {_ms(n['per_min_some_away'], 2)} |")
    L += ["", "Weighted deliveries per simulated minute in the stable period, over the time when every robot was "
          "present and when at least one was away. The time distribution above counts only the time when all "
          "were present; with one robot away:", ""]
    names = next(iter(groups.values()))["one_away_states"]
    L += ["| group | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    L += [f"| {GROUPS.get(g, g)} | " + " | ".join(_fmt(n["one_away_states"].get(s)) for s in names) + " |"
          for g, n in groups.items()]
    L += ["", "Percent of the stable period's assigned time, by the h:l state of the robots present.", "",
          "### Vacancy chains: who fills a distracted robot's slot, and how it unwinds", "",
          f"A slot is filled when another robot moves onto the circuit the distracted robot last served (a move as "
          f"in `vchain analyze`: {MIN_STAY} targets in a row there) while it is away. The unwinding is looked for "
          f"within {_fmt(agg['window_s'], 0)} simulated s of its return.", "",
          "| group | from the high-value circuit | filled | median delay s | from the low-value circuit | filled | "
          "filler went back | returner moved | both stayed | unsettled | away at the end |",
          "|---|---|---|---|---|---|---|---|---|---|---|"]
    for g, n in groups.items():
        o = n["outcomes"]
        filled = f"{n['high_filled']} ({_pct(n['high_filled'], n['from_high'])})"
        L.append(f"| {GROUPS.get(g, g)} | {n['from_high']} | {filled} "
                 f"| {_fmt(n['fill_delay_median_s'], 0)} | {n['from_low']} | {n['low_filled']} | "
                 + " | ".join(str(o.get(k, 0)) for k in ("filler went back", "returner moved", "both stayed",
                                                        "unsettled", "away at the end")) + " |")
    L += ["", "\"Filler went back\": the robot that filled the slot moved off that circuit again (before the return, "
          "or within the window after it); \"returner moved\": the returning robot settled on another circuit, "
          "leaving the slot to the filler; \"both stayed\": both served the slot's circuit at the window's end.", ""]
    return L


def _fmt(x, digits: int = 1) -> str:
    return "–" if x is None else f"{x:.{digits}f}"


def _ms(d: dict, digits: int = 1) -> str:
    return "–" if d.get("mean") is None else f"{_fmt(d['mean'], digits)} ± {_fmt(d.get('sd'), digits)}"


def _pct(k: int, n: int) -> str:
    return "–" if not n else f"{100.0 * k / n:.0f}%"
