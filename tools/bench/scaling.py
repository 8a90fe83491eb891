"""`vchain bench`'s engine: ticks per second and real-time factor in-process, over Zenoh lockstep and on the bare Zenoh
floor, for several robot counts; recorder throughput and an agent's peak memory; all in one run on this machine.
"""
from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from collections import Counter
from dataclasses import dataclass, replace
from pathlib import Path
from types import SimpleNamespace

from tools.errors import InputError
from world import protocol as wire
from world.protocol.scenario import Arena, Pose, Scenario
from world.protocol.session import free_port, open_session, session_config

PAPER_ROBOTS = 6            # --sim-seconds is what a run of up to this many robots simulates
MIN_SIM_SECONDS = 2.0       # ... and larger runs simulate fewer seconds, never fewer than this
QUICK_SIM_SECONDS = 20.0
DEFAULT_INPROC = (6, 100, 500)
DEFAULT_ZENOH = (6, 12, 24, 48)
QUICK_INPROC = (6, 100)
QUICK_ZENOH = (6, 12)
DEFAULT_REPEATS = 3         # Zenoh runs and floors, alternately: one floor run moves by up to 20% from the next
_PROCESS_WAIT_SECONDS = 120.0   # for the slowest agent process to start on a loaded machine


class BenchError(RuntimeError):
    """A configuration could not be measured (a process died or hung); the message says which and why."""


@dataclass(frozen=True)
class BenchPlan:
    inproc: tuple[int, ...] = DEFAULT_INPROC
    zenoh: tuple[int, ...] = DEFAULT_ZENOH      # agents as processes; the floor is measured at the same counts
    sim_seconds: float = 300.0
    recorder: bool = True
    seed: int = 0
    repeats: int = DEFAULT_REPEATS   # of each Zenoh lockstep run and its floor


# ---------------------------------------------------------------- the arena for many robots
def bench_scenario(robots: int) -> Scenario:
    """The paper's world when its start poses suffice; else that world tiled in a grid, 12 robots per tile.

    The paper's scenario lists 12 start poses and World places further robots at random spots that it checks only
    against other robots, not walls: inside the solid block from about 20 robots on, and not at all from about 90.
    A tile keeps the paper's corridors and the density of its 12 start poses; the two circuits' beacons stay on
    the outer left and right walls (circuit 1 along the top, circuit 2 along the bottom).
    """
    paper = Scenario()
    per_tile = len(paper.start_poses)
    if robots <= per_tile:
        return paper
    tiles = math.ceil(robots / per_tile)
    columns = math.ceil(math.sqrt(tiles * paper.arena.height / paper.arena.width))   # about square overall
    columns = max(1, min(columns, tiles))
    rows = math.ceil(tiles / columns)
    width, height = paper.arena.width, paper.arena.height
    origins = [(i * width, j * height) for j in range(rows) for i in range(columns)]
    walls = tuple((x1 + ox, y1 + oy, x2 + ox, y2 + oy) for ox, oy in origins for x1, y1, x2, y2 in paper.arena.walls)
    poses = tuple(Pose(p.x + ox, p.y + oy, p.theta) for ox, oy in origins for p in paper.start_poses)
    total_w, total_h = columns * width, rows * height
    beacons = tuple(replace(b, x=total_w if b.x > width / 2 else b.x,
                            y=total_h - (height - b.y) if b.y > height / 2 else b.y) for b in paper.beacons)
    return replace(paper, name=f"bench-{columns}x{rows}-tiles", arena=Arena(total_w, total_h, walls),
                   beacons=beacons, start_poses=poses)


def scenario_toml(scenario: Scenario) -> str:
    """TOML for the world's --scenario: the arena, beacons and start poses; every other field keeps its default."""
    lines = [f"name = {json.dumps(scenario.name)}", "", "[arena]", f"width = {scenario.arena.width!r}",
             f"height = {scenario.arena.height!r}",
             "walls = [" + ", ".join("[" + ", ".join(repr(float(v)) for v in w) + "]"
                                     for w in scenario.arena.walls) + "]"]
    for b in scenario.beacons:
        lines += ["", "[[beacons]]", f"id = {b.id}", f"circuit = {b.circuit}", f"role = {json.dumps(b.role)}",
                  f"x = {b.x!r}", f"y = {b.y!r}"]
    for p in scenario.start_poses:
        lines += ["", "[[start_poses]]", f"x = {p.x!r}", f"y = {p.y!r}", f"theta = {p.theta!r}"]
    return "\n".join(lines) + "\n"


