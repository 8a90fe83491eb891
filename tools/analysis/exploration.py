"""The exploration clock: how long a learner needs, at the paper's alpha and epsilon, to notice that a vacancy pays.

With the carrying bit as its state, a robot compares two action values at each decision (docs/sensitivity.md).
After a breakdown, the value of a change of circuit that a low-value robot holds was last updated when the
high-value circuit was full. It moves only through exploration: each explored change leg moves the estimate a
fraction alpha of the way to the new leg's reward, so the gap to its own leg's value, m_old before the breakdown
(< 0: it stayed) and m_new after it (> 0: the change now pays), closes as

    gap(k) = m_new + (m_old - m_new) * (1 - alpha) ** k

after k explored change legs, and crosses zero at k* = ln((m_new - m_old) / m_new) / -ln(1 - alpha). The
explored change legs come at epsilon / 2 of the robot's empty decisions (one of the two applicable actions is
picked at random). This module counts a trial's decisions and all its changes of circuit; the measured share of
changes is about twice epsilon / 2, because greedy changes (robots whose values already favour the other circuit)
add about as many again, so the explored rate is epsilon / 2 of the decisions, not the changes counted. k* over
that rate is the clock: the mean-free estimate of how many hours a vacancy stays open, before noise spreads it.
"""
from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import dataclass

from tools.analysis.states import NS_PER_S
from world import protocol as wire

# A robot serving a circuit delivers there about once a minute; a gap of more than ten minutes between two of its
# deliveries on the low-value circuit means it served another circuit in between, and that time is not counted.
MAX_GAP_S = 600.0


def samples_to_cross(m_old: float, m_new: float, alpha: float) -> float:
    """Explored change legs until a stale value, m_old below the own leg's, rises above it, now m_new above it
    (inf when the change does not pay, m_new <= 0)."""
    if not 0 < alpha < 1:
        raise ValueError("alpha must be in (0, 1)")
    if m_new <= 0:
        return math.inf
    if m_old >= 0:
        return 0.0
    return math.log((m_new - m_old) / m_new) / -math.log(1 - alpha)


def margin_needed(m_old: float, alpha: float, samples: float) -> float:
    """The margin m_new a change must pay for a stale value m_old < 0 to cross within `samples` explored legs."""
    if samples <= 0:
        return math.inf
    keep = (1 - alpha) ** samples            # the share of the old gap left after that many samples
    return -m_old * keep / (1 - keep)


@dataclass(frozen=True)
class Exploration:
    """Empty decisions taken just after a delivery on the low-value circuit, and how many went to the other."""
    decisions: int
    changes: int
    robot_hours: float        # summed over robots, within the window

    @property
    def change_share(self) -> float | None:
        return self.changes / self.decisions if self.decisions else None

    @property
    def changes_per_hour(self) -> float | None:
        """Change legs sampled per robot and hour while at the low-value circuit's sink."""
        return self.changes / self.robot_hours if self.robot_hours else None


def change_sampling(events, low_circuit: int, start_s: float = 0.0, end_s: float | None = None) -> Exploration:
    """Count, per robot, the decisions after each delivery on `low_circuit` within [start_s, end_s], and how many
    led to a source of another circuit. Robot-hours sum the gaps between a robot's consecutive deliveries there,
    up to MAX_GAP_S, so the time a robot spends serving another circuit does not count."""
    start_ns, end_ns = int(start_s * NS_PER_S), None if end_s is None else int(end_s * NS_PER_S)
    arrivals: dict[str, list[wire.ArrivalEvent]] = defaultdict(list)
    for e in events:
        if isinstance(e, wire.ArrivalEvent) and e.stamp_ns >= start_ns and (end_ns is None or e.stamp_ns <= end_ns):
            arrivals[e.robot_id].append(e)
    decisions = changes = 0
    robot_ns = 0
    for legs in arrivals.values():
        after_low = [(a, b) for a, b in zip(legs, legs[1:]) if a.delivery and a.circuit == low_circuit]
        decisions += len(after_low)
        changes += sum(1 for _, b in after_low if b.circuit != low_circuit)
        stamps = [a.stamp_ns for a, _ in after_low]
        robot_ns += sum(gap for gap in (b - a for a, b in zip(stamps, stamps[1:])) if gap <= MAX_GAP_S * NS_PER_S)
    return Exploration(decisions, changes, robot_ns / NS_PER_S / 3600)
