"""Legs of a run: each robot's time from one arrival to its next, by (from target, to target), and where robots
drive on each kind of leg: along the corridor above the block or the one below it (from the true poses).

A leg belongs to its robot's last arrival and its current target: an own leg stays on one circuit, a change of
circuit goes from one to the other. In a world whose circuits are alike but for their values, mirrored legs
take as long and use the corridors alike; the paper's argument rests on that.
"""
from __future__ import annotations

import statistics
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field

from tools.analysis.states import NS_PER_S
from world import protocol as wire

ABOVE, BELOW = "above", "below"


@dataclass
class LegReport:
    times: dict[tuple[int, int], list[float]] = field(default_factory=dict)   # (from, to beacon) -> seconds
    corridors: dict[tuple[str, str], int] = field(default_factory=dict)       # (leg kind, corridor) -> samples
    ways: dict[tuple[str, str], int] = field(default_factory=dict)   # (leg kind, corridor it used most) -> legs
    names: dict[int, str] = field(default_factory=dict)                        # beacon id -> "source 1", ...

    def corridor_share(self, kind: str, corridor: str) -> float | None:
        """The share of a kind of leg's samples that lie in the corridor (None without samples)."""
        total = self.corridors.get((kind, ABOVE), 0) + self.corridors.get((kind, BELOW), 0)
        return self.corridors.get((kind, corridor), 0) / total if total else None

    def way_share(self, kind: str, corridor: str) -> float | None:
        """The share of a kind of legs that went along the corridor (each leg counted once; None without legs)."""
        total = self.ways.get((kind, ABOVE), 0) + self.ways.get((kind, BELOW), 0)
        return self.ways.get((kind, corridor), 0) / total if total else None

    def to_json(self) -> dict:
        kinds = sorted({k for k, _ in self.corridors} | {k for k, _ in self.ways})
        return {"times": {f"{self.names.get(a, a)} -> {self.names.get(b, b)}": _stats(v)
                          for (a, b), v in sorted(self.times.items())},
                "corridors": {kind: {c: self.corridors.get((kind, c), 0) for c in (ABOVE, BELOW)} for kind in kinds},
                "ways": {kind: {c: self.ways.get((kind, c), 0) for c in (ABOVE, BELOW)} for kind in kinds}}


def _stats(values: list[float]) -> dict:
    return {"n": len(values), "mean_s": statistics.fmean(values), "median_s": statistics.median(values)}


def leg_kind(from_circuit: int, to_circuit: int) -> str:
    return f"own {from_circuit}" if from_circuit == to_circuit else f"change {from_circuit}->{to_circuit}"


def corridor_finder(scenario):
    """(x, y) -> ABOVE or BELOW when the point lies in a corridor beside the inner walls' bounding box (between
    its ends), else None. A world without inner walls has no corridors."""
    walls = scenario.arena.walls
    if not walls:
        return lambda x, y: None
    xs = [v for w in walls for v in (w[0], w[2])]
    ys = [v for w in walls for v in (w[1], w[3])]
    left, right, bottom, top = min(xs), max(xs), min(ys), max(ys)

    def corridor(x: float, y: float) -> str | None:
        if not left < x < right:
            return None
        return ABOVE if y > top else BELOW if y < bottom else None
    return corridor


def legs(events, states, scenario, start_s: float = 0.0, end_s: float | None = None) -> LegReport:
    """Leg times from the arrivals, and corridor samples from the world states, within [start_s, end_s]."""
    circuit_of = {b.id: b.circuit for b in scenario.beacons}
    report = LegReport(names={b.id: f"{b.role} {b.circuit}" for b in scenario.beacons})
    corridor = corridor_finder(scenario)
    start_ns, end_ns = int(start_s * NS_PER_S), None if end_s is None else int(end_s * NS_PER_S)
    last: dict[str, tuple[int, int]] = {}   # robot -> (beacon of its last arrival, when)
    driven: dict[str, dict[str, int]] = {}   # robot -> corridor -> samples on its current leg
    timeline = sorted([(e.stamp_ns, 0, e) for e in events if isinstance(e, wire.ArrivalEvent)]
                      + [(s.stamp_ns, 1, s) for s in states], key=lambda item: (item[0], item[1]))
    for stamp, _, message in timeline:
        inside = stamp >= start_ns and (end_ns is None or stamp <= end_ns)
        if isinstance(message, wire.ArrivalEvent):
            before = last.get(message.robot_id)
            if inside and before is not None:
                report.times.setdefault((before[0], message.target), []).append((stamp - before[1]) / NS_PER_S)
                _count_way(report, driven.pop(message.robot_id, {}), circuit_of, before[0], message.target)
            last[message.robot_id] = (message.target, stamp)
            driven.pop(message.robot_id, None)
        elif inside:
            _count_corridors(report, message, last, circuit_of, corridor, driven)
    return report


def deliveries_by_pickup(events: Iterable, start_ns: float = 0) -> Iterator[tuple[int, wire.ArrivalEvent]]:
    """Each delivery from start_ns on, with the circuit of its robot's last pick-up: an own-circuit delivery when the
    two circuits are the same, a cross-delivery when not (a delivery before the robot's first pick-up is left out)."""
    picked: dict[str, int] = {}
    for e in events:
        if not isinstance(e, wire.ArrivalEvent):
            continue
        if not e.delivery:
            picked[e.robot_id] = e.circuit
        elif e.stamp_ns >= start_ns and e.robot_id in picked:
            yield picked[e.robot_id], e


def _count_corridors(report: LegReport, state: wire.WorldState, last, circuit_of, corridor, driven) -> None:
    for robot, (x, y, _), target in zip(state.robot_ids, state.poses, state.targets):
        before = last.get(robot)
        where = corridor(x, y)
        if before is None or where is None or target not in circuit_of or before[0] not in circuit_of:
            continue
        key = (leg_kind(circuit_of[before[0]], circuit_of[target]), where)
        report.corridors[key] = report.corridors.get(key, 0) + 1
        samples = driven.setdefault(robot, {})
        samples[where] = samples.get(where, 0) + 1


def _count_way(report: LegReport, samples: dict[str, int], circuit_of, start: int, end: int) -> None:
    """A finished leg, counted once under the corridor it spent most samples in (a tie counts for neither)."""
    above, below = samples.get(ABOVE, 0), samples.get(BELOW, 0)
    if above == below or start not in circuit_of or end not in circuit_of:
        return
    key = (leg_kind(circuit_of[start], circuit_of[end]), ABOVE if above > below else BELOW)
    report.ways[key] = report.ways.get(key, 0) + 1


def format_legs(report: LegReport) -> list[str]:
    lines = ["legs (from one arrival of a robot to its next; seconds):"]
    for (a, b), values in sorted(report.times.items()):
        s = _stats(values)
        lines.append(f"  {report.names.get(a, a):>9} -> {report.names.get(b, b):<9} {s['n']:6d} legs   "
                     f"mean {s['mean_s']:6.1f}   median {s['median_s']:6.1f}")
    kinds = sorted({k for k, _ in report.corridors})
    if kinds:
        lines.append("corridors driven on each kind of leg (world-state samples between the block's ends):")
        for kind in kinds:
            above, below = report.corridors.get((kind, ABOVE), 0), report.corridors.get((kind, BELOW), 0)
            legs_above, legs_below = report.ways.get((kind, ABOVE), 0), report.ways.get((kind, BELOW), 0)
            share = 100.0 * below / max(1, above + below)
            lines.append(f"  {kind:<12} above {above:7d}   below {below:7d}   below {share:5.1f}%   "
                         f"({legs_above} legs mostly above, {legs_below} below)")
    return lines