def sim_seconds_for(robots: int, sim_seconds: float) -> float:
    """The same robot-seconds as `sim_seconds` of six robots, so large runs take about as long as small ones."""
    return max(MIN_SIM_SECONDS, sim_seconds * min(1.0, PAPER_ROBOTS / robots))


def _ticks(seconds: float, scenario: Scenario) -> int:
    return max(1, round(seconds / scenario.clock.dt))


# ---------------------------------------------------------------- records
def speed_record(transport: str, robots: int, ticks: int, wall: float, scenario: Scenario, **extra) -> dict:
    rate = ticks / wall
    return {"measure": "lockstep", "transport": transport, "robots": robots, "scenario": scenario.name,
            "ticks": ticks, "wall_seconds": round(wall, 3), "ticks_per_s": round(rate, 1),
            "realtime_factor": round(rate * scenario.clock.dt, 2), **extra}


def median_run(runs: list[dict]) -> dict:
    """The run of median speed (the lower middle one of an even count), with every run's ticks/s and its spread
    ((fastest - slowest) / 2 over the median) added."""
    ordered = sorted(runs, key=lambda r: r["ticks_per_s"])
    middle = dict(ordered[(len(ordered) - 1) // 2])
    rates = [r["ticks_per_s"] for r in runs]
    middle["runs_ticks_per_s"] = rates
    middle["spread"] = round((max(rates) - min(rates)) / 2 / middle["ticks_per_s"], 3)
    return middle


def add_floor_fractions(records: list[dict]) -> None:
    """Each Zenoh lockstep figure as a fraction of the bare floor measured for the same robot count."""
    floor = {r["robots"]: r["ticks_per_s"] for r in records
             if r["measure"] == "lockstep" and r["transport"] == "zenoh-floor"}
    for r in records:
        if r["measure"] == "lockstep" and r["transport"] == "zenoh" and r["robots"] in floor:
            r["floor_fraction"] = round(r["ticks_per_s"] / floor[r["robots"]], 3)


def recorder_record(floor: dict, expected: dict[str, int], recorded: dict[str, int], recorder_exit: float,
                    free_floor: dict | None) -> dict:
    """What the recorder kept of a floor run: messages lost or unexpected per key, the message rate of the run
    it kept up with, the floor's speed as a fraction of the same floor unrecorded, and how long after the run's
    end its file was closed (an idle recorder takes 0.5 to 0.7 s to stop: it waits for 0.25 s of silence, then
    closes Zenoh; much longer means it had fallen behind)."""
    lost = sum(max(0, n - recorded.get(key, 0)) for key, n in expected.items())
    extra = sum(max(0, n - expected.get(key, 0)) for key, n in recorded.items())
    messages = sum(recorded.values())
    record = {"measure": "recorder", "transport": "zenoh-floor", "robots": floor["robots"], "ticks": floor["ticks"],
              "ticks_per_s": round(floor["ticks"] / floor["wall_seconds"], 1),
              "expected_messages": sum(expected.values()), "messages": messages, "lost": lost, "unexpected": extra,
              "messages_per_s": round(messages / floor["wall_seconds"]),
              "drain_seconds": round(recorder_exit - floor["finished"], 3)}
    if free_floor is not None:
        record["fraction_of_unrecorded"] = round(record["ticks_per_s"] / free_floor["ticks_per_s"], 3)
    return record


# ---------------------------------------------------------------- in-process
def bench_inproc(robots: int, sim_seconds: float, seed: int = 0) -> dict:
    """One in-process lockstep run, timed from the first command (after setup and the first observation)."""
    from tools.run.inproc import default_agents, run_inproc

    scenario = bench_scenario(robots)
    first_tick: list[float] = []

    def on_tick(loop) -> None:
        if not first_tick:
            first_tick.append(time.perf_counter())

    result = run_inproc(scenario, default_agents(robots, seed=seed), seed, sim_seconds, on_tick=on_tick)
    wall = time.perf_counter() - first_tick[0]
    return speed_record("inproc", robots, result.loop.world.tick, wall, scenario)


# ---------------------------------------------------------------- processes
class _Run:
    """One configuration's processes (logged to files, each in its own session) on a fresh port and namespace."""

    def __init__(self, workdir: Path, robots: int):
        from tools.run.spawn import ProcessGroup

        self.dir = Path(tempfile.mkdtemp(prefix=f"{robots}r-", dir=workdir))
        self.robots = robots
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.namespace = f"bench_{uuid.uuid4().hex[:8]}"
        self.keys = wire.Keys(self.namespace)
        self.group = ProcessGroup(self.dir)
        self.robot_ids = [wire.robot_id_of(i) for i in range(robots)]
        self.scenario = bench_scenario(robots)
        self.scenario_file: Path | None = None
        if self.scenario.name != Scenario().name:
            self.scenario_file = self.dir / "scenario.toml"
            self.scenario_file.write_text(scenario_toml(self.scenario))

    def log_tail(self, name: str) -> str:
        path = self.dir / f"{name}.log"
        lines = path.read_text(errors="replace").strip().splitlines() if path.exists() else []
        return lines[-1] if lines else "no output"

    def last_json(self, name: str) -> dict:
        """The JSON line a process printed last (its result), whatever Zenoh logged around it."""
        path = self.dir / f"{name}.log"
        for line in reversed(path.read_text(errors="replace").splitlines() if path.exists() else []):
            if line.startswith("{"):
                try:
                    return json.loads(line)
                except json.JSONDecodeError:
                    continue
        raise BenchError(f"{name} printed no result: {self.log_tail(name)}")

    def wait_listening(self, name: str) -> None:
        from tools.run.spawn import wait_for_listener

        try:
            wait_for_listener(self.group.children[name], self.endpoint, self.dir / f"{name}.log")
        except InputError as exc:
            raise BenchError(str(exc)) from None

    def wait_exit(self, name: str, timeout: float) -> int:
        child = self.group.children[name]
        try:
            status = child.wait(timeout)
        except subprocess.TimeoutExpired:
            raise BenchError(f"{name} did not finish within {timeout:.0f} s: {self.log_tail(name)}") from None
        if status != 0:
            raise BenchError(f"{name} exited with status {status}: {self.log_tail(name)}")
        return status

    def stop(self) -> None:
        self.group.stop_all()


class PeakRss:
    """The peak resident memory (VmHWM) of one process, read from /proc about 20 times a second while it lives,
    and the split of its last reading into anonymous, file-backed and shared-memory pages.

    VmHWM is the process's own high-water mark since its exec; the kernel's ru_maxrss is not used because it
    also counts the forking parent's pages (a bench that has just run 500 robots in-process is large). The split
    shows what is the process's own: file pages (libraries) and shared memory (Zenoh's pool) are shared.
    """

    def __init__(self, pid: int, interval: float = 0.05):
        self.path = Path(f"/proc/{pid}/status")
        self.interval = interval
        self.peak_kb: int | None = None
        self.last: dict[str, int] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._watch, daemon=True)
        self._thread.start()

    def _watch(self) -> None:
        while not self._stop.is_set():
            status = memory_status_kb(self.path)
            if "VmHWM" in status:
                self.peak_kb = max(status["VmHWM"], self.peak_kb or 0)
                self.last = status
            self._stop.wait(self.interval)

    def stop(self) -> dict:
        """{"agent_peak_rss_mb": ..., "agent_rss_split_mb": {"anon", "file", "shmem"}} as far as it was read."""
        self._stop.set()
        self._thread.join()
        if self.peak_kb is None:
            return {}
        split = {name: round(self.last.get(f"Rss{name.capitalize()}", 0) / 1024, 1)
                 for name in ("anon", "file", "shmem")}
        return {"agent_peak_rss_mb": round(self.peak_kb / 1024, 1), "agent_rss_split_mb": split}


_MEMORY_FIELDS = ("VmHWM", "VmRSS", "RssAnon", "RssFile", "RssShmem")


def memory_status_kb(status: Path) -> dict[str, int]:
    """The memory lines of a /proc/<pid>/status file, in kB; empty once the process is gone (or a zombie)."""
    try:
        text = status.read_text()
    except OSError:
        return {}
    values = {}
    for line in text.splitlines():
        name, _, rest = line.partition(":")
        if name in _MEMORY_FIELDS and rest.split():
            values[name] = int(rest.split()[0])
    return values


def _python(*args: str) -> list[str]:
    return [sys.executable, "-m", *args]


def _process_timeout(ticks: int, robots: int) -> float:
    return _PROCESS_WAIT_SECONDS + ticks * robots * 0.01   # 10 ms per robot-tick: far slower than ever seen


class _RunClock:
    """Wall time at which the world's run 'start' and 'finish' events arrive, so start-up is not counted."""

    def __init__(self):
        self.marks: dict[str, float] = {}
        self.lock = threading.Lock()

    def on_run_event(self, sample) -> None:
        now = time.monotonic()
        try:
            event = wire.decode(sample.payload.to_bytes(), wire.RunEvent)
        except wire.ProtocolError:
            return
        with self.lock:
            self.marks.setdefault(event.phase, now)


def bench_zenoh(robots: int, sim_seconds: float, workdir: Path, seed: int = 0) -> dict:
    """World and one agent process per robot over Zenoh lockstep (as `vchain run --no-record`); also the peak
    resident memory of agent r0."""
    from tools.run.spawn import agent_argv

    run = _Run(workdir, robots)
    world_argv = _python("tools", "world", "--robots", str(robots), "--seed", str(seed), "--sim-seconds",
                         str(sim_seconds), "--listen", run.endpoint, "--namespace", run.namespace)
    if run.scenario_file is not None:
        world_argv += ["--scenario", str(run.scenario_file)]
    agent_args = SimpleNamespace(controller="vc", seed=seed, namespace=run.namespace, wait=_PROCESS_WAIT_SECONDS,
                                 qtables=None, save_qtables=None)
    clock = _RunClock()
    ticks = _ticks(sim_seconds, run.scenario)
    try:
        run.group.start("world", world_argv)
        run.wait_listening("world")
        with open_session(session_config("client", connect=[run.endpoint]), 15.0) as session:
            session.declare_subscriber(run.keys.event("run"), clock.on_run_event)
            for robot_id in run.robot_ids:
                run.group.start(robot_id, agent_argv(robot_id, 1, agent_args, [run.endpoint]))
            memory = PeakRss(run.group.children[run.robot_ids[0]].pid)
            run.wait_exit("world", _process_timeout(ticks, robots))
            run.wait_exit(run.robot_ids[0], 30.0)
            rss = memory.stop()
            time.sleep(0.1)   # the finish event may still be on its way to us
        world = run.last_json("world")
    finally:
        run.stop()
    if "start" not in clock.marks or "finish" not in clock.marks:
        raise BenchError(f"the world's run events did not arrive ({sorted(clock.marks)}): {run.log_tail('world')}")
    return speed_record("zenoh", robots, world["ticks"], clock.marks["finish"] - clock.marks["start"], run.scenario,
                        rejected=world["rejected"], **rss)


def bench_floor(robots: int, ticks: int, workdir: Path, record_to: Path | None = None) -> tuple[dict, dict]:
    """The bare floor for `robots` agent processes; with `record_to`, a recorder process records it.

    Returns (the floor world's result, the published counts per key of the world and every agent); the result
    has `recorded` (messages per key read back from the file) and `recorder_exit` when recording.
    """
    run = _Run(workdir, robots)
    world_argv = _python("tools.cli.floor", "world", "--robots", str(robots), "--ticks", str(ticks),
                         "--listen", run.endpoint, "--namespace", run.namespace)
    if run.scenario_file is not None:
        world_argv += ["--scenario", str(run.scenario_file)]
    if record_to is not None:
        world_argv += ["--wait-recorder"]
    try:
        run.group.start("world", world_argv)
        run.wait_listening("world")
        if record_to is not None:
            run.group.start("recorder", _python("tools", "record", "-o", str(record_to), "--namespace",
                                                run.namespace, "--connect", run.endpoint))
        for robot_id in run.robot_ids:
            run.group.start(robot_id, _python("tools.cli.floor", "agent", "--id", robot_id, "--connect",
                                              run.endpoint, "--namespace", run.namespace, "--wait",
                                              str(_PROCESS_WAIT_SECONDS)))
        memory = PeakRss(run.group.children[run.robot_ids[0]].pid)
        run.wait_exit("world", _process_timeout(ticks, robots))
        if record_to is not None:   # stopped as soon as the run is over, as `vchain run` does
            run.group.signal("recorder", signal.SIGINT)
            run.wait_exit("recorder", 60.0)
            recorder_exit = time.monotonic()
        for robot_id in run.robot_ids:
            run.wait_exit(robot_id, 30.0)
        peak_rss = memory.stop()
        result = run.last_json("world")
        published = Counter(result["published"])
        for robot_id in run.robot_ids:
            published.update(run.last_json(robot_id)["published"])
    finally:
        run.stop()
    result["memory"] = peak_rss
    result["scenario"] = run.scenario
    if record_to is not None:
        result["recorded"] = recorded_counts(record_to, run.keys)
        result["recorder_exit"] = recorder_exit
    return result, dict(published)


def recorded_counts(path: Path, keys: wire.Keys) -> dict[str, int]:
    """Messages per key of the run's namespace in the recording, read back with the real reader. The world config
    the recorder asked for itself, and channels it derives for viewers (outside the namespace), are no one's
    publications."""
    from tools.recording.reader import read_recording

    prefix = keys.ns + "/"
    counts = Counter(topic for topic, _, _ in read_recording(path) if topic.startswith(prefix))
    counts.pop(keys.config, None)
    return dict(counts)


def floor_record(result: dict) -> dict:
    return speed_record("zenoh-floor", result["robots"], result["ticks"], result["wall_seconds"], result["scenario"],
                        obs_bytes=result["obs_bytes"], **result["memory"])


# ---------------------------------------------------------------- the whole benchmark
def run_benchmark(plan: BenchPlan, say=lambda text: None) -> list[dict]:
    """Every configuration of the plan, in order; returns one record per configuration."""
    records: list[dict] = []
    for robots in plan.inproc:
        seconds = sim_seconds_for(robots, plan.sim_seconds)
        say(f"in-process, {robots} robots, {seconds:g} simulated s ...")
        records.append(bench_inproc(robots, seconds, plan.seed))
        say(_progress_line(records[-1]))
    with tempfile.TemporaryDirectory(prefix="vchain-bench-") as tmp:
        workdir = Path(tmp)
        for robots in plan.zenoh:
            seconds = sim_seconds_for(robots, plan.sim_seconds)
            runs, floors = [], []
            for repeat in range(plan.repeats):   # alternately, so that both see the same moods of the machine
                of = f" ({repeat + 1} of {plan.repeats})" if plan.repeats > 1 else ""
                say(f"Zenoh lockstep, world and {robots} agent processes, {seconds:g} simulated s{of} ...")
                runs.append(bench_zenoh(robots, seconds, workdir, plan.seed))
                say(_progress_line(runs[-1]))
                ticks = runs[-1]["ticks"]
                say(f"bare Zenoh floor, {robots} agent processes, {ticks} ticks{of} ...")
                floors.append(floor_record(bench_floor(robots, ticks, workdir)[0]))
                say(_progress_line(floors[-1]))
            records += [median_run(runs), median_run(floors)]
        if plan.recorder and plan.zenoh:
            records.append(_bench_recorder(records, min(plan.zenoh), workdir, say))
    add_floor_fractions(records)
    return records


def _bench_recorder(records: list[dict], robots: int, workdir: Path, say) -> dict:
    """A recorder process recording the fastest lockstep run there is: the bare floor."""
    free = next(r for r in records if r["transport"] == "zenoh-floor" and r["robots"] == robots)
    say(f"recorder on the bare floor, {robots} agent processes, {free['ticks']} ticks ...")
    result, published = bench_floor(robots, free["ticks"], workdir, record_to=workdir / "recorder.mcap")
    record = recorder_record(result, published, result["recorded"], result["recorder_exit"], free)
    say(f"  {record['messages']} messages recorded, {record['lost']} lost, {record['messages_per_s']} msg/s")
    return record


def _progress_line(record: dict) -> str:
    return (f"  {record['ticks_per_s']:.0f} ticks/s, {record['realtime_factor']:g}x real time "
            f"({record['ticks']} ticks in {record['wall_seconds']:.2f} s)")


# ---------------------------------------------------------------- output
def format_table(records: list[dict]) -> str:
    header = (f"{'transport':<12}{'robots':>7}{'ticks':>8}{'wall s':>9}{'ticks/s':>10}{'spread':>8}"
              f"{'x real time':>13}{'of floor':>10}{'agent MB':>10}{'anon MB':>9}  scenario")
    lines = [header]
    for r in (r for r in records if r["measure"] == "lockstep"):
        fraction = f"{r['floor_fraction']:.0%}" if "floor_fraction" in r else ""
        rss = f"{r['agent_peak_rss_mb']:.0f}" if "agent_peak_rss_mb" in r else ""
        anon = f"{r['agent_rss_split_mb']['anon']:.0f}" if "agent_rss_split_mb" in r else ""
        spread = f"±{r['spread']:.0%}" if len(r.get("runs_ticks_per_s", ())) > 1 else ""
        lines.append(f"{r['transport']:<12}{r['robots']:>7}{r['ticks']:>8}{r['wall_seconds']:>9.2f}"
                     f"{r['ticks_per_s']:>10.0f}{spread:>8}{r['realtime_factor']:>13.1f}{fraction:>10}{rss:>10}"
                     f"{anon:>9}  {r['scenario']}")
    for r in (r for r in records if r["measure"] == "recorder"):
        slowed = (f", the floor at {r['fraction_of_unrecorded']:.0%} of its speed unrecorded"
                  if "fraction_of_unrecorded" in r else "")
        lines.append(f"recorder: {r['messages']} of {r['expected_messages']} messages of a {r['robots']}-robot "
                     f"floor run kept ({r['lost']} lost) at {r['messages_per_s']} msg/s{slowed}; its file "
                     f"closed {r['drain_seconds']:.2f} s after the run (an idle recorder takes about 0.6 s to stop)")
    runs = max((len(r.get("runs_ticks_per_s", ())) for r in records), default=0)
    repeated = (f"Zenoh rows: the median of {runs} runs, each run followed by its floor run; spread: half the "
                "range of the runs over the median. " if runs > 1 else "")
    lines.append(f"(10 Hz control. {repeated}of floor: ticks/s over those of the bare Zenoh lockstep floor for the "
                 "same robot count. agent MB: peak resident memory (VmHWM) of agent process r0; anon MB: its own, "
                 "unshared part at the end (the rest is libraries and, once a message over 3 KB arrived, Zenoh's "
                 "shared-memory pool). Scenarios bench-*: the paper's world tiled, 12 robots a tile.)")
    return "\n".join(lines)


def plot_scaling(records: list[dict], path: Path) -> None:
    """Real-time factor against robot count, log-log: in-process, Zenoh lockstep and the bare floor."""
    import matplotlib
    import matplotlib.ticker
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    styles = {"inproc": ("in-process", "o-"), "zenoh": ("Zenoh lockstep (agent processes)", "s-"),
              "zenoh-floor": ("bare Zenoh floor (no simulation, no controller)", "^--")}
    figure, axes = plt.subplots(figsize=(7, 4.5))
    for transport, (label, style) in styles.items():
        points = sorted((r["robots"], r["realtime_factor"]) for r in records
                        if r["measure"] == "lockstep" and r["transport"] == transport)
        if points:
            axes.plot(*zip(*points), style, label=label)
    axes.axhline(1.0, color="grey", linewidth=0.8, linestyle=":")
    axes.set_xscale("log")
    axes.set_yscale("log")
    counts = sorted({r["robots"] for r in records if r["measure"] == "lockstep"})
    axes.set_xticks(counts, [str(n) for n in counts])   # the robot counts measured, not powers of ten
    axes.xaxis.set_minor_locator(matplotlib.ticker.NullLocator())
    axes.set_xlabel("robots")
    axes.set_ylabel("real-time factor (simulated s per wall s)")
    axes.set_title("vchain bench: scaling on this machine")
    axes.grid(True, which="both", linewidth=0.3)
    axes.legend()
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)
