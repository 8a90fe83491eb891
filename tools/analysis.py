"""`vchain analyze`: a run from its recording: time in each h:l state, deliveries and performance per circuit,
avoidances per traversal per circuit, breakdowns, joins and value changes, and the vacancy-chain moves after them.

h counts the robots whose last target was on the high-value circuit, l those on the low-value one (the paper's 6.1).
Also the one reader of a recording's world events, robot statuses, world states and config (read_run, RunReader),
which `vchain info` and `vchain render` use too. Everything but read_run is a pure function of decoded messages.
"""
from __future__ import annotations

import json
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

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
    high, low = state.split(":")
    return int(high) + int(low)


def state_order(robots: int) -> list[str]:
    return [f"{h}:{robots - h}" for h in range(robots + 1)]


def high_circuit(values) -> int:
    """The high-value circuit (1-based) under these circuit values; circuit 1 while none are known."""
    return 1 + max(range(len(values)), key=lambda i: values[i]) if values else 1


def hl_state(circuits, high: int) -> str | None:
    """The group's h:l state from each present robot's last circuit; None while there is no robot or some robot
    has reached no target yet (its circuit None or 0)."""
    if not circuits or not all(circuits):
        return None
    h = sum(1 for c in circuits if c == high)
    return f"{h}:{len(circuits) - h}"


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
        return hl_state(circuits, self.high_circuit()) or "unassigned"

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


def format_table(summary: Summary, disruptions: bool = True) -> str:
    """The summary as text; `disruptions` adds a line per removal and value change."""
    lines = [f"simulated time: {summary.duration_s / 3600:.2f} h, robots: {', '.join(summary.robots) or '-'}", ""]
    shares = summary.state_shares()
    sizes = sorted({_group_size(k) for k in shares}, reverse=True)
    for size in sizes:   # one row per group size: a breakdown turns 3:3 into 3:2 or 2:3
        states = state_order(size)
        lines.append(f"state ({size} robots) " + "".join(f"{s:>7}" for s in states))
        lines.append("time %" + " " * (len(f"state ({size} robots) ") - 6)
                     + "".join(f"{shares.get(s, 0.0):7.1f}" for s in states))
    unassigned = summary.state_seconds.get("unassigned", 0.0)
    if unassigned:
        lines.append(f"unassigned   {unassigned:.0f} s (some robot had not reached a target yet)")
    lines.append("")
    circuits = sorted(set(summary.deliveries) | set(summary.pickups))
    for c in circuits:
        lines.append(f"circuit {c}: {summary.deliveries.get(c, 0)} deliveries, {summary.pickups.get(c, 0)} pick-ups")
    lines.append(f"performance: {summary.performance_per_min:.2f} per minute "
                 f"(deliveries weighted {PERFORMANCE_WEIGHTS[0]:g} high-value, {PERFORMANCE_WEIGHTS[1]:g} low-value)")
    for t, robot_id, reason in summary.removals if disruptions else ():
        lines.append(f"removed {robot_id} at {t:.1f} s ({reason})")
    for t, values in summary.value_changes if disruptions else ():
        lines.append(f"values changed at {t:.1f} s to {', '.join(f'{v:g}' for v in values)}")
    return "\n".join(lines)


# ---------------------------------------------------------------- reading a recording
EVENT_TYPES = (wire.ArrivalEvent, wire.JoinEvent, wire.RemovalEvent, wire.ValuesEvent, wire.RunEvent)


