"""The whole analysis of a recorded run (what `vchain analyze` prints): states, avoidances per traversal per
circuit, and the vacancy chains after each disruption."""
from __future__ import annotations

from dataclasses import dataclass

from tools.analysis.chains import MIN_STAY, ChainReport, format_chains, vacancy_chain_moves
from tools.analysis.legs import LegReport, format_legs, legs
from tools.analysis.run_record import RunRecord, circuits_of_targets
from tools.analysis.states import NS_PER_S, Summary, format_table, summarize
from world import protocol as wire


# ---------------------------------------------------------------- avoidances per traversal
def traversal_interference(statuses, circuit_of_target: dict[int, int], start_s: float = 0.0,
                           end_s: float | None = None) -> dict[int, tuple[int, int]]:
    """Circuit -> (avoidances, traversals) over the traversals that ended within [start_s, end_s].

    The definition of tools/experiments/calibrate.py's i(n, m), for robots that change circuits: a robot publishes an
    AgentStatus at each decision with its avoidances so far and the target it now approaches; a traversal runs
    from one decision to the next, belongs to the circuit of that target, and counts the avoidances between
    the two. The unfinished last traversal is left out. When an id's counters restart (a new agent process
    under the same id after a breakdown) the pair across the restart is skipped.
    """
    start_ns = int(start_s * NS_PER_S)
    end_ns = None if end_s is None else int(end_s * NS_PER_S)
    last: dict[str, wire.AgentStatus] = {}
    totals: dict[int, list[int]] = {}
    for status in statuses:
        before = last.get(status.robot_id)
        last[status.robot_id] = status
        if before is None or status.decisions <= before.decisions or status.avoidances < before.avoidances:
            continue
        circuit = circuit_of_target.get(before.target)
        if circuit is None or status.stamp_ns < start_ns or (end_ns is not None and status.stamp_ns > end_ns):
            continue
        cell = totals.setdefault(circuit, [0, 0])
        cell[0] += status.avoidances - before.avoidances
        cell[1] += 1
    return {circuit: (cell[0], cell[1]) for circuit, cell in sorted(totals.items())}


# ---------------------------------------------------------------- the whole analysis
@dataclass
class Analysis:
    summary: Summary
    interference: dict[int, tuple[int, int]]     # circuit -> (avoidances, traversals)
    chains: ChainReport
    legs: LegReport | None = None                # leg times and corridors, when the world states were read

    def interference_per_traversal(self) -> dict[int, float | None]:
        return {c: (a / n if n else None) for c, (a, n) in self.interference.items()}

    def to_json(self) -> dict:
        out = self.summary.to_json()
        ratio = self.interference_per_traversal()
        out["interference"] = {str(c): {"avoidances": a, "traversals": n, "per_traversal": ratio[c]}
                               for c, (a, n) in self.interference.items()}
        out["chains"] = self.chains.to_json()
        if self.legs is not None:
            out["legs"] = self.legs.to_json()
        return out


def analyze(record: RunRecord, start_s: float = 0.0, end_s: float | None = None, min_stay: int = MIN_STAY,
            window_s: float | None = None, bin_s: float = 300.0) -> Analysis:
    """Everything `vchain analyze` reports, from a RunRecord. The window [start_s, end_s] limits the summary,
    the traversals counted and the disruptions listed; moves are judged over the whole run."""
    chains = vacancy_chain_moves(record.events, min_stay, window_s)
    chains.disruptions = [d for d in chains.disruptions if d.t >= start_s and (end_s is None or d.t <= end_s)]
    chains.other_moves = [m for m in chains.other_moves if m.t >= start_s and (end_s is None or m.t <= end_s)]
    interference = traversal_interference(record.statuses, circuits_of_targets(record), start_s, end_s)
    leg_report = legs(record.events, record.states, record.scenario()[0], start_s, end_s) if record.states else None
    return Analysis(summarize(record.events, start_s, end_s, bin_s), interference, chains, leg_report)


def format_analysis(a: Analysis) -> str:
    lines = [format_table(a.summary, disruptions=False), ""]
    if a.interference:
        per = a.interference_per_traversal()
        lines.append("avoidances per traversal (from the robots' statuses at their decisions; a traversal "
                     "belongs to the circuit of its target):")
        for c, (avoidances, traversals) in a.interference.items():
            lines.append(f"  circuit {c}: {per[c]:.2f} ({avoidances} avoidances in {traversals} traversals)"
                         if traversals else f"  circuit {c}: no completed traversal")
    else:
        lines.append("avoidances per traversal: no robot statuses in this recording")
    lines.append("")
    lines += format_chains(a.chains, a.summary.joins)
    if a.legs is not None:
        lines += [""] + format_legs(a.legs)
    return "\n".join(lines)
