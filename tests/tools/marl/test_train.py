"""The paper's Q-learning run through the environment is `vchain run --transport inproc` of the same seed, bit for
bit: the same arrivals at the same ticks, the same rewards and the same final Q-tables; with a breakdown too."""
from __future__ import annotations

import json

import numpy as np

from tools.cli import main as vchain
from tools.marl import train
from tools.marl.env import VacancyChainEnv
from tools.recording.reader import read_run
from tools.run.inproc import default_agents, run_inproc
from world import protocol as wire
from world.protocol.scenario import Scenario

SEED, ROBOTS, SECONDS = 7, 6, 300.0


def arrivals_of(events, env: VacancyChainEnv) -> list[tuple[int, str, int]]:
    """(tick, robot, action index of the target) of each of the world's arrival events."""
    action_of = {a.beacon_id: a.index for a in env.actions}
    dt_ns = round(env.scenario.clock.dt * 1e9)
    return [(e.stamp_ns // dt_ns, e.robot_id, action_of[e.target]) for e in events if isinstance(e, wire.ArrivalEvent)]


def test_the_papers_learners_through_the_env_make_vchain_runs_run(tmp_path, capsys):
    assert vchain(["run", "--transport", "inproc", "--robots", str(ROBOTS), "--sim-seconds", str(SECONDS),
                   "--seed", str(SEED), "--out", str(tmp_path)]) == 0
    run_dir = next(tmp_path.iterdir())
    record = read_run(run_dir / "run.mcap")
    env = VacancyChainEnv(robots=ROBOTS, sim_seconds=SECONDS)
    learners = train.paper_learners(env, SEED)
    episode = train.run_episode(env, learners, SEED)
    expected = arrivals_of(record.events, env)
    assert len(expected) > 40 and episode.arrivals == expected
    last_status = {s.robot_id: s for s in record.statuses}
    for rid, learner in learners.items():
        saved = json.loads((run_dir / "qtables" / f"{rid}.json").read_text())
        assert np.array_equal(learner.q, np.array(saved["q"])), rid   # JSON keeps a float64 exactly
        assert episode.returns[rid] == last_status[rid].cumulative_reward, rid
    assert any(s.avoidances for s in last_status.values())   # so the punishment took part


def test_a_scheduled_breakdown_is_the_runs_removal_at_that_tick():
    seconds, gone_at = 200.0, 80.0
    removal_tick = round(gone_at / Scenario().clock.dt)

    def on_tick(loop) -> None:
        if loop.world.tick == removal_tick:
            loop.on_leave("r2", "breakdown")

    events: list = []
    result = run_inproc(Scenario(), default_agents(4, seed=SEED), SEED, seconds, on_tick=on_tick,
                        on_message=lambda key, msg: events.append(msg))
    env = VacancyChainEnv(robots=4, sim_seconds=seconds, breakdowns={"r2": gone_at})
    learners = train.paper_learners(env, SEED)
    episode = train.run_episode(env, learners, SEED)
    assert episode.arrivals == arrivals_of(events, env)
    assert max(tick for tick, rid, _ in episode.arrivals if rid == "r2") < removal_tick
    for rid, learner in learners.items():
        assert np.array_equal(learner.q, result.agents[rid].policy.q), rid


def test_the_example_trains_and_prints_each_episode(capsys):
    assert train.main(["2", "1", "3", "4"]) == 0
    out = capsys.readouterr().out
    assert "episode 1 (seed 4)" in out and "episode 2 (seed 5)" in out and out.count(" Q: ") == 3


def test_the_example_refuses_what_it_cannot_use(capsys):
    assert train.main(["two"]) == 2 and train.main(["1", "0"]) == 2
    assert capsys.readouterr().err.count("usage: python -m tools.marl.train") == 2
