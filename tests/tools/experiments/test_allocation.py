"""The best static allocation over K circuits (tools.experiments.allocation.best_static_over): hand-made tables
whose best is known by hand, the analysis's weights, and properties of the exhaustive search."""
from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tools.analysis.states import PERFORMANCE_WEIGHTS, summarize
from tools.experiments.allocation import best_static, best_static_over, circuit_weights, state_mix
from world.protocol.messages import ArrivalEvent, JoinEvent, RunEvent, ValuesEvent

THREE = (17.0, 15.5, 14.0)
# Concave rows: each added robot brings less. Marginal gains 2, 1.5, .5, .2, .1, 0 on circuit 1;
# 1.8, 1.2, .6, .2, .1, 0 on circuit 2; 1.7, 1.1, .5, .2, .1, 0 on circuit 3.
HAND_MADE = {1: {1: 2.0, 2: 3.5, 3: 4.0, 4: 4.2, 5: 4.3, 6: 4.3},
             2: {1: 1.8, 2: 3.0, 3: 3.6, 4: 3.8, 5: 3.9, 6: 3.9},
             3: {1: 1.7, 2: 2.8, 3: 3.3, 4: 3.5, 5: 3.6, 6: 3.6}}


def test_the_best_of_six_over_three_circuits_is_not_the_even_split():
    best = best_static_over(HAND_MADE, 6, THREE)
    # 10 c(1, h) + c(2, m) + c(3, l): 2:2:2 -> 35 + 3.0 + 2.8 = 40.8; 3:2:1 -> 44.7; 5:1:0 -> 44.8;
    # 4:2:0 -> 45.0; 4:1:1 -> 42 + 1.8 + 1.7 = 45.5, the best
    assert best["best"] == "4:1:1" and best["performance"] == pytest.approx(45.5)
    by_state = {c["state"]: c["performance"] for c in best["candidates"]}
    assert by_state["2:2:2"] == pytest.approx(40.8) and by_state["4:2:0"] == pytest.approx(45.0)
    assert len(best["candidates"]) == math.comb(6 + 2, 2) == 28 and best["missing"] == []
    assert best["order"] == [1, 2, 3] and best["weights"] == [10.0, 1.0, 1.0]
    assert by_hand_best(HAND_MADE, 6) == "4:1:1"


def test_with_equal_weights_the_even_split_wins():
    # the six largest marginal gains: 2, 1.8, 1.7, 1.5, 1.2, 1.1 -> two robots on each circuit, 3.5 + 3.0 + 2.8
    best = best_static_over(HAND_MADE, 6, THREE, weights=(1.0, 1.0, 1.0))
    assert best["best"] == "2:2:2" and best["performance"] == pytest.approx(9.3)


def test_counts_follow_the_circuit_values_not_the_circuit_numbers():
    # the same rows, circuit 2 now the most valuable and circuit 1 the least
    moved = {2: HAND_MADE[1], 3: HAND_MADE[2], 1: HAND_MADE[3]}
    best = best_static_over(moved, 6, (14.0, 17.0, 15.5))
    assert best["order"] == [2, 3, 1] and best["best"] == "4:1:1" and best["performance"] == pytest.approx(45.5)


def test_allocations_without_data_are_skipped_and_listed():
    gaps = {1: {1: 2.0, 2: 3.5, 3: 4.0}, 2: dict(HAND_MADE[2]), 3: dict(HAND_MADE[3])}
    best = best_static_over(gaps, 6, THREE)
    assert {"4:1:1", "4:2:0", "5:1:0", "6:0:0"} <= set(best["missing"])
    # of h <= 3: 3:2:1 -> 40 + 3.0 + 1.7 = 44.7 beats 3:1:2 -> 44.6 and 3:3:0 -> 43.6
    assert best["best"] == "3:2:1" and best["performance"] == pytest.approx(44.7)
    assert by_hand_best(gaps, 6) == "3:2:1"
    nothing = best_static_over({1: {}, 2: {}, 3: {}}, 3, THREE)
    assert nothing["best"] is None and nothing["performance"] is None and len(nothing["missing"]) == 10


def by_hand_best(c, robots):
    """Every (h, m, l) in nested loops, ties to fewer on the more valuable circuits: the search written out."""
    best = None
    for h in range(robots + 1):
        for m in range(robots - h + 1):
            counts = (h, m, robots - h - m)
            rates = [c[n].get(k, 0.0 if k == 0 else None) for n, k in zip((1, 2, 3), counts)]
            if None in rates:
                continue
            score = (10 * rates[0] + rates[1] + rates[2], *(-k for k in counts))
            if best is None or score > best[0]:
                best = (score, ":".join(map(str, counts)))
    return best[1]


