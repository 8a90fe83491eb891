"""The exploration clock: explored change legs needed to cross, and change sampling counted from arrival events."""
from __future__ import annotations

import math

import pytest

from tools.analysis.exploration import MAX_GAP_S, change_sampling, margin_needed, samples_to_cross
from world import protocol as wire

S = 1_000_000_000


def arrival(t: float, robot: str, circuit: int, delivery: bool) -> wire.ArrivalEvent:
    target = 2 * (circuit - 1) + int(delivery)
    return wire.ArrivalEvent(int(t * S), robot, target, circuit, delivery, 14.0)


def test_samples_to_cross_matches_the_update_rule_step_by_step():
    alpha, m_old, m_new = 0.1, -0.96, 0.87
    k = samples_to_cross(m_old, m_new, alpha)
    assert k == pytest.approx(7.06, abs=0.01)
    gap = m_old
    for _ in range(math.ceil(k)):
        gap += alpha * (m_new - gap)     # each explored leg moves the estimate alpha of the way
    assert gap > 0
    gap = m_old
    for _ in range(math.floor(k)):
        gap += alpha * (m_new - gap)
    assert gap < 0


def test_samples_to_cross_edges_and_margin_needed_inverts_it():
    assert samples_to_cross(-1.0, 0.0, 0.1) == math.inf
    assert samples_to_cross(0.5, 0.2, 0.1) == 0.0
    assert samples_to_cross(-0.96, 0.87, 0.2) < samples_to_cross(-0.96, 0.87, 0.1)
    with pytest.raises(ValueError):
        samples_to_cross(-1.0, 1.0, 1.0)
    m = margin_needed(-0.96, 0.1, 3.0)
    assert samples_to_cross(-0.96, m, 0.1) == pytest.approx(3.0)


def test_change_sampling_counts_decisions_after_low_deliveries_by_hand():
    events = [
        arrival(0, "r0", 2, False), arrival(60, "r0", 2, True),       # a low delivery: a decision
        arrival(90, "r0", 2, False), arrival(120, "r0", 2, True),     # it stayed; another decision
        arrival(150, "r0", 1, False), arrival(200, "r0", 1, True),    # it changed to circuit 1
        arrival(2000, "r0", 2, False), arrival(2060, "r0", 2, True),  # back, 1940 s after its last low delivery
        arrival(2100, "r0", 2, False),                                 # stayed
        arrival(30, "r1", 1, True), arrival(50, "r1", 1, False),      # a high delivery: not counted
        wire.ValuesEvent(int(100 * S), (17.0, 14.0)),
    ]
    ex = change_sampling(events, low_circuit=2)
    assert (ex.decisions, ex.changes) == (3, 1)
    assert ex.change_share == pytest.approx(1 / 3)
    # Robot time: 60 s between the first two low deliveries; the 1940 s gap exceeds MAX_GAP_S and is not counted.
    assert 1940 > MAX_GAP_S
    assert ex.robot_hours == pytest.approx(60 / 3600)
    assert ex.changes_per_hour == pytest.approx(60.0)
    late = change_sampling(events, low_circuit=2, start_s=1000)
    assert (late.decisions, late.changes, late.robot_hours) == (1, 0, 0.0)
    assert late.changes_per_hour is None
    assert change_sampling([], low_circuit=2).change_share is None