@dataclass
class RunRecord:
    """What the world and the robots published in a run, as a recording holds it (decoded, in recorded order)."""
    namespace: str = wire.DEFAULT_NAMESPACE
    events: list = field(default_factory=list)       # the world's events (EVENT_TYPES)
    statuses: list = field(default_factory=list)     # every robot's AgentStatus, one per decision
    states: list = field(default_factory=list)       # WorldState ground truth (only when asked for)
    config: wire.WorldConfig | None = None           # the world's answer on <ns>/world/config
    wall_seconds: float | None = None                # from the world's last Progress report
    rejected: int = 0                                # payloads that did not decode: counted and dropped

    @property
    def joins(self) -> list[tuple[float, str]]:
        return [(e.stamp_ns / NS_PER_S, e.robot_id) for e in self.events if isinstance(e, wire.JoinEvent)]

    @property
    def removals(self) -> list[tuple[float, str, str]]:
        return [(e.stamp_ns / NS_PER_S, e.robot_id, e.reason) for e in self.events
                if isinstance(e, wire.RemovalEvent)]

    @property
    def robots(self) -> list[str]:
        """Robot ids in the order they first joined."""
        return list(dict.fromkeys(robot for _, robot in self.joins))

    @property
    def seed(self) -> int | None:
        return next((e.seed for e in self.events if isinstance(e, wire.RunEvent) and e.phase == "start"), None)

    @property
    def finished(self) -> bool:
        return any(isinstance(e, wire.RunEvent) and e.phase == "finish" for e in self.events)

    def scenario(self):
        """(the recorded world's Scenario, True), or (the default Scenario, False) without a usable config."""
        from world.protocol.scenario import Scenario, ScenarioError, from_dict

        if self.config is not None:
            try:
                return from_dict(self.config.scenario), True
            except ScenarioError:
                pass
        return Scenario(), False

    @property
    def initial_values(self) -> tuple[float, ...] | None:
        first = next((e for e in self.events if isinstance(e, wire.ValuesEvent)), None)
        if first is not None:
            return tuple(first.values)
        return None if self.config is None else tuple(self.config.values)


class RunReader:
    """Collects a RunRecord from (topic, payload) pairs; the caller chooses how to walk the file.

    `wants(topic)` says which topics it decodes, so an indexed reader can skip the rest. World states (the
    largest part after sensor data) are decoded only when `states` is set, statuses only when `statuses` is.
    """

    def __init__(self, namespace: str = wire.DEFAULT_NAMESPACE, states: bool = False, statuses: bool = True):
        keys = wire.Keys(namespace)
        self.record = RunRecord(namespace)
        self.event_prefix = keys.ns + "/world/event/"
        self.status_prefix = keys.ns + "/robot/"
        self.config_key, self.progress_key, self.state_key = keys.config, keys.progress, keys.state
        self.with_states, self.with_statuses = states, statuses

    def wants(self, topic: str) -> bool:
        return (topic.startswith(self.event_prefix) or topic in (self.config_key, self.progress_key)
                or (self.with_states and topic == self.state_key)
                or (self.with_statuses and topic.startswith(self.status_prefix) and topic.endswith("/status")))

    def add(self, topic: str, payload: bytes) -> None:
        if not self.wants(topic):
            return
        record = self.record
        try:
            if topic.startswith(self.event_prefix):
                msg = wire.decode(payload)
                if isinstance(msg, EVENT_TYPES):
                    record.events.append(msg)
            elif topic == self.state_key:
                record.states.append(wire.decode(payload, wire.WorldState))
            elif topic == self.progress_key:
                record.wall_seconds = wire.decode(payload, wire.Progress).wall_seconds
            elif topic == self.config_key:
                if record.config is None:   # the first answer describes the arena
                    record.config = wire.decode(payload, wire.WorldConfig)
            else:
                record.statuses.append(wire.decode(payload, wire.AgentStatus))
        except wire.ProtocolError:
            record.rejected += 1


def read_run(path, states: bool = False) -> RunRecord:
    """The events, statuses, config (and with `states` the world states) of a recording.

    Raises RecordingError for what is not a vchain recording (missing, empty, not MCAP, another program's);
    a truncated one yields what it holds up to the break, with a TruncatedRecordingWarning.
    """
    from tools.recorder import check_vchain_recording, read_recording

    metadata = check_vchain_recording(path)
    reader = RunReader(metadata.get("namespace", wire.DEFAULT_NAMESPACE), states=states)
    for topic, _, payload in read_recording(path):
        if reader.wants(topic):
            reader.add(topic, payload)
    return reader.record


def read_events(path) -> list:
    """The world's events in a recording, decoded, in recorded order (see read_run)."""
    return read_run(path).events


