"""Task-selection policies over the high-level approach behaviours: Q-learning (vc), random and static."""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

STATES = 2   # one bit: carrying or not


@dataclass(frozen=True)
class Action:
    """A high-level behaviour: approach one target."""
    index: int
    beacon_id: int
    circuit: int
    role: str

    @property
    def name(self) -> str:
        return f"approach {self.role} {self.circuit}"


class QTableError(ValueError):
    """A Q-table file that cannot be used."""


class QLearning:
    """Tabular one-step Q-learning with epsilon-greedy selection among the applicable actions."""
    name = "vc"

    def __init__(self, n_actions: int, alpha: float, gamma: float, epsilon: float, q_init: float,
                 rng: np.random.Generator, q: np.ndarray | None = None):
        self.alpha, self.gamma, self.epsilon = alpha, gamma, epsilon
        self.rng = rng
        self.q = rng.uniform(-q_init, q_init, (STATES, n_actions)) if q is None else np.array(q, dtype=float)
        if self.q.shape != (STATES, n_actions):
            raise QTableError(f"Q-table has shape {self.q.shape}, expected {(STATES, n_actions)}")

    def choose(self, state: int, applicable: list[int]) -> int:
        if self.rng.random() < self.epsilon:
            return applicable[self.rng.integers(len(applicable))]
        values = self.q[state, applicable]
        return applicable[int(np.argmax(values))]

    def update(self, state: int, action: int, reward: float, next_state: int, next_applicable: list[int]) -> None:
        best_next = float(self.q[next_state, next_applicable].max())
        self.q[state, action] += self.alpha * (reward + self.gamma * best_next - self.q[state, action])


class RandomChoice:
    """Uniform among the applicable behaviours: the paper's random baseline."""
    name = "random"

    def __init__(self, n_actions: int, rng: np.random.Generator):
        self.rng = rng
        self.q = np.zeros((STATES, n_actions))

    def choose(self, state: int, applicable: list[int]) -> int:
        return applicable[self.rng.integers(len(applicable))]

    def update(self, *_):
        pass


class Static:
    """Always serves one circuit: the paper's static allocation."""
    name = "static"

    def __init__(self, actions: list[Action], circuit: int):
        self.actions = actions
        self.circuit = circuit
        self.q = np.zeros((STATES, len(actions)))
        if not any(a.circuit == circuit for a in actions):
            raise ValueError(f"there is no circuit {circuit}")

    def choose(self, state: int, applicable: list[int]) -> int:
        for index in applicable:
            if self.actions[index].circuit == self.circuit:
                return index
        return applicable[0]

    def update(self, *_):
        pass


def save_qtable(path: Path, robot_id: str, actions: list[Action], q: np.ndarray, decisions: int) -> None:
    """Write atomically, so a kill mid-write never leaves half a table."""
    path = Path(path)
    record = {"robot_id": robot_id, "actions": [a.name for a in actions], "q": q.tolist(), "decisions": decisions}
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(record, indent=1))
    tmp.replace(path)


def load_qtable(path: Path, actions: list[Action]) -> np.ndarray:
    try:
        record = json.loads(Path(path).read_text())
        q = np.array(record["q"], dtype=float)
    except FileNotFoundError:
        raise QTableError(f"{path}: no such Q-table file") from None
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise QTableError(f"{path}: not a Q-table ({exc})") from None
    if record.get("actions") != [a.name for a in actions]:
        raise QTableError(f"{path}: its actions {record.get('actions')} do not match this world's")
    if q.shape != (STATES, len(actions)) or not np.isfinite(q).all():
        raise QTableError(f"{path}: Q-table must be {STATES} x {len(actions)} finite numbers")
    return q
