"""A run's h:l states from the world's events: time in each state, deliveries and performance per circuit.

h counts the robots whose last target was on the high-value circuit, l those on the low-value one (the paper's 6.1);
with more circuits the state counts each circuit's, from the most valuable down (h:m:l). Deliveries weigh 10 on the
high-value circuit and 1 on every other.
Pure functions of decoded protocol messages; `vchain analyze`, `vchain run`'s summary, the trials and the Foxglove
/group channel all count states here.
"""
from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

from world import protocol as wire

NS_PER_S = 1_000_000_000
PERFORMANCE_WEIGHTS = (10.0, 1.0)   # a delivery on the high-value circuit, on the low-value one


@dataclass
class Summary:
    duration_s: float = 0.0
    state_seconds: dict[str, float] = field(default_factory=dict)     # "h:l" -> seconds; "unassigned" too
    deliveries: dict[int, int] = field(default_factory=dict)          # circuit -> count
    pickups: dict[int, int] = field(default_factory=dict)
    performance_per_min: float = 0.0
    performance_series: list[tuple[float, float]] = field(default_factory=list)   # (bin end, simulated s; per min)
    robots: list[str] = field(default_factory=list)
    joins: list[tuple[float, str]] = field(default_factory=list)
    removals: list[tuple[float, str, str]] = field(default_factory=list)
    value_changes: list[tuple[float, tuple[float, ...]]] = field(default_factory=list)
    moves: list[tuple[float, str, int, int]] = field(default_factory=list)   # (s, robot, from circuit, to)

    def state_shares(self) -> dict[str, float]:
        """Percent of the assigned time in each h:l state."""
        assigned = {k: v for k, v in self.state_seconds.items() if k != "unassigned"}
        total = sum(assigned.values())
        return {k: 100.0 * v / total for k, v in assigned.items()} if total else {}

    def to_json(self) -> dict:
        return {
            "duration_s": self.duration_s, "state_seconds": self.state_seconds, "state_percent": self.state_shares(),
            "deliveries": {str(k): v for k, v in self.deliveries.items()},
            "pickups": {str(k): v for k, v in self.pickups.items()},
            "performance_per_min": self.performance_per_min, "performance_series": self.performance_series,
            "robots": self.robots, "joins": self.joins, "removals": self.removals,
            "value_changes": self.value_changes, "moves": self.moves,
        }


def _group_size(state: str) -> int:
    return sum(int(count) for count in state.split(":"))


def state_order(robots: int, circuits: int = 2) -> list[str]:
    """Every state of `robots` robots over `circuits` circuits, h:l (or h:m:l, ...) with the counts on the more
    valuable circuits first, in increasing order of those: 0:6, 1:5, ... for two circuits."""
    return [":".join(map(str, counts)) for counts in compositions(robots, circuits)]


def compositions(robots: int, parts: int) -> list[tuple[int, ...]]:
    """Every way to count `robots` over `parts` ordered parts, the first count slowest-changing and increasing."""
    if parts == 1:
        return [(robots,)]
    return [(first, *rest) for first in range(robots + 1) for rest in compositions(robots - first, parts - 1)]


def high_circuit(values) -> int:
    """The high-value circuit (1-based) under these circuit values; circuit 1 while none are known."""
    return 1 + max(range(len(values)), key=lambda i: values[i]) if values else 1


def value_order(values, circuits: int = 2) -> list[int]:
    """The circuits (1-based) from the most valuable down, ties in circuit order; 1, 2, ... while no values are
    known."""
    if not values:
        return list(range(1, circuits + 1))
    return [1 + i for i in sorted(range(len(values)), key=lambda i: (-values[i], i))]


def value_rank(circuit: int, values) -> str:
    """'high' for the most valuable circuit, 'low' for the least, 'middle' for any between."""
    order = value_order(values, max(2, len(values)))
    return "high" if circuit == order[0] else "low" if circuit == order[-1] else "middle"


def composition_state(circuits, order: list[int]) -> str | None:
    """The group's state over any number of circuits: how many present robots last served each circuit of `order`
    (value_order), joined by ':'; for two circuits the paper's h:l. None while there is no robot or some robot has
    reached no target yet (its circuit None or 0)."""
    if not circuits or not all(circuits):
        return None
    return ":".join(str(sum(1 for c in circuits if c == circuit)) for circuit in order)


