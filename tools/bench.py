"""`vchain bench`: ticks per second and real-time factor, in-process and over Zenoh lockstep, on this machine."""
from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
import uuid

from tools.inproc import default_agents, run_inproc
from tools.session import free_port, open_session, session_config
from world import protocol as wire
from world.protocol.scenario import Scenario


def _vchain(*args: str) -> list[str]:
    return [sys.executable, "-m", "tools", *args]


def bench_inproc(robots: int, sim_seconds: float, seed: int = 0) -> dict:
    scenario = Scenario()
    started = time.perf_counter()
    result = run_inproc(scenario, default_agents(robots, seed=seed), seed, sim_seconds)
    wall = time.perf_counter() - started
    return _record("inproc", robots, result.loop.world.tick, wall, scenario.clock.dt)


class _ProgressClock:
    """Wall time of the first and last tick the world reports, so start-up is not counted."""

    def __init__(self):
        self.first: tuple[float, int] | None = None
        self.last: tuple[float, int] | None = None
        self.lock = threading.Lock()

    def on_progress(self, sample) -> None:
        progress = wire.decode(sample.payload.to_bytes(), wire.Progress)
        if progress.phase == "waiting":
            return
        with self.lock:
            mark = (progress.wall_seconds, progress.tick)
            if self.first is None:
                self.first = mark
            self.last = mark


def bench_zenoh(robots: int, sim_seconds: float, seed: int = 0) -> dict:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    namespace = f"bench_{uuid.uuid4().hex[:8]}"
    common = ["--namespace", namespace]
    children = [subprocess.Popen(_vchain("world", "--robots", str(robots), "--sim-seconds", str(sim_seconds),
                                         "--seed", str(seed), "--listen", endpoint, *common),
                                 stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                 stderr=subprocess.DEVNULL)]
    clock = _ProgressClock()
    try:
        with open_session(session_config("client", connect=[endpoint]), 15.0) as session:
            session.declare_subscriber(wire.Keys(namespace).progress, clock.on_progress)
            for i in range(robots):
                children.append(subprocess.Popen(
                    _vchain("agent", "--id", wire.robot_id_of(i), "--connect", endpoint, "--seed", str(seed),
                            *common), stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL))
            children[0].wait()
            time.sleep(0.2)
    finally:
        for child in children:
            if child.poll() is None:
                child.terminate()
            child.wait()
    if clock.first is None or clock.last is None or clock.last[0] <= clock.first[0]:
        raise RuntimeError("the world reported no progress")
    ticks = clock.last[1] - clock.first[1]
    return _record("zenoh", robots, ticks, clock.last[0] - clock.first[0], Scenario().clock.dt)


def _record(transport: str, robots: int, ticks: int, wall: float, dt: float) -> dict:
    rate = ticks / wall
    return {"transport": transport, "robots": robots, "ticks": ticks, "wall_seconds": round(wall, 3),
            "ticks_per_second": round(rate, 1), "real_time_factor": round(rate * dt, 1)}


def main(args) -> int:
    records = [bench_inproc(6, args.sim_seconds), bench_zenoh(6, args.sim_seconds)]
    if args.json:
        for record in records:
            print(json.dumps(record))
        return 0
    print(f"{'transport':<10}{'robots':>7}{'ticks':>8}{'wall s':>9}{'ticks/s':>10}{'x real time':>13}")
    for r in records:
        print(f"{r['transport']:<10}{r['robots']:>7}{r['ticks']:>8}{r['wall_seconds']:>9.2f}"
              f"{r['ticks_per_second']:>10.0f}{r['real_time_factor']:>13.0f}")
    print(f"(10 Hz control; simulated {args.sim_seconds:g} s per configuration)")
    return 0