def circuits_of_targets(record: RunRecord) -> dict[int, int]:
    """Beacon id -> circuit, from the recorded world's beacons and, for a recording without config, its arrivals."""
    scenario, _ = record.scenario()
    circuits = {b.id: b.circuit for b in scenario.beacons}
    circuits.update({e.target: e.circuit for e in record.events if isinstance(e, wire.ArrivalEvent)})
    return circuits


# ---------------------------------------------------------------- avoidances per traversal
def traversal_interference(statuses, circuit_of_target: dict[int, int], start_s: float = 0.0,
                           end_s: float | None = None) -> dict[int, tuple[int, int]]:
    """Circuit -> (avoidances, traversals) over the traversals that ended within [start_s, end_s].

    The definition of tools/calibrate.py's i(n, m), for robots that change circuits: a robot publishes an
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


# ---------------------------------------------------------------- vacancy chains
# A switch of circuit counts as a move only when the robot then reaches MIN_STAY targets in a row on the new
# circuit. Why 3: with the paper's epsilon 0.1 and two applicable actions, a decision goes against the greedy
# policy with p = 0.05, and the greedy choice after an off-policy one leads back to the robot's own circuit (the
# state is only "carrying"); k consecutive targets on the other circuit by exploration alone need k off-policy
# decisions in a row, p = 0.05^k. k = 2 would still let about 1.5 false moves an hour through in a six-robot run
# (about 100 decisions per robot and hour); k = 3 about 0.08, while a real move is confirmed within about three
# legs (2 minutes at the paper's 36 s per traversal).
# A robot that alternates circuits leg by leg (the source of one, the sink of the other: a greedy policy can do
# that) serves neither. One that has reached 2 * MIN_STAY targets without MIN_STAY in a row on one circuit is
# counted as on circuit MIXED from then on, so that settling later on one circuit is a move (from MIXED). A robot
# that already serves a circuit and then alternates keeps that circuit until it serves another one.
MIN_STAY = 3
MIXED = 0   # the "circuit" of a robot whose targets alternate between circuits


@dataclass(frozen=True)
class Move:
    t: float              # simulated s of its first target on the new circuit (when its h:l state changed)
    robot: str
    origin: int           # circuit it served before (MIXED: its targets had alternated between circuits)
    to: int
    confirmed_s: float    # when it reached its MIN_STAY-th target in a row there
    direction: str        # "low->high", "high->low" (by the values at time t), or "" with equal values

    def to_json(self) -> dict:
        return {"t": self.t, "robot": self.robot, "from": self.origin, "to": self.to,
                "confirmed_s": self.confirmed_s, "direction": self.direction}


@dataclass
class Disruption:
    """A breakdown (removal), a join after the start, or a value change; with the moves that followed it."""
    t: float
    kind: str                      # "removal", "join", "values"
    robot: str | None = None       # who was removed or joined
    detail: str = ""               # the removal's reason, or the new values
    circuit: int | None = None     # a removed robot's circuit (of its last target): where the vacancy opened
    high: int = 1                  # the high-value circuit after the disruption
    state_before: str | None = None   # h:l just before and just after it (None: some robot had no target yet)
    state_after: str | None = None
    state_at_end: str | None = None   # at the end of its window
    window_end: float | None = None   # simulated s: the next disruption, the window's end or the last event
    moves: list[Move] = field(default_factory=list)

    def to_json(self) -> dict:
        return {"t": self.t, "kind": self.kind, "robot": self.robot, "detail": self.detail,
                "circuit": self.circuit, "high": self.high, "state_before": self.state_before,
                "state_after": self.state_after, "state_at_end": self.state_at_end,
                "window_end": self.window_end, "moves": [m.to_json() for m in self.moves]}


@dataclass
class ChainReport:
    disruptions: list[Disruption] = field(default_factory=list)
    other_moves: list[Move] = field(default_factory=list)   # before the first disruption or outside any window
    min_stay: int = MIN_STAY
    window_s: float | None = None

    def to_json(self) -> dict:
        return {"min_stay": self.min_stay, "window_s": self.window_s,
                "disruptions": [d.to_json() for d in self.disruptions],
                "other_moves": [m.to_json() for m in self.other_moves]}


@dataclass
class _Serving:
    """One robot's circuit as the move filter sees it."""
    circuit: int | None = None        # the circuit it serves (confirmed); None until its first streak
    streak_circuit: int | None = None
    streak: int = 0
    streak_start: float = 0.0
    streak_high: int = 1              # the high-value circuit when the streak started
    arrivals: int = 0