class StateTracker:
    """Walks the events in time order, integrating how long each h:l state lasts."""

    def __init__(self, start_ns: int, end_ns: int | None, bin_s: float):
        self.start_ns, self.end_ns = start_ns, end_ns
        self.bin_ns = int(bin_s * NS_PER_S)
        self.summary = Summary()
        self.present: set[str] = set()
        self.last_circuit: dict[str, int] = {}
        self.values: tuple[float, ...] = ()
        self.clock_ns: int | None = None
        self.first_ns: int | None = None
        self.weighted = 0.0
        self.bins: Counter = Counter()

    def high_circuit(self) -> int:
        return high_circuit(self.values)

    def state_key(self) -> str:
        circuits = [self.last_circuit.get(r) for r in self.present]
        order = value_order(self.values, max(2, len(self.values)))
        return composition_state(circuits, order) or "unassigned"

    def advance_to(self, stamp_ns: int) -> None:
        stamp_ns = max(stamp_ns, self.start_ns)
        if self.end_ns is not None:
            stamp_ns = min(stamp_ns, self.end_ns)
        if self.clock_ns is None:
            self.clock_ns = self.first_ns = stamp_ns
            return
        if stamp_ns > self.clock_ns:
            key = self.state_key()
            seconds = (stamp_ns - self.clock_ns) / NS_PER_S
            self.summary.state_seconds[key] = self.summary.state_seconds.get(key, 0.0) + seconds
            self.clock_ns = stamp_ns

    def in_window(self, stamp_ns: int) -> bool:
        return stamp_ns >= self.start_ns and (self.end_ns is None or stamp_ns <= self.end_ns)

    def handle(self, msg) -> None:
        s = self.summary
        self.advance_to(msg.stamp_ns)
        t = msg.stamp_ns / NS_PER_S
        if isinstance(msg, wire.ArrivalEvent):
            previous = self.last_circuit.get(msg.robot_id)
            if previous is not None and previous != msg.circuit:
                s.moves.append((t, msg.robot_id, previous, msg.circuit))
            self.last_circuit[msg.robot_id] = msg.circuit
            if self.in_window(msg.stamp_ns):
                counts = s.deliveries if msg.delivery else s.pickups
                counts[msg.circuit] = counts.get(msg.circuit, 0) + 1
                if msg.delivery:
                    weight = PERFORMANCE_WEIGHTS[0] if msg.circuit == self.high_circuit() else PERFORMANCE_WEIGHTS[1]
                    self.weighted += weight
                    self.bins[(msg.stamp_ns - self.first_ns) // self.bin_ns] += weight
        elif isinstance(msg, wire.JoinEvent):
            self.present.add(msg.robot_id)
            s.joins.append((t, msg.robot_id))
            if msg.robot_id not in s.robots:
                s.robots.append(msg.robot_id)
        elif isinstance(msg, wire.RemovalEvent):
            self.present.discard(msg.robot_id)
            self.last_circuit.pop(msg.robot_id, None)
            s.removals.append((t, msg.robot_id, msg.reason))
        elif isinstance(msg, wire.ValuesEvent):
            if self.values and tuple(msg.values) != self.values:
                s.value_changes.append((t, tuple(msg.values)))
            self.values = tuple(msg.values)

    def finish(self) -> Summary:
        s = self.summary
        if self.clock_ns is not None and self.first_ns is not None:
            s.duration_s = (self.clock_ns - self.first_ns) / NS_PER_S
        minutes = s.duration_s / 60.0
        s.performance_per_min = self.weighted / minutes if minutes else 0.0
        bin_min = self.bin_ns / NS_PER_S / 60.0
        n_bins = int(s.duration_s * NS_PER_S // self.bin_ns) if self.bin_ns else 0
        first_ns = self.first_ns or 0
        s.performance_series = [((first_ns + (b + 1) * self.bin_ns) / NS_PER_S, self.bins.get(b, 0.0) / bin_min)
                                for b in range(n_bins)]
        return s


def summarize(events, start_s: float = 0.0, end_s: float | None = None, bin_s: float = 300.0) -> Summary:
    """Summarise world events (decoded protocol messages, in the order the world published them)."""
    tracker = StateTracker(int(start_s * NS_PER_S), None if end_s is None else int(end_s * NS_PER_S), bin_s)
    for msg in events:
        tracker.handle(msg)
    return tracker.finish()


def shares_by_window(events, state: str, bin_s: float, bins: int) -> list[float | None]:
    """Summary.state_shares() of `state` in each of `bins` windows of bin_s simulated seconds from 0; None for a
    window in which the robots never all had a target."""
    shares = [summarize(events, k * bin_s, (k + 1) * bin_s).state_shares() for k in range(bins)]
    return [window.get(state, 0.0) if window else None for window in shares]


def format_table(summary: Summary, disruptions: bool = True) -> str:
    """The summary as text; `disruptions` adds a line per removal and value change."""
    lines = [f"simulated time: {summary.duration_s / 3600:.2f} h, robots: {', '.join(summary.robots) or '-'}", ""]
    shares = summary.state_shares()
    sizes = sorted({_group_size(k) for k in shares}, reverse=True)
    circuits = max((k.count(":") + 1 for k in shares), default=2)
    for size in sizes:   # one row per group size: a breakdown turns 3:3 into 3:2 or 2:3
        states = state_order(size, circuits) if circuits == 2 else \
            [s for s in state_order(size, circuits) if shares.get(s)]   # of the many, those that occurred
        lines.append(f"state ({size} robots) " + "".join(f"{s:>7}" for s in states))
        lines.append("time %" + " " * (len(f"state ({size} robots) ") - 6)
                     + "".join(f"{shares.get(s, 0.0):7.1f}" for s in states))
    unassigned = summary.state_seconds.get("unassigned", 0.0)
    if unassigned:
        lines.append(f"unassigned   {unassigned:.0f} s (some robot had not reached a target yet)")
    lines.append("")
    for c in sorted(set(summary.deliveries) | set(summary.pickups)):
        lines.append(f"circuit {c}: {summary.deliveries.get(c, 0)} deliveries, {summary.pickups.get(c, 0)} pick-ups")
    lines.append(f"performance: {summary.performance_per_min:.2f} per minute "
                 f"(deliveries weighted {PERFORMANCE_WEIGHTS[0]:g} high-value, {PERFORMANCE_WEIGHTS[1]:g} low-value)")
    for t, robot_id, reason in summary.removals if disruptions else ():
        lines.append(f"removed {robot_id} at {t:.1f} s ({reason})")
    for t, values in summary.value_changes if disruptions else ():
        lines.append(f"values changed at {t:.1f} s to {', '.join(f'{v:g}' for v in values)}")
    return "\n".join(lines)