def test_the_weights_are_the_analysis_s():
    # a run's weighted deliveries per minute, as vchain analyze counts them, for one delivery a minute on each
    events = [RunEvent(0, "start", ("r0", "r1", "r2"), 0), ValuesEvent(0, THREE)]
    events += [JoinEvent(0, r, (0.0, 0.0, 0.0)) for r in ("r0", "r1", "r2")]
    s = 1_000_000_000
    for minute in range(1, 11):
        events += [ArrivalEvent(minute * 60 * s, f"r{n - 1}", 2 * n - 1, n, True, THREE[n - 1]) for n in (1, 2, 3)]
    summary = summarize(events)
    c = {n: {1: 1.0} for n in (1, 2, 3)}
    best = best_static_over(c, 3, THREE)
    assert best["best"] == "1:1:1" and best["performance"] == pytest.approx(summary.performance_per_min)
    assert circuit_weights(THREE) == (PERFORMANCE_WEIGHTS[0], PERFORMANCE_WEIGHTS[1], PERFORMANCE_WEIGHTS[1])


def test_bad_weights_and_no_values_are_errors():
    with pytest.raises(ValueError, match="2 weights for 3 circuits"):
        best_static_over(HAND_MADE, 6, THREE, weights=(10.0, 1.0))
    with pytest.raises(ValueError, match="no circuit values"):
        best_static_over(HAND_MADE, 6, ())


# ---------------------------------------------------------------- properties
rates = st.floats(min_value=0.0, max_value=10.0, allow_nan=False)


@st.composite
def tables(draw, circuits: int, robots: int):
    """A c table with some cells left out."""
    return {n: {m: draw(rates) for m in range(1, robots + 1) if draw(st.booleans()) or m == 1}
            for n in range(1, circuits + 1)}


@settings(max_examples=60, deadline=None)
@given(data=st.data(), circuits=st.integers(2, 4), robots=st.integers(0, 7))
def test_the_search_is_exhaustive_and_its_best_beats_every_candidate(data, circuits, robots):
    c = data.draw(tables(circuits, robots), label="c")
    values = tuple(data.draw(st.lists(st.floats(1.0, 20.0), min_size=circuits, max_size=circuits), label="values"))
    found = best_static_over(c, robots, values)
    states = [r["state"] for r in found["candidates"]] + found["missing"]
    assert len(states) == len(set(states)) == math.comb(robots + circuits - 1, circuits - 1)
    assert all(sum(map(int, s.split(":"))) == robots and s.count(":") == circuits - 1 for s in states)
    for r in found["candidates"]:
        expected = sum(w * c.get(n, {}).get(m, 0.0) for w, n, m in zip(found["weights"], found["order"], r["counts"]))
        assert r["performance"] == pytest.approx(expected)
        assert found["performance"] >= r["performance"]
    assert (found["best"] is None) == (not found["candidates"])


@settings(max_examples=60, deadline=None)
@given(data=st.data(), robots=st.integers(0, 8))
def test_on_two_circuits_it_is_best_static(data, robots):
    c = data.draw(tables(2, robots), label="c")
    two, over = best_static(c, robots, high=1, low=2), best_static_over(c, robots, (17.0, 14.0))
    assert (over["best"], over["performance"], over["missing"]) == (two["best"], two["performance"], two["missing"])
    assert [r["state"] for r in over["candidates"]] == [f"{r['h']}:{r['l']}" for r in two["candidates"]]


def test_a_state_mix_is_the_share_weighted_score_of_its_allocations():
    # 4:1:1 scores 45.5 and 2:2:2 40.8 (above): three quarters of the time in the first -> 44.325
    mix = state_mix(HAND_MADE, {"4:1:1": 75.0, "2:2:2": 25.0}, THREE)
    assert mix["performance"] == pytest.approx(0.75 * 45.5 + 0.25 * 40.8) and mix["uncovered"] == 0.0
    # two circuits, 10 c(1, h) + c(2, l): 3:2 -> 40 + 3.0 = 43.0; 2:3 -> 35 + 3.6 = 38.6
    two = {1: HAND_MADE[1], 2: HAND_MADE[2]}
    assert state_mix(two, {"3:2": 1, "2:3": 1}, (17.0, 14.0))["performance"] == pytest.approx((43.0 + 38.6) / 2)


def test_a_state_mix_leaves_out_the_states_without_rates_and_says_how_much():
    two = {1: {1: 2.0, 2: 3.5}, 2: {1: 1.8, 2: 3.0, 3: 3.6, 4: 3.8}}
    mix = state_mix(two, {"2:2": 60.0, "4:0": 30.0, "0:4": 10.0}, (17.0, 14.0))
    # 4:0 needs c(1, 4), which the table lacks; 2:2 -> 38.0, 0:4 -> 3.8
    assert mix["performance"] == pytest.approx((60 * 38.0 + 10 * 3.8) / 70) and mix["uncovered"] == pytest.approx(0.3)