def _direction(origin: int, to: int, high: int, values: tuple[float, ...] | None) -> str:
    if not values or len(set(values)) == 1:
        return ""
    source = "mixed" if origin == MIXED else "high" if origin == high else "low"
    return f"{source}->{'high' if to == high else 'low'}"


class _ChainTracker:
    """Walks the events in time order: the last targets, the move filter and the disruptions."""

    def __init__(self, min_stay: int, window_s: float | None):
        self.min_stay, self.window_s = min_stay, window_s
        self.present: set[str] = set()
        self.last_circuit: dict[str, int] = {}
        self.serving: dict[str, _Serving] = {}
        self.values: tuple[float, ...] | None = None
        self.start_ns: int | None = None
        self.disruptions: list[Disruption] = []
        self.moves: list[Move] = []

    def state(self) -> str | None:
        return hl_state([self.last_circuit.get(r) for r in self.present], high_circuit(self.values))

    def close_windows(self, t: float) -> None:
        """Fix the state at the end of the open window once time passes it (the next event is later)."""
        d = self.disruptions[-1] if self.disruptions else None
        if d is not None and d.state_at_end is None and d.window_end is not None and t > d.window_end:
            d.state_at_end = self.state() or "unassigned"

    def disrupt(self, t: float, kind: str, **details) -> Disruption:
        if self.disruptions and self.disruptions[-1].state_at_end is None:
            previous = self.disruptions[-1]
            previous.state_at_end = self.state() or "unassigned"
            if previous.window_end is None or previous.window_end > t:
                previous.window_end = t
        d = Disruption(t, kind, state_before=self.state(), **details)
        d.window_end = None if self.window_s is None else t + self.window_s
        self.disruptions.append(d)
        return d

    def handle(self, e) -> None:
        t = e.stamp_ns / NS_PER_S
        if self.start_ns is None:
            self.start_ns = e.stamp_ns
        self.close_windows(t)
        if isinstance(e, wire.ArrivalEvent):
            self.last_circuit[e.robot_id] = e.circuit
            self.arrive(e.robot_id, e.circuit, t)
            return
        if isinstance(e, wire.ValuesEvent):
            values, d = tuple(e.values), None
            if self.values is not None and values != self.values:
                d = self.disrupt(t, "values", detail=", ".join(f"{v:g}" for v in values), high=high_circuit(values))
            self.values = values
            if d is not None:
                d.state_after = self.state()   # the same split reads differently now
            return
        if isinstance(e, wire.RunEvent):
            return
        late = e.stamp_ns > self.start_ns   # joins at the start form the group; later ones change it
        robot = e.robot_id
        d = None
        if isinstance(e, wire.RemovalEvent):
            d = self.disrupt(t, "removal", robot=robot, detail=e.reason, circuit=self.last_circuit.get(robot),
                             high=high_circuit(self.values))
            self.present.discard(robot)
        elif isinstance(e, wire.JoinEvent):
            if late:
                d = self.disrupt(t, "join", robot=robot, high=high_circuit(self.values))
            self.present.add(robot)
        self.last_circuit.pop(robot, None)
        self.serving.pop(robot, None)   # a new agent under an old id: its first circuit is no move
        if d is not None:
            d.state_after = self.state()

    def arrive(self, robot: str, circuit: int, t: float) -> None:
        s = self.serving.setdefault(robot, _Serving())
        if circuit != s.streak_circuit:
            s.streak_circuit, s.streak, s.streak_start, s.streak_high = circuit, 0, t, high_circuit(self.values)
        s.streak += 1
        s.arrivals += 1
        if s.streak != self.min_stay or circuit == s.circuit:
            if s.circuit is None and s.arrivals >= 2 * self.min_stay:
                s.circuit = MIXED   # never settled since it joined: settling later is a move
            return
        if s.circuit is not None:
            self.moves.append(Move(s.streak_start, robot, s.circuit, circuit, t,
                                   _direction(s.circuit, circuit, s.streak_high, self.values)))
        s.circuit = circuit

    def finish(self, last_s: float | None) -> None:
        d = self.disruptions[-1] if self.disruptions else None
        if d is not None and d.state_at_end is None:
            d.state_at_end = self.state() or "unassigned"
            if d.window_end is None or (last_s is not None and d.window_end > last_s):
                d.window_end = last_s


