"""Checkpoint and resume, bit for bit: a run snapshotted at tick k and resumed from the file in a new process
publishes, from k on, the bytes the uninterrupted run published, and ends with its Q-tables, world and result."""
from __future__ import annotations

import random
from pathlib import Path

import numpy as np
import pytest

from tests.tools.run.checkpoint_runs import Outcome, resume_elsewhere, run_to_end, run_until_snapshot
from tools.experiments.trials import TrialSpec, build_result
from tools.run.inproc import Checkpoints
from world import protocol as wire
from world.checkpoint import read_snapshot, write_snapshot
from world.protocol.scenario import Scenario

RUN = {"robots": 6, "controller": "vc", "seed": 5, "seconds": 300.0}
DISTRACTED = {**RUN, "seed": 6, "distraction_rate": 40.0}   # about 20 robots leave for 30 s and come back
END_TICK = 3000
DRAWN = random.Random(18).sample(range(2, END_TICK), 2)   # ticks drawn once, the same on every run of the tests


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> dict[str, tuple[Outcome, Path]]:
    """Each run, never stopped, without checkpoints, and the directory of its saved Q-tables."""
    root = tmp_path_factory.mktemp("reference")
    runs = {"run": RUN, "distracted": DISTRACTED}
    return {name: (run_to_end(run, root / name), root / name) for name, run in runs.items()}


def result_of(outcome_payloads: list[tuple[str, bytes]], outcome: Outcome, run: dict, qtables: Path) -> dict:
    """build_result of a run's events, as a trial records it (without its spec, which names the directories)."""
    ids = tuple(wire.robot_id_of(i) for i in range(run["robots"]))
    spec = TrialSpec("checkpoint", run["controller"], 0, run["seed"], ids, run["controller"], run["seconds"], 100.0,
                     qtables.parent, qtables_out=qtables)
    events = [wire.decode(p) for key, p in outcome_payloads if "/world/event/" in key]
    tallies: dict[str, list[tuple[int, int]]] = {}
    for key, payload in outcome_payloads:
        if key.endswith("/status"):
            status = wire.decode(payload, wire.AgentStatus)
            tallies.setdefault(status.robot_id, []).append((status.stamp_ns, status.avoidances))
    result = build_result(spec, Scenario(), events, outcome.avoidances, tallies)
    del result["spec"]
    return result


def test_a_run_that_takes_checkpoints_publishes_what_one_without_does(reference, tmp_path):
    checkpointed = run_to_end(RUN, tmp_path / "q", checkpoints=Checkpoints(tmp_path / "c.pkl", 50.0))
    assert checkpointed == reference["run"][0]
    assert read_snapshot(tmp_path / "c.pkl")["loop"]["world"]["tick"] == 2500   # the last one, at 250 s


@pytest.mark.parametrize("name, tick", [("run", 1), ("run", 101), ("run", DRAWN[0]), ("run", DRAWN[1]),
                                        ("distracted", 1777)])
def test_a_run_resumed_in_a_new_process_from_its_snapshot_at_tick_k_runs_on_bit_for_bit(reference, tmp_path, name,
                                                                                          tick):
    run = RUN if name == "run" else DISTRACTED
    expected, expected_q = reference[name]
    snapshot = tmp_path / "snapshot.pkl"
    before = run_until_snapshot(run, tick, snapshot)
    assert 0 < len(before) < len(expected.payloads) and before == expected.payloads[:len(before)]
    resumed = resume_elsewhere(run, snapshot, tmp_path / "outcome.pkl", tmp_path / "q")
    assert resumed.payloads == expected.payloads[len(before):]
    assert resumed.qtables == expected.qtables
    assert resumed.world == expected.world
    assert resumed.avoidances == expected.avoidances
    assert result_of(before + resumed.payloads, resumed, run, tmp_path / "q") == \
        result_of(expected.payloads, expected, run, expected_q)


def test_the_distracted_run_has_robots_away_and_back_around_its_snapshot(reference):
    kinds = [wire.peek(p)[0] for key, p in reference["distracted"][0].payloads if "/world/event/" in key]
    assert kinds.count(wire.RemovalEvent) >= 5 and kinds.count(wire.JoinEvent) >= 5 + DISTRACTED["robots"]


def test_a_snapshot_with_one_rng_state_moved_on_resumes_into_another_run(reference, tmp_path):
    """The property can fail: the world's RNG one draw further on, and what is published changes at once."""
    snapshot = tmp_path / "snapshot.pkl"
    before = run_until_snapshot(RUN, 500, snapshot)
    state = read_snapshot(snapshot)
    world = state["loop"]["world"]
    rng = np.random.default_rng()
    rng.bit_generator.state = world["rng"]
    rng.random()
    world["rng"] = rng.bit_generator.state
    write_snapshot(snapshot, state)
    resumed = resume_elsewhere(RUN, snapshot, tmp_path / "outcome.pkl", tmp_path / "q")
    expected = reference["run"][0].payloads[len(before):]
    assert resumed.payloads != expected
    first_obs = next(i for i, (key, _) in enumerate(expected) if key.endswith("/obs"))
    assert resumed.payloads[first_obs] != expected[first_obs]   # the odometry noise of the very next tick
