"""Checkpoints: a run killed with -9 at a random moment (over Zenoh the world alone, whose agents stay up and roll
back, or every process; in-process the one process) and resumed ends as the run that was never stopped, bit for
bit: Q-tables, summary, and the recording's messages with its segments read as one run."""
from __future__ import annotations

import json
import random
import time

import pytest

from world.protocol import checkpoints

from .conftest import wait_until

pytestmark = pytest.mark.integration

IDS = ("r0", "r1")
SEED, SIM, EVERY = 3, 300.0, 20.0   # simulated s: fifteen checkpoints, 200 ticks apart


def _world_args(checkpoint_dir) -> tuple[str, ...]:
    return ("--robots", str(len(IDS)), "--seed", str(SEED), "--sim-seconds", str(SIM),
            "--checkpoint-every", str(EVERY), "--checkpoint-dir", str(checkpoint_dir))


def _run(net, processes, tmp_path, kill_after_tick: int | None = None) -> tuple[dict, dict, int | None]:
    """The agents' saved Q-tables, the world's end report and the tick it resumed from (None: not killed)."""
    store, tables = tmp_path / "checkpoints", tmp_path / "tables"
    tables.mkdir(parents=True)
    processes.append(world := net.world(*_world_args(store)))
    agents = [net.agent(r, "--seed", str(SEED), "--save-qtable", str(tables / f"{r}.json"), "--checkpoint-every",
                        str(EVERY), "--checkpoint-dir", str(store)) for r in IDS]
    processes.extend(agents)
    resumed_at = None
    if kill_after_tick is not None:
        wait_until(lambda: any(t >= kill_after_tick for t in checkpoints.ticks_of(store, checkpoints.WORLD)), 60,
                   f"the world's checkpoint of tick {kill_after_tick}")
        time.sleep(random.Random(kill_after_tick).uniform(0.05, 0.3))   # past it, before the next one or so
        world.kill()
        world.wait(10)
        resumed_at, _ = checkpoints.latest_tick(store)
        processes.append(world := net.world(*_world_args(store), "--resume", str(store)))
    assert world.wait(120) == 0, world.stderr.read().decode()[-2000:]
    assert [a.wait(60) for a in agents] == [0] * len(IDS)
    if resumed_at is not None:
        for agent in agents:
            _assert_rolled_back_iff_it_answered_past(agent.stderr.read().decode(), resumed_at)
    report = json.loads(world.stderr.read().decode().strip().splitlines()[-1])
    report["published_by_key"] = {k.partition("/")[2]: n for k, n in report["published_by_key"].items()}
    return {r: (tables / f"{r}.json").read_bytes() for r in IDS}, report, resumed_at


def _assert_rolled_back_iff_it_answered_past(log: str, resumed_at: int) -> None:
    """An agent that had answered observations past the checkpoint when the world was killed answers them again
    (more commands than ticks) and must have rolled back; one killed with it at the checkpoint must not."""
    published = json.loads(log.strip().splitlines()[-1])["published"]
    commands = next(n for key, n in published.items() if key.endswith("/cmd"))
    answered_past = commands > round(SIM / 0.1)
    assert (f"rolled back at tick {resumed_at}" in log) == answered_past, (commands, log)


def test_a_world_killed_9_and_resumed_ends_with_the_uninterrupted_runs_state_and_agents_roll_back(
        net, processes, tmp_path):
    from tests.processes import Net

    whole_q, whole, _ = _run(net, processes, tmp_path / "whole")
    other = Net()
    killed_q, killed, resumed_at = _run(other, processes, tmp_path / "killed", kill_after_tick=600)
    print(f"resumed from tick {resumed_at}; ticks {killed['ticks']}; published {killed['published']}")
    assert resumed_at is not None and resumed_at >= 600
    assert killed["ticks"] == whole["ticks"] == round(SIM / 0.1)
    assert killed["robots"] == whole["robots"]
    assert killed["published_by_key"] == whole["published_by_key"]
    assert killed_q == whole_q


def _vchain_run(out, namespace, *extra) -> list[str]:
    from tests.processes import vchain_argv

    return vchain_argv("run", "--robots", str(len(IDS)), "--seed", str(SEED), "--sim-seconds", str(SIM),
                       "--checkpoint-every", str(EVERY), "--out", str(out), "--namespace", namespace, *extra)


