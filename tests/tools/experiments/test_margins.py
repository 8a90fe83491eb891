"""Decision margins: legs classified and counted from arrivals and decisions, the margin arithmetic and its
verdicts on hand-made trial results, and the trials' inputs (a fixed scenario, dedicated Q-tables)."""
from __future__ import annotations

import json
from dataclasses import replace

import pytest

from tools.experiments import margins
from tools.experiments.trials import leg_avoidances
from world import protocol as wire

VALUES, P = (17.0, 14.0), 3.0
S = 1_000_000_000


def arrival(t: float, robot: str, circuit: int, delivery: bool) -> wire.ArrivalEvent:
    return wire.ArrivalEvent(int(t * S), robot, 0, circuit, delivery, 0.0)


def test_a_leg_is_own_or_change_by_the_circuits_it_joins_and_carries_the_avoidances_between_its_decisions():
    events = [arrival(10, "r0", 2, False), arrival(20, "r0", 2, True), arrival(30, "r0", 1, False),
              arrival(40, "r0", 1, True), arrival(50, "r0", 2, False)]
    tallies = {"r0": [(0, 0), (10 * S, 1), (20 * S, 3), (30 * S, 7), (40 * S, 8), (50 * S, 12)]}
    assert leg_avoidances(events, tallies, 0) == {"r0": {"own sink": [2, 3], "change source": [2, 8]}}
    # legs that end before the start are left out; the first arrival begins a leg but ends none
    assert leg_avoidances(events, tallies, 35 * S) == {"r0": {"own sink": [1, 1], "change source": [1, 4]}}


def test_an_arrival_without_a_decision_at_its_stamp_is_not_counted():
    events = [arrival(10, "r0", 1, False), arrival(20, "r0", 1, True)]
    assert leg_avoidances(events, {"r0": [(10 * S, 0)]}, 0) == {}


def result(group: str, homes: dict[str, int], legs: dict[str, dict[str, list[int]]]) -> dict:
    return {"spec": {"group": group},
            "dedicated": {rid: {"greedy_circuit_at_start": c} for rid, c in homes.items()},
            "legs_stable": legs}


def test_the_margin_is_the_change_legs_reward_less_the_own_legs():
    # a low-value robot (circuit 2): own legs to a source cost 4 avoidances, changes to circuit 1's source 4.5
    r = result("dedicated-2-3", {"r0": 1, "r1": 2},
               {"r1": {"own source": [10, 40], "change source": [2, 9], "own sink": [10, 30], "change sink": [1, 6]}})
    low = margins.measure([r], VALUES, P)["2:3"]["low"]
    assert low["empty"]["margin"] == pytest.approx((17 - 3 * 4.5) - (14 - 3 * 4.0))    # +1.5: the change pays
    assert low["loaded"]["margin"] == pytest.approx((17 - 3 * 6.0) - (14 - 3 * 3.0))   # -6
    assert low["best"] == pytest.approx(1.5) and low["empty"]["margin_se"] is None     # one trial: no spread
    high = margins.measure([r], VALUES, P)["2:3"]["high"]
    assert high["best"] is None   # r0 drove no legs


def test_verdicts_follow_the_sign_each_claim_needs():
    def measured(sign: float) -> dict:
        row = {"robots": 3, "empty": {}, "loaded": {}, "best": sign}
        return {key: {"high": row, "low": row} for key in ("3:3", "4:2", "2:3", "3:2")}

    up = {v["check"]: v["pass"] for v in margins.verdicts(measured(+1.0))}
    down = {v["check"]: v["pass"] for v in margins.verdicts(measured(-1.0))}
    assert up == {"margins 3:3": False, "margins 4:2": True, "margins 2:3": True, "margins 3:2": False}
    assert down == {k: not v for k, v in up.items()}
    missing = margins.verdicts({})
    assert not any(v["pass"] for v in missing) and "not measured" in missing[0]["line"]


def test_the_trials_fix_alpha_at_zero_and_start_each_robot_greedy_for_its_circuit(tmp_path):
    from robot_agent.agent import actions_of
    from tools.experiments.trials import greedy_policy
    from robot_agent.policies import load_qtable
    from world.protocol.scenario import load

    specs = margins.build_specs(600.0, 60.0, 2, 0, tmp_path, None)
    assert len(specs) == 2 * len(margins.ALLOCATIONS) and all(s.legs and s.controller == "vc" for s in specs)
    fixed = load(specs[0].scenario)
    assert fixed.learning.alpha == 0.0 and fixed.learning.epsilon == 0.1 and fixed.beacons == load().beacons
    actions = actions_of(fixed)
    four_two = [s for s in specs if s.group == "dedicated-4-2"][0]
    policies = [greedy_policy(load_qtable(four_two.qtables_in / f"{r}.json", actions), actions)
                for r in four_two.robot_ids]
    assert policies == ["1->1"] * 4 + ["2->2"] * 2
    assert len({s.seed for s in specs}) == len(specs)
    assert "legs" in specs[0].to_json() and "legs" not in json.dumps(replace(specs[0], legs=False).to_json())
