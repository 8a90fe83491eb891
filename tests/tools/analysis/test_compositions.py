"""States over K circuits: compositions in the value order, the multinomial T, and for two circuits exactly the
paper's h:l and Equation 5."""
from __future__ import annotations

import json
import math

from hypothesis import given, strategies as st

from tools.analysis.states import composition_state, compositions, format_table, state_order, summarize, value_order
from tools.experiments.stats import equation5, multinomial_t
from tests.processes import vchain
from world import protocol as wire


def test_two_circuits_give_the_papers_states_and_equation_5():
    assert state_order(6) == [f"{h}:{6 - h}" for h in range(7)]
    assert list(multinomial_t(6, 2).values()) == equation5(6)


def test_three_circuits_count_each_circuit_from_the_most_valuable_down():
    order = value_order((14.0, 17.0, 15.5))
    assert order == [2, 3, 1]
    assert composition_state([1, 2, 2, 3, 1, 1], order) == "2:1:3"
    assert composition_state([1, None], order) is None
    assert value_order((), 3) == [1, 2, 3]
    assert state_order(2, 3) == ["0:0:2", "0:1:1", "0:2:0", "1:0:1", "1:1:0", "2:0:0"]
    t = multinomial_t(9, 3)
    assert len(t) == math.comb(11, 2) and math.isclose(sum(t.values()), 100.0)
    assert math.isclose(t["3:3:3"], 100.0 * 1680 / 3 ** 9)   # 9! / (3! 3! 3!) of 19683


def hl_state(circuits, high: int) -> str:
    """The paper's h:l, counted directly: robots on the high-value circuit, then the rest."""
    h = sum(1 for c in circuits if c == high)
    return f"{h}:{len(circuits) - h}"


@given(st.lists(st.integers(1, 2), min_size=1, max_size=12), st.sampled_from([(17.0, 14.0), (14.0, 17.0)]))
def test_for_two_circuits_the_composition_is_hl_state(circuits, values):
    high = 1 if values[0] > values[1] else 2
    assert composition_state(circuits, value_order(values)) == hl_state(circuits, high)


@given(st.integers(0, 7), st.integers(1, 4))
def test_compositions_are_every_split_once(robots, parts):
    splits = compositions(robots, parts)
    assert len(splits) == len(set(splits)) == math.comb(robots + parts - 1, parts - 1)
    assert all(sum(s) == robots and len(s) == parts for s in splits)


def test_a_three_circuit_run_is_summarised_in_h_m_l_states():
    s = 1_000_000_000
    events = [wire.ValuesEvent(0, (17.0, 15.5, 14.0)), wire.JoinEvent(0, "r0", (0, 0, 0)),
              wire.JoinEvent(0, "r1", (0, 0, 0)), wire.ArrivalEvent(10 * s, "r0", 0, 1, False, 17.0),
              wire.ArrivalEvent(20 * s, "r1", 4, 3, False, 14.0),
              wire.ArrivalEvent(50 * s, "r1", 2, 2, False, 15.5), wire.RunEvent(80 * s, "finish", (), 0)]
    summary = summarize(events)
    assert summary.state_seconds == {"unassigned": 20.0, "1:0:1": 30.0, "1:1:0": 30.0}
    table = format_table(summary)
    assert "1:0:1" in table and "1:1:0" in table and "2:0:0" not in table


def test_nine_robots_on_the_packaged_three_circuit_world_are_counted_and_drawn_in_h_m_l(tmp_path):
    from robot_agent.node import AgentOptions
    from tools.analysis.render import RunData, _state_bars
    from tools.run.inproc import run_inproc
    from world.protocol.scenario import load

    scenario = load("three-circuits")
    assert scenario.circuits == 3 and len(scenario.start_poses) >= 9
    events = []
    ids = [f"r{i}" for i in range(9)]
    run_inproc(scenario, [AgentOptions(r, seed=2) for r in ids], 2, 240.0,
               on_message=lambda key, msg: events.append(msg) if "/world/event/" in key else None)
    summary = summarize(events)
    assigned = [s for s in summary.state_seconds if s != "unassigned"]
    assert assigned and all(s.count(":") == 2 and sum(map(int, s.split(":"))) == 9 for s in assigned)
    assert set(summary.deliveries) <= {1, 2, 3} and sum(summary.deliveries.values()) > 0
    labels, heights, _ = _state_bars(summary)
    assert set(labels) == {s for s in assigned if summary.state_shares()[s] > 0} and all(heights)
    run = RunData(info=None, scenario=scenario, scenario_recorded=True, tracks={}, events=events,
                  values=tuple(scenario.referee.circuit_values))
    assert [run.rank(c) for c in (1, 2, 3)] == ["high value", "middle value", "low value"]


def _hand_count(mcap_path) -> tuple[dict[str, float], dict[str, int]]:
    """State seconds and deliveries per circuit of a recording, counted here from its arrival events alone (read
    with the mcap library's own reader): each robot's last target's circuit, the state h:m:l once all have one."""
    from mcap.reader import make_reader

    with open(mcap_path, "rb") as f:
        events = [wire.decode(m.data) for _, channel, m in make_reader(f).iter_messages()
                  if "/world/event/" in channel.topic]
    start = next(e.stamp_ns for e in events if isinstance(e, wire.RunEvent) and e.phase == "start")
    end = next(e.stamp_ns for e in events if isinstance(e, wire.RunEvent) and e.phase == "finish")
    robots = {e.robot_id for e in events if isinstance(e, wire.JoinEvent)}
    last: dict[str, int] = {}
    seconds: dict[str, float] = {}
    deliveries = {"1": 0, "2": 0, "3": 0}
    since, state = start, "unassigned"
    for e in sorted((e for e in events if isinstance(e, wire.ArrivalEvent)), key=lambda e: e.stamp_ns):
        seconds[state] = seconds.get(state, 0.0) + (e.stamp_ns - since) / 1e9
        last[e.robot_id] = e.circuit
        deliveries[str(e.circuit)] += e.delivery
        since = e.stamp_ns
        if set(last) == robots:   # circuit 1 is worth 17, 2 15.5, 3 14: h:m:l is circuits 1:2:3
            state = ":".join(str(list(last.values()).count(c)) for c in (1, 2, 3))
    seconds[state] = seconds.get(state, 0.0) + (end - since) / 1e9
    return seconds, deliveries


def test_vchain_analyze_of_a_recorded_nine_robot_three_circuit_run_matches_a_hand_count(tmp_path):
    """A real `vchain run --record` of the packaged three-circuit world, then `vchain analyze --json` on its MCAP."""
    vchain("run", "--scenario", "three-circuits", "--robots", "9", "--sim-seconds", "300", "--transport", "inproc",
           "--record", "--seed", "5", "--out", tmp_path, timeout=300, check=True)
    recording, = tmp_path.glob("*/run.mcap")
    analysis = json.loads(vchain("analyze", "--json", recording, check=True).stdout)
    seconds, deliveries = _hand_count(recording)
    states = {s for s, t in seconds.items() if t > 0}
    assert len(states - {"unassigned"}) >= 3   # the learners moved between compositions: a count that can differ
    assert set(analysis["state_seconds"]) == states
    assert all(math.isclose(analysis["state_seconds"][s], seconds[s], abs_tol=1e-6) for s in states)
    assert {c: n for c, n in analysis["deliveries"].items() if n} == {c: n for c, n in deliveries.items() if n}
