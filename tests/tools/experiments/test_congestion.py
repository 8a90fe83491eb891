"""The abstract congestion model: its legs, its trials' result shape, and the paper's learners inside it."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from tools.experiments.congestion import CongestionWorld, ModelTrial, phase_trials, run_model_trial
from tools.experiments.stats import claims_for, performance, shares


def trial(group: str, robots: int, hours: float, seed: int = 1, **kw) -> ModelTrial:
    return ModelTrial("initial", group, 0, seed, tuple(f"r{i}" for i in range(robots)), hours * 3600.0,
                      stable_start=hours * 900.0, early_s=1800.0, bin_s=300.0, **kw)


def test_a_static_circuit_delivers_at_the_rate_its_leg_times_give():
    world = CongestionWorld(avoidance_s=3.0)   # three robots a circuit: 4 avoidances, 24 + 4 x 3 = 36 s a leg
    result = run_model_trial(trial("static", 6, 10.0, circuits=(1, 1, 1, 2, 2, 2)), world)
    minutes = result["stable"]["duration_s"] / 60.0
    per_circuit = [result["stable"]["deliveries"][str(c)] / minutes for c in (1, 2)]
    assert per_circuit == pytest.approx([3 * 60.0 / 36.0 / 2] * 2, rel=0.05)
    assert shares(result)["3:3"] == pytest.approx(100.0)


def test_a_costlier_avoidance_makes_the_third_robot_worth_less():
    def rate(world, high):
        r = run_model_trial(trial("static", 5, 10.0, circuits=(1,) * high + (2,) * (5 - high)), world)
        return r["stable"]["deliveries"]["1"]
    cheap, dear = CongestionWorld(avoidance_s=1.0), CongestionWorld(avoidance_s=6.0)
    assert rate(cheap, 3) / rate(cheap, 2) > rate(dear, 3) / rate(dear, 2) + 0.2


def test_a_change_leg_costs_what_the_world_says():
    rng = np.random.default_rng(0)
    world = CongestionWorld(change_time=2.0, change_share=0.5, change_extra=2.0)
    headed = {1: 3, 2: 1}
    own = [world.leg(1, 1, headed, rng) for _ in range(4000)]
    change = [world.leg(2, 1, headed, rng) for _ in range(4000)]
    assert np.mean([a for a, _ in own]) == pytest.approx(4.0, rel=0.05)             # i(1, 3)
    # half of i(1, 3), half of i(2, 2) (the robot itself still among the origin's), and the extra
    assert np.mean([a for a, _ in change]) == pytest.approx(0.5 * 4 + 0.5 * 2 + 2, rel=0.05)
    assert np.mean([s for _, s in change]) > 1.6 * np.mean([s for _, s in own])


def test_learners_without_interference_find_the_higher_value_only_slowly():
    """Without any avoidance circuit 1 pays 17 and circuit 2 14 a target, yet at the paper's 5 h some learners
    still serve circuit 2: the value of an action tried only when exploring lags the growing bootstrapped value
    (gamma 0.95) by more than the 3 the circuits differ by. At 40 h every learner has found circuit 1."""
    world = CongestionWorld(interference=(0.0,) * 7)
    def greedy(hours):
        return [d["greedy_circuit"] for s in range(4)
                for d in run_model_trial(trial("vc", 4, hours, seed=s), world)["dedicated"].values()]
    assert 2 in greedy(5.0)
    assert set(greedy(40.0)) == {1}


def test_a_trial_depends_on_its_seed_alone():
    world = CongestionWorld()
    a, b, c = (run_model_trial(trial("vc", 6, 1.0, seed=s), world) for s in (3, 3, 4))
    assert a["qtables"] == b["qtables"] and a["stable"] == b["stable"]
    assert a["qtables"] != c["qtables"]


def test_the_phases_chain_and_the_report_tests_them():
    world = replace(CongestionWorld(), avoidance_s=3.0)
    initial = [run_model_trial(replace(s, sim_seconds=1800.0, stable_start=600.0), world)
               for s in phase_trials("initial", 2, 0, {})]
    learners = [r for r in initial if r["spec"]["group"] == "vc"]
    vacancy = phase_trials("vacancy", 2, 0, {"initial": learners})
    assert [s.group for s in vacancy] == ["vc", "random", "static"] * 2
    for spec, source in zip([s for s in vacancy if s.group == "vc"], learners):
        assert len(spec.robot_ids) == 5 and set(spec.robot_ids) < set(source["spec"]["robot_ids"])
        removed = (set(source["spec"]["robot_ids"]) - set(spec.robot_ids)).pop()
        assert source["dedicated"][removed]["greedy_circuit"] == 1
        assert all(np.array_equal(spec.qtables[r], source["qtables"][r]) for r in spec.robot_ids)
    assert [s.circuits for s in vacancy if s.group == "static"][0] == (1, 1, 2, 2, 2)
    claims = {c["id"]: c for c in claims_for("initial", {"initial": {
        "vc": learners, "random": [r for r in initial if r["spec"]["group"] == "random"]}})}
    assert set(claims) == {"6.1-a", "6.1-b", "6.1-c", "6.1-d"}
    assert all(performance(r) > 0 for r in initial)
