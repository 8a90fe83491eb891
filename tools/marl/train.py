"""Independent tabular Q-learners, one per robot, trained through the environment: `python -m tools.marl.train`."""
from __future__ import annotations

import sys
from dataclasses import dataclass, field

import numpy as np

from robot_agent.agent import make_policy
from robot_agent.node import agent_rngs
from robot_agent.policies import QLearning
from tools.marl.env import VacancyChainEnv
from world.protocol.scenario import SINK

USAGE = "usage: python -m tools.marl.train [EPISODES [SIM_MINUTES [ROBOTS [SEED]]]]"


@dataclass
class Episode:
    """What the robots did in one episode, as the environment reported it."""
    seed: int
    arrivals: list[tuple[int, str, int]] = field(default_factory=list)   # (tick, robot, action index reached)
    returns: dict[str, float] = field(default_factory=dict)             # reward summed over decisions
    deliveries: dict[int, int] = field(default_factory=dict)            # per circuit


def paper_learners(env: VacancyChainEnv, seed: int) -> dict[str, QLearning]:
    """The paper's Q-learner for each robot, with the scenario's parameters and the policy stream `vchain run`
    gives it for `seed`: one episode of these is the run `vchain run --transport inproc --seed SEED` makes, bit for
    bit (tests/tools/marl/test_train.py checks it)."""
    return {rid: make_policy("vc", env.scenario, agent_rngs(seed, rid)[0]) for rid in env.possible_agents}


def run_episode(env: VacancyChainEnv, learners: dict[str, QLearning], seed: int) -> Episode:
    """One run through the environment, each learner choosing at its robot's decision points and learning as the
    paper's robot does: one-step Q-learning on the reward of each arrival."""
    episode = Episode(seed, returns=dict.fromkeys(env.possible_agents, 0.0))
    observations, infos = env.reset(seed=seed)
    rewards = dict.fromkeys(env.possible_agents, 0.0)
    last: dict[str, tuple[int, int]] = {}   # each robot's state and action at its last decision
    while env.agents:
        actions = {}
        for rid in env.agents:
            if infos[rid]["decision"]:
                actions[rid] = _decide(learners[rid], observations[rid], rewards[rid], last.get(rid))
                last[rid] = (observations[rid]["carrying"], actions[rid])
                _note(env, episode, rid, observations[rid], rewards[rid], infos[rid]["tick"])
        observations, rewards, _, _, infos = env.step(actions)
    return episode


def _decide(learner: QLearning, obs: dict, reward: float, last: tuple[int, int] | None) -> int:
    state = int(obs["carrying"])
    applicable = np.flatnonzero(obs["action_mask"]).tolist()
    if obs["arrival"] and last is not None:
        learner.update(last[0], last[1], reward, state, applicable)
    return learner.choose(state, applicable)


def _note(env: VacancyChainEnv, episode: Episode, rid: str, obs: dict, reward: float, tick: int) -> None:
    if not obs["arrival"]:
        return
    action = env.actions[obs["arrival"] - 1]
    episode.arrivals.append((tick, rid, action.index))
    episode.returns[rid] += reward
    if action.role == SINK:
        episode.deliveries[action.circuit] = episode.deliveries.get(action.circuit, 0) + 1


def train(episodes: int = 3, sim_minutes: float = 20.0, robots: int = 6, seed: int = 0) -> dict[str, QLearning]:
    """Train the paper's learners over `episodes` runs (their Q-tables carried from one to the next); print each."""
    env = VacancyChainEnv(robots=robots, sim_seconds=sim_minutes * 60.0)
    learners = paper_learners(env, seed)
    for k in range(episodes):
        episode = run_episode(env, learners, seed + k)
        mean = sum(episode.returns.values()) / robots
        print(f"episode {k + 1} (seed {seed + k}): {len(episode.arrivals)} arrivals, deliveries per circuit "
              f"{dict(sorted(episode.deliveries.items()))}, mean return {mean:.0f}; carrying, the robots would "
              f"serve circuits {preferred_circuits(env, learners)}", flush=True)
    return learners


def preferred_circuits(env: VacancyChainEnv, learners: dict[str, QLearning]) -> list[int]:
    """The circuit each robot's greedy choice would deliver to: the learnt allocation."""
    sinks = [a for a in env.actions if a.role == SINK]
    return [sinks[int(np.argmax(learners[rid].q[1, [a.index for a in sinks]]))].circuit for rid in env.possible_agents]


def main(argv: list[str]) -> int:
    try:
        numbers = [float(a) for a in argv]
        if len(numbers) > 4 or any(n <= 0 for n in numbers[:3]):
            raise ValueError
    except ValueError:
        print(USAGE, file=sys.stderr)
        return 2
    defaults = [3, 20.0, 6, 0]
    episodes, minutes, robots, seed = numbers + defaults[len(numbers):]
    learners = train(int(episodes), minutes, int(robots), int(seed))
    for rid, learner in learners.items():
        print(rid, "Q:", np.round(learner.q, 2).tolist())
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
