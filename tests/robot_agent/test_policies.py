"""Task-selection policies: Q-learning update and epsilon-greedy choice, random and static baselines, Q-table files."""
from __future__ import annotations

import json
from collections import Counter

import numpy as np
import pytest
from scipy.stats import chisquare

from robot_agent.policies import (STATES, Action, QLearning, QTableError, RandomChoice, Static, load_qtable,
                                  save_qtable)

ACTIONS = [Action(0, 0, 1, "source"), Action(1, 1, 1, "sink"), Action(2, 2, 2, "source"), Action(3, 3, 2, "sink")]
NOT_CARRYING, CARRYING = [0, 2], [1, 3]


def qlearning(epsilon: float = 0.1, q=None, seed: int = 0, alpha: float = 0.1, gamma: float = 0.95) -> QLearning:
    return QLearning(4, alpha=alpha, gamma=gamma, epsilon=epsilon, q_init=0.1, rng=np.random.default_rng(seed), q=q)


# ---------------------------------------------------------------- Q-learning
@pytest.mark.parametrize("seed", range(5))
def test_initial_table_is_2_by_4_within_q_init(seed):
    q = qlearning(seed=seed).q
    assert q.shape == (STATES, 4) == (2, 4)
    assert np.all(np.abs(q) <= 0.1)


def test_initial_table_is_random_not_constant():
    q = qlearning(seed=1).q
    assert len(np.unique(q)) == q.size
    assert not np.array_equal(q, qlearning(seed=2).q)


def test_given_table_is_copied_and_used():
    table = np.arange(8.0).reshape(2, 4)
    policy = qlearning(q=table)
    policy.q[0, 0] = 99.0
    assert table[0, 0] == 0.0 and policy.q[1, 3] == 7.0


def test_given_table_of_wrong_shape_is_refused():
    with pytest.raises(QTableError):
        qlearning(q=np.zeros((2, 3)))


def test_update_matches_hand_computation():
    q = np.array([[0.5, -0.1, 0.2, 0.05],
                  [0.3, 2.0, 9.0, 1.0]])
    policy = qlearning(q=q, alpha=0.1, gamma=0.95)
    policy.update(0, 2, 17.0, 1, CARRYING)
    # best applicable next value is Q[1,1] = 2.0, not the inapplicable Q[1,2] = 9.0
    expected = 0.2 + 0.1 * (17.0 + 0.95 * 2.0 - 0.2)
    assert policy.q[0, 2] == pytest.approx(expected, rel=1e-12)
    assert policy.q[0, 2] == pytest.approx(2.07)


def test_update_changes_only_the_updated_entry():
    q = np.array([[0.5, -0.1, 0.2, 0.05], [0.3, 2.0, 9.0, 1.0]])
    policy = qlearning(q=q)
    policy.update(1, 3, -6.0, 0, NOT_CARRYING)
    changed = np.argwhere(policy.q != q)
    assert changed.tolist() == [[1, 3]]
    assert policy.q[1, 3] == pytest.approx(1.0 + 0.1 * (-6.0 + 0.95 * 0.5 - 1.0))


def test_repeated_updates_converge_to_fixed_point():
    policy = qlearning(q=np.zeros((2, 4)), alpha=0.5, gamma=0.0)
    for _ in range(60):
        policy.update(0, 0, 10.0, 1, CARRYING)
    assert policy.q[0, 0] == pytest.approx(10.0)


def test_greedy_picks_best_applicable_action():
    policy = qlearning(epsilon=0.0, q=np.array([[1.0, 0.0, 2.0, 0.0], [0.0, 5.0, 0.0, 4.0]]))
    assert policy.choose(0, NOT_CARRYING) == 2
    assert policy.choose(1, CARRYING) == 1


def test_greedy_never_picks_inapplicable_action_even_if_higher():
    policy = qlearning(epsilon=0.0, q=np.array([[1.0, 50.0, -2.0, 60.0], [70.0, -1.0, 80.0, -3.0]]))
    assert {policy.choose(0, NOT_CARRYING) for _ in range(50)} == {0}
    assert {policy.choose(1, CARRYING) for _ in range(50)} == {1}


def test_exploring_choices_are_uniform_among_applicable():
    policy = qlearning(epsilon=1.0, q=np.array([[0.0, 99.0, 5.0, 99.0], [0.0] * 4]), seed=7)
    counts = Counter(policy.choose(0, NOT_CARRYING) for _ in range(4000))
    assert set(counts) == {0, 2}
    assert chisquare([counts[0], counts[2]]).pvalue > 0.001


def test_small_epsilon_explores_about_epsilon_of_the_time():
    policy = qlearning(epsilon=0.1, q=np.array([[0.0, 0.0, 5.0, 0.0], [0.0] * 4]), seed=3)
    counts = Counter(policy.choose(0, NOT_CARRYING) for _ in range(4000))
    # greedy 2; exploring picks 0 or 2 uniformly, so 0 has probability epsilon / 2
    assert chisquare([counts[0], counts[2]], [4000 * 0.05, 4000 * 0.95]).pvalue > 0.001