def _per_key(run_dir) -> dict[str, list[bytes]]:
    """Every protocol message of the run (its segments as one), by key without the namespace; progress (wall
    clock) and the config answer (one per segment) left out."""
    from tools.recording.reader import read_run_messages

    keyed: dict[str, list[bytes]] = {}
    for topic, _, payload in read_run_messages(run_dir / "run.mcap"):
        if not topic.startswith("/") and not topic.endswith(("/progress", "/config")):
            keyed.setdefault(topic.partition("/")[2], []).append(payload)
    return keyed


def test_vchain_run_killed_9_with_every_process_resumes_into_the_same_run_and_recording(tmp_path):
    import subprocess
    import uuid

    from tests.processes import vchain

    whole_out, killed_out = tmp_path / "whole", tmp_path / "killed"
    vchain(*_vchain_run(whole_out, f"ckw_{uuid.uuid4().hex[:8]}")[3:], timeout=120, check=True)
    namespace = f"ckk_{uuid.uuid4().hex[:8]}"
    spawner = subprocess.Popen(_vchain_run(killed_out, namespace), stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL)
    try:
        wait_until(lambda: list(killed_out.glob("*/checkpoints/world-0000000600.pkl")), 60, "a checkpoint")
        time.sleep(0.2)
    finally:   # every process of the run: the spawner, the world, the agents and the recorder
        subprocess.run(["pkill", "-9", "-f", namespace], check=False)
        spawner.kill()
        spawner.wait(10)
    run_dir, whole = next(killed_out.iterdir()), next(whole_out.iterdir())
    resumed = vchain("run", "--resume", run_dir, timeout=120, check=True)
    print(resumed.stderr.strip().splitlines()[0])
    assert "resuming" in resumed.stderr and (run_dir / "run.1.mcap").is_file()
    for robot in IDS:
        assert (run_dir / "qtables" / f"{robot}.json").read_bytes() == \
            (whole / "qtables" / f"{robot}.json").read_bytes()
    assert json.loads((run_dir / "summary.json").read_text()) == json.loads((whole / "summary.json").read_text())
    assert _per_key(run_dir) == _per_key(whole)


def test_resume_and_checkpoint_errors_are_one_line_and_status_2(tmp_path):
    from tests.processes import assert_one_line_error, vchain

    assert_one_line_error(vchain("run", "--resume", tmp_path), "--resume", "run.json")
    assert_one_line_error(vchain("run", "--clock", "realtime", "--checkpoint-every", "10", "--out", tmp_path),
                          "--checkpoint-every needs --clock lockstep")
    assert_one_line_error(vchain("run", "--checkpoint-every", "10", "--distraction-rate", "5", "--out", tmp_path),
                          "--checkpoint-every needs --transport inproc with --distraction-rate")
    assert_one_line_error(vchain("world", "--checkpoint-every", "10"), "--checkpoint-every needs --checkpoint-dir")
    assert_one_line_error(vchain("world", "--resume", tmp_path), "--resume", "no checkpoint")
    checkpoints.write(tmp_path, checkpoints.WORLD, 100, {"robots": []})
    assert_one_line_error(vchain("world", "--checkpoint-every", "10", "--checkpoint-dir", tmp_path),
                          "holds another run's checkpoints")
    assert_one_line_error(vchain("world", "--resume", tmp_path, "--clock", "realtime"), "needs --clock lockstep")


def test_an_in_process_run_killed_9_resumes_from_its_snapshot_with_its_distractions(tmp_path):
    import subprocess

    from tests.processes import vchain, vchain_argv

    argv = ("run", "--transport", "inproc", "--robots", "3", "--seed", "2", "--sim-seconds", "600",
            "--checkpoint-every", "60", "--distraction-rate", "30", "--distraction-seconds", "30")
    vchain(*argv, "--out", tmp_path / "whole", timeout=120, check=True)
    killed = subprocess.Popen(vchain_argv(*argv, "--out", tmp_path / "killed"), stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)
    try:
        wait_until(lambda: list((tmp_path / "killed").glob("*/checkpoint.pkl")), 60, "the first snapshot")
    finally:
        killed.kill()
        killed.wait(10)
    run_dir, whole = next((tmp_path / "killed").iterdir()), next((tmp_path / "whole").iterdir())
    assert not (run_dir / "summary.json").exists()   # killed before its end
    vchain("run", "--resume", run_dir, timeout=120, check=True)
    for robot in ("r0", "r1", "r2"):
        assert (run_dir / "qtables" / f"{robot}.json").read_bytes() == \
            (whole / "qtables" / f"{robot}.json").read_bytes()
    assert json.loads((run_dir / "summary.json").read_text()) == json.loads((whole / "summary.json").read_text())
    assert _per_key(run_dir) == _per_key(whole)
