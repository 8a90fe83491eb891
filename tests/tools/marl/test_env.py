"""The PettingZoo environment: PettingZoo's own API and seed tests, Gymnasium's space checks, what a step holds,
breakdowns, the action mask and rendering."""
from __future__ import annotations

import warnings

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_space_limit
from gymnasium.utils.passive_env_checker import check_action_space, check_obs, check_observation_space
from pettingzoo.test import parallel_api_test, parallel_seed_test

from tools.marl.env import VacancyChainEnv


def random_actions(env, observations, rng) -> dict[str, int]:
    return {a: int(rng.choice(np.flatnonzero(observations[a]["action_mask"]))) for a in env.agents}


def test_it_passes_pettingzoos_parallel_api_test_without_a_warning():
    env = VacancyChainEnv(robots=3, sim_seconds=60.0, sensors=True, breakdowns={"r1": 20.0})
    with warnings.catch_warnings():
        warnings.simplefilter("error")   # the test only warns of dicts that lack a live agent or hold a dead one
        parallel_api_test(env, num_cycles=1000)
    assert env.agents == []   # it ran to the end: r1 terminated, the others truncated


def test_it_passes_pettingzoos_seed_test_with_unmasked_actions():
    parallel_seed_test(lambda: VacancyChainEnv(robots=3, sim_seconds=40.0, sensors=True), num_cycles=200)


def test_the_spaces_and_every_observation_pass_gymnasiums_checks():
    env = VacancyChainEnv(robots=4, sim_seconds=30.0, sensors=True)
    rng = np.random.default_rng(1)
    with warnings.catch_warnings():
        warnings.simplefilter("error")   # gymnasium's checks warn rather than raise
        for agent in env.possible_agents:
            check_observation_space(env.observation_space(agent))
            check_action_space(env.action_space(agent))
            check_space_limit(env.observation_space(agent), "observation")
        observations, _ = env.reset(seed=2)
        seen_blobs = 0
        while env.agents:
            for agent, obs in observations.items():
                check_obs(obs, env.observation_space(agent), "step")
                seen_blobs += obs["blobs_seen"]
            observations, *_ = env.step(random_actions(env, observations, rng))
    assert seen_blobs > 0   # the camera's rows were really filled and checked


def test_a_step_returns_at_a_decision_with_the_reward_and_the_time_it_took():
    env = VacancyChainEnv(robots=6, sim_seconds=120.0)
    observations, infos = env.reset(seed=3)
    assert all(info["decision"] and info["elapsed"] == 0.0 for info in infos.values())   # every robot chooses first
    rng = np.random.default_rng(0)
    steps = deciding = 0
    while env.agents:
        previous = {a: info["tick"] for a, info in infos.items()}
        observations, rewards, terminations, truncations, infos = env.step(random_actions(env, observations, rng))
        steps += 1
        assert set(observations) == set(rewards) == set(infos) == set(terminations) == set(previous)
        if any(truncations.values()):
            break
        at_decision = [a for a in infos if infos[a]["decision"]]
        assert at_decision   # a step ends only at a decision point (no breakdown here)
        for agent in at_decision:
            deciding += 1
            obs = observations[agent]
            assert obs["arrival"] > 0 and rewards[agent] <= 17.0
            mask = obs["action_mask"]
            assert mask.sum() == 2 and mask[[1, 3]].all() == bool(obs["carrying"])   # sinks while carrying
        for agent in set(infos) - set(at_decision):
            assert rewards[agent] == 0.0 and observations[agent]["arrival"] == 0
        tick = next(iter(infos.values()))["tick"]
        assert all(info["tick"] == tick > previous[a] for a, info in infos.items())
    assert all(truncations.values()) and not any(terminations.values()) and env.agents == []
    assert steps > 10 and deciding >= steps - 1


def test_a_breakdown_terminates_its_robot_at_its_time_and_remove_at_once():
    env = VacancyChainEnv(robots=3, sim_seconds=60.0, breakdowns={"r2": 10.0})
    observations, infos = env.reset(seed=4)
    rng = np.random.default_rng(0)
    while "r2" in env.agents:
        observations, _, terminations, _, infos = env.step(random_actions(env, observations, rng))
    assert terminations["r2"] and infos["r2"]["tick"] == 100 and env.agents == ["r0", "r1"]
    assert "r2" not in env.loop.world.robot_ids
    env.remove("r0")
    _, _, terminations, _, _ = env.step(random_actions(env, observations, rng))
    assert terminations == {"r0": True, "r1": False} and env.agents == ["r1"]
    with pytest.raises(ValueError, match="r0 is not in the run"):
        env.remove("r0")


def test_an_action_outside_the_mask_is_the_applicable_one_of_its_circuit():
    env = VacancyChainEnv(robots=1, sim_seconds=60.0)
    observations, _ = env.reset(seed=0)
    assert observations["r0"]["carrying"] == 0   # so sources apply: approach sink 2 means source 2
    env.step({"r0": 3})
    assert env.robots["r0"].action.name == "approach source 2"
    env.reset(seed=0)
    with pytest.raises(ValueError, match="there are 4 actions"):
        env.step({"r0": 4})
    env.reset(seed=0)
    with pytest.raises(ValueError, match="r0 is at a decision point"):
        env.step({})


def test_reset_with_a_seed_repeats_the_run_and_without_one_draws_the_next_seed():
    env = VacancyChainEnv(robots=2, sim_seconds=20.0)

    def ticks_of_decisions(seed):
        observations, infos = env.reset(seed=seed)
        ticks = []
        while env.agents:
            first_applicable = {a: int(np.argmax(o["action_mask"])) for a, o in observations.items()}
            observations, _, _, _, infos = env.step(first_applicable)
            ticks.append(next(iter(infos.values()))["tick"])
        return env.seed, ticks

    first = ticks_of_decisions(5)
    assert ticks_of_decisions(5) == first
    unseeded = ticks_of_decisions(None)
    assert unseeded[0] != 5 and ticks_of_decisions(5) == first and ticks_of_decisions(None) == unseeded


def test_render_gives_an_rgb_frame_of_the_arena_with_the_robots():
    env = VacancyChainEnv(robots=2, sim_seconds=10.0, render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3 and frame.shape[0] > 200
    env.step({"r0": 0, "r1": 0})
    moved = env.render()
    assert moved.shape == frame.shape and (moved != frame).any()   # the clock, at least, moved on
    assert VacancyChainEnv(robots=1).render() is None   # no render mode
    with pytest.raises(ValueError, match="only 'rgb_array'"):
        VacancyChainEnv(render_mode="human")
