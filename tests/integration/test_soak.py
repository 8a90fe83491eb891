"""A soak: a lockstep run with agents killed -9 and restarted at random, watching the world's memory and open files.

The normal suite soaks 5 simulated minutes; VCHAIN_SOAK=1 soaks the issue's full simulated hour.
"""
from __future__ import annotations

import os
import random
import signal
import statistics
import time

import pytest

from world import protocol as wire

from .conftest import wait_until
from .watch import TimedListener, open_files, rss_kib

pytestmark = pytest.mark.integration

FULL = bool(os.environ.get("VCHAIN_SOAK"))
SIM_SECONDS = 3600 if FULL else 300
SPEED = 20   # simulated seconds per wall second: the short soak lasts 15 s
ROBOTS = ("r0", "r1", "r2")
FD_SLACK = 3            # a sample may catch one new agent connecting before the old socket is gone
RSS_GROWTH_LIMIT_KIB = 20 * 1024


def _sample(pid: int, tick: int) -> tuple[int, int, int] | None:
    try:
        return tick, rss_kib(pid), open_files(pid)
    except (OSError, AssertionError):   # gone, or a zombie without memory
        return None


def test_soak_with_random_kills_and_rejoins_keeps_memory_and_open_files_flat(net, processes, tmp_path):
    rng = random.Random(2026)
    # The real-time clock at a fixed speed: the kills come at wall-clock times, so the run must last the same wall
    # time on a fast machine as on a busy one (lockstep finished 300 s in about 3 s on an idle machine: one kill).
    processes.append(world := net.world("--robots", str(len(ROBOTS)), "--sim-seconds", str(SIM_SECONDS),
                                        "--clock", "realtime", "--speed", str(SPEED)))

    started: dict[str, float] = {}

    def agent(rid: str):
        table = tmp_path / f"{rid}.json"
        extra = ("--qtable", str(table)) if table.exists() else ()
        started[rid] = time.monotonic()
        proc = net.agent(rid, "--save-qtable", str(table), "--save-every", "1", *extra)
        processes.append(proc)
        return proc

    samples: list[tuple[int, int, int]] = []   # (tick, VmRSS KiB, open fds) of the world
    kills = 0
    with net.session() as session:
        listener = TimedListener(session, net.keys)
        alive = {rid: agent(rid) for rid in ROBOTS}
        wait_until(lambda: listener.tick() > 50, 60, "the run to start")
        next_kill = time.monotonic() + rng.uniform(0.3, 1.5)
        while True:
            time.sleep(0.2)
            sample = _sample(world.pid, listener.tick())
            finished = any(e.phase == "finish" for e in listener.of(wire.RunEvent))
            if sample is None or finished:
                break   # the run is over (the process takes a moment more to exit)
            samples.append(sample)
            # Kill only a robot that has its body: one still starting up would never be removed.
            joined = [rid for rid in ROBOTS if listener.of(wire.JoinEvent, rid, started[rid])]
            if time.monotonic() < next_kill or not joined:
                continue
            victim = rng.choice(joined)
            alive[victim].kill()
            alive[victim].wait(10)
            kills += 1
            alive[victim] = agent(victim)
            next_kill = time.monotonic() + rng.uniform(0.3, 1.5)
        assert world.wait(30) == 0
        finish = [e for e in listener.of(wire.RunEvent) if e.phase == "finish"]
        removals, joins = listener.of(wire.RemovalEvent), listener.of(wire.JoinEvent)
        states = listener.of(wire.WorldState)
        starting_at_finish = sum(not listener.of(wire.JoinEvent, rid, started[rid]) for rid in ROBOTS)
    for proc in alive.values():
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
    half = len(samples) // 2
    early, late = samples[2:half], samples[half:]   # the first samples are still warming up
    rss_early = statistics.median(s[1] for s in early)
    rss_late = statistics.median(s[1] for s in late)
    fds_early, fds_late = max(s[2] for s in early), max(s[2] for s in late)
    print(f"soak: {SIM_SECONDS} simulated s, {kills} kills, {len(removals)} removals, {len(joins)} joins, "
          f"{len(samples)} samples; world VmRSS median {rss_early / 1024:.1f} MiB (first half) -> "
          f"{rss_late / 1024:.1f} MiB (second half), last {samples[-1][1] / 1024:.1f} MiB; open fds max "
          f"{fds_early} -> {fds_late}, last {samples[-1][2]}")
    assert finish and finish[0].stamp_ns == SIM_SECONDS * 10 ** 9
    # A kill just before the end may not be seen before the finish, and restarts still starting then never join.
    assert kills >= 3 and kills - 1 <= len(removals) <= kills
    assert len(joins) == len(ROBOTS) + kills - starting_at_finish
    assert all(len(set(s.robot_ids)) == len(s.robot_ids) for s in states)
    assert rss_late - rss_early < RSS_GROWTH_LIMIT_KIB
    assert fds_late <= fds_early + FD_SLACK