# ---------------------------------------------------------------- baselines
def test_random_choice_only_returns_applicable_and_both_of_them():
    policy = RandomChoice(4, np.random.default_rng(0))
    seen = Counter(policy.choose(1, CARRYING) for _ in range(2000))
    assert set(seen) == {1, 3}
    assert chisquare([seen[1], seen[3]]).pvalue > 0.001


def test_random_choice_keeps_zero_table_after_update():
    policy = RandomChoice(4, np.random.default_rng(0))
    policy.update(0, 0, 17.0, 1, CARRYING)
    assert policy.q.shape == (2, 4) and not policy.q.any()


@pytest.mark.parametrize("circuit,state,applicable,expected", [
    (1, 0, NOT_CARRYING, 0), (1, 1, CARRYING, 1), (2, 0, NOT_CARRYING, 2), (2, 1, CARRYING, 3),
])
def test_static_picks_its_circuit(circuit, state, applicable, expected):
    assert Static(ACTIONS, circuit).choose(state, applicable) == expected


def test_static_with_reversed_applicable_order_still_picks_its_circuit():
    assert Static(ACTIONS, 1).choose(0, [2, 0]) == 0


def test_static_refuses_unknown_circuit():
    with pytest.raises(ValueError):
        Static(ACTIONS, 3)


def test_action_names():
    assert [a.name for a in ACTIONS] == ["approach source 1", "approach sink 1", "approach source 2",
                                         "approach sink 2"]


# ---------------------------------------------------------------- Q-table files
def test_save_and_load_round_trip(tmp_path):
    q = np.array([[0.1, -2.5, 3.25, 1e-9], [17.0, -14.0, 0.0, 1e6]])
    path = tmp_path / "r0.json"
    save_qtable(path, "r0", ACTIONS, q, 42)
    assert np.array_equal(load_qtable(path, ACTIONS), q)
    record = json.loads(path.read_text())
    assert record["robot_id"] == "r0" and record["decisions"] == 42
    assert not (tmp_path / "r0.json.tmp").exists()


def test_save_overwrites_existing_table(tmp_path):
    path = tmp_path / "q.json"
    save_qtable(path, "r0", ACTIONS, np.zeros((2, 4)), 1)
    save_qtable(path, "r0", ACTIONS, np.ones((2, 4)), 2)
    assert np.array_equal(load_qtable(path, ACTIONS), np.ones((2, 4)))


def write(tmp_path, text: str):
    path = tmp_path / "q.json"
    path.write_text(text)
    return path


def record(q, actions=None) -> str:
    return json.dumps({"robot_id": "r0", "actions": [a.name for a in ACTIONS] if actions is None else actions,
                       "q": q, "decisions": 0})


def test_load_missing_file_raises(tmp_path):
    with pytest.raises(QTableError, match="no such"):
        load_qtable(tmp_path / "absent.json", ACTIONS)


@pytest.mark.parametrize("text", ["{not json", "", "[1, 2]", '"q"', "null", '{"actions": []}',
                                  '{"q": [[1, 2], [3]]}', '{"q": [["a", "b", "c", "d"], [1, 2, 3, 4]]}'])
def test_load_garbage_raises(tmp_path, text):
    with pytest.raises(QTableError):
        load_qtable(write(tmp_path, text), ACTIONS)


@pytest.mark.parametrize("q", [[[0.0] * 4], [[0.0] * 3] * 2, [[0.0] * 4] * 3, [0.0] * 8, 1.0, None])
def test_load_wrong_shape_raises(tmp_path, q):
    with pytest.raises(QTableError):
        load_qtable(write(tmp_path, record(q)), ACTIONS)


@pytest.mark.parametrize("bad", ["NaN", "Infinity", "-Infinity"])
def test_load_non_finite_values_raises(tmp_path, bad):
    text = record([[0.0] * 4] * 2).replace("0.0", bad, 1)
    assert bad in text
    with pytest.raises(QTableError):
        load_qtable(write(tmp_path, text), ACTIONS)


@pytest.mark.parametrize("names", [["approach source 1", "approach sink 1", "approach sink 2", "approach source 2"],
                                   ["a", "b", "c", "d"], [], "approach source 1"])
def test_load_mismatched_action_names_raises(tmp_path, names):
    text = record([[0.0] * 4] * 2, actions=names)
    with pytest.raises(QTableError, match="actions"):
        load_qtable(write(tmp_path, text), ACTIONS)


def test_load_record_without_actions_raises(tmp_path):
    text = json.dumps({"robot_id": "r0", "q": [[0.0] * 4] * 2, "decisions": 0})
    with pytest.raises(QTableError, match="actions"):
        load_qtable(write(tmp_path, text), ACTIONS)


def test_load_directory_raises(tmp_path):
    with pytest.raises(QTableError):
        load_qtable(tmp_path, ACTIONS)
