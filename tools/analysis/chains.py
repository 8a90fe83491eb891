"""Vacancy chains: the disruptions of a run (breakdowns, later joins, value changes) and the moves after each."""
from __future__ import annotations

from dataclasses import dataclass, field

from tools.analysis.states import NS_PER_S, composition_state, high_circuit, value_order, value_rank
from world import protocol as wire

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

    def every_move(self) -> list[Move]:
        """Every move of the run, after a disruption or not, in time order."""
        return sorted([m for d in self.disruptions for m in d.moves] + self.other_moves, key=lambda m: m.t)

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
    source = "mixed" if origin == MIXED else value_rank(origin, values)
    return f"{source}->{value_rank(to, values)}"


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
        order = value_order(self.values or (), max(2, len(self.values or ())))
        return composition_state([self.last_circuit.get(r) for r in self.present], order)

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