def vacancy_chain_moves(events, min_stay: int = MIN_STAY, window_s: float | None = None) -> ChainReport:
    """The disruptions of a run (removals, later joins, value changes) with the moves that followed each.

    `events` are the world's events in time order. A robot's circuit is that of its last target (the paper's h:l
    state); a switch is a move once the robot has reached `min_stay` targets in a row on the new circuit (see
    MIN_STAY), timed at its first target there. A move belongs to the last disruption at or before its time,
    within `window_s` of it (None: until the next disruption): the vacancy chain of that disruption, in time
    order. Moves before the first disruption (the initial convergence) or outside every window are other_moves.
    """
    if min_stay < 1:
        raise ValueError(f"min_stay must be at least 1, got {min_stay}")
    tracker = _ChainTracker(min_stay, window_s)
    last_s = None
    for e in events:
        tracker.handle(e)
        last_s = e.stamp_ns / NS_PER_S
    tracker.finish(last_s)
    report = ChainReport(tracker.disruptions, [], min_stay, window_s)
    for move in sorted(tracker.moves, key=lambda m: (m.t, m.robot)):
        owner = next((d for d in reversed(report.disruptions) if d.t <= move.t), None)
        if owner is not None and (owner.window_end is None or move.t <= owner.window_end):
            owner.moves.append(move)
        else:
            report.other_moves.append(move)
    return report


# ---------------------------------------------------------------- the whole analysis
@dataclass
class Analysis:
    summary: Summary
    interference: dict[int, tuple[int, int]]     # circuit -> (avoidances, traversals)
    chains: ChainReport

    def interference_per_traversal(self) -> dict[int, float | None]:
        return {c: (a / n if n else None) for c, (a, n) in self.interference.items()}

    def to_json(self) -> dict:
        out = self.summary.to_json()
        ratio = self.interference_per_traversal()
        out["interference"] = {str(c): {"avoidances": a, "traversals": n, "per_traversal": ratio[c]}
                               for c, (a, n) in self.interference.items()}
        out["chains"] = self.chains.to_json()
        return out


def analyze(record: RunRecord, start_s: float = 0.0, end_s: float | None = None, min_stay: int = MIN_STAY,
            window_s: float | None = None, bin_s: float = 300.0) -> Analysis:
    """Everything `vchain analyze` reports, from a RunRecord. The window [start_s, end_s] limits the summary,
    the traversals counted and the disruptions listed; moves are judged over the whole run."""
    chains = vacancy_chain_moves(record.events, min_stay, window_s)
    chains.disruptions = [d for d in chains.disruptions if d.t >= start_s and (end_s is None or d.t <= end_s)]
    chains.other_moves = [m for m in chains.other_moves if m.t >= start_s and (end_s is None or m.t <= end_s)]
    interference = traversal_interference(record.statuses, circuits_of_targets(record), start_s, end_s)
    return Analysis(summarize(record.events, start_s, end_s, bin_s), interference, chains)


def _rank(circuit: int | None, high: int) -> str:
    return "" if circuit is None else "high" if circuit == high else "low"


def format_disruption(d: Disruption) -> str:
    if d.kind == "removal":
        where = ("" if d.circuit is None else
                 f", its last target on circuit {d.circuit} ({_rank(d.circuit, d.high)}-value)")
        head = f"{d.robot} removed at {d.t:.1f} s ({d.detail}){where}"
    elif d.kind == "join":
        head = f"{d.robot} joined at {d.t:.1f} s"
    else:
        head = f"values changed at {d.t:.1f} s to {d.detail}: circuit {d.high} is now the high-value one"
    return f"{head}; state {d.state_before or 'unassigned'} -> {d.state_after or 'unassigned'}"


def format_move(m: Move, since: float | None) -> str:
    delay = "" if since is None else f" (+{m.t - since:.1f} s)"
    direction = f" ({m.direction})" if m.direction else ""
    origin = "alternating circuits" if m.origin == MIXED else f"circuit {m.origin}"
    return (f"{m.robot} moved {origin} -> circuit {m.to}{direction} at {m.t:.1f} s{delay}, "
            f"confirmed at {m.confirmed_s:.1f} s")


def format_chains(report: ChainReport, joins: list[tuple[float, str]]) -> list[str]:
    window = "until the next disruption" if report.window_s is None else \
        f"for {report.window_s:g} s or until the next disruption"
    lines = [f"breakdowns, joins, value changes and the vacancy-chain moves after each (a move: a robot's last "
             f"target changes circuit and it reaches {report.min_stay} targets in a row there; counted {window})"]
    start = [r for t, r in joins if joins and t == joins[0][0]]
    if start:
        lines.append(f"  {len(start)} robots joined at {joins[0][0]:.1f} s: {', '.join(start)}")
    for d in report.disruptions:
        lines.append("  " + format_disruption(d))
        for k, m in enumerate(d.moves):
            lines.append(f"    {'then ' if k else ''}{format_move(m, d.t)}")
        end = f"{d.window_end:.1f} s" if d.window_end is not None else "the end"
        lines.append(f"    {'no moves' if not d.moves else f'{len(d.moves)} move(s)'} up to {end}; "
                     f"state there {d.state_at_end}")
    if not report.disruptions:
        lines.append("  no breakdown, later join or value change")
    if report.other_moves:
        lines.append(f"  moves not after a disruption (initial convergence, exploration that lasted): "
                     f"{len(report.other_moves)}")
        lines += [f"    {format_move(m, None)}" for m in report.other_moves]
    return lines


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
    return "\n".join(lines)


# ---------------------------------------------------------------- command line
DESCRIPTION = (
    "Summarise a recording: the share of time in each h:l state (h robots whose last target was on the "
    "high-value circuit), deliveries and pick-ups per circuit, group performance (deliveries weighted 10 high, "
    "1 low), avoidances per traversal per circuit (from the robots' statuses), each breakdown (removal), "
    "later join and value change with its time, and the vacancy-chain moves that followed each: which robot "
    "moved from which circuit to which, and when. A truncated recording (recorder killed) is read up to the "
    "break, with a one-line warning.")


def add_arguments(parser) -> None:
    from tools.cli import positive_float, positive_int

    parser.add_argument("recording", type=Path, help="the .mcap recording")
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")
    parser.add_argument("--start", type=float, default=0.0, metavar="SECONDS",
                        help="analyse from this simulated second (default: 0)")
    parser.add_argument("--end", type=float, default=None, metavar="SECONDS",
                        help="analyse up to this simulated second (default: the end)")
    parser.add_argument("--min-stay", type=positive_int, default=MIN_STAY, metavar="K",
                        help="a change of circuit is a move once the robot reaches K targets in a row on the new "
                             "circuit; fewer are exploration (default: %(default)s)")
    parser.add_argument("--chain-window", type=positive_float, default=None, metavar="SECONDS",
                        help="moves belong to a disruption for at most this long after it (default: until the "
                             "next disruption)")


def cmd_analyze(args) -> int:
    from tools.cli import UsageError
    from tools.info import truncation_reported
    from tools.recorder import RecordingError

    if args.end is not None and args.end <= args.start:
        raise UsageError(f"--end {args.end:g} must come after --start {args.start:g}")
    try:
        with truncation_reported("vchain analyze"):   # a cut file: one warning line, then its summary
            record = read_run(args.recording)
    except RecordingError as exc:
        raise UsageError(str(exc)) from None
    result = analyze(record, args.start, args.end, args.min_stay, args.chain_window)
    print(json.dumps(result.to_json(), indent=1) if args.json else format_analysis(result))
    return 0
