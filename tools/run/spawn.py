"""Spawning runs: the world, N agents and the recorder as OS processes (`vchain run`), N agents alone
(`vchain agents`), or the same cores in this process (`vchain run --transport inproc`); the summary at the end."""
from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from tools.analysis.states import format_table, summarize
from tools.errors import InputError
from tools.recording import segments
from tools.recording.reader import read_run, recorded_until
from world import protocol as wire
from world.protocol.session import as_tls, open_session, session_config

_AGENT_GRACE_SECONDS = 10.0


def group_ids(args, count: int) -> list[str]:
    if args.ids:
        return args.ids
    return [wire.robot_id_of(args.first_index + i) for i in range(count)]


@dataclass(frozen=True)
class RunConfigs:
    """The --zenoh-config file each process of a run gets (None: Zenoh's defaults)."""
    world: Path | None
    recorder: Path | None
    operator: Path | None       # the spawner's own session
    agents: dict[str, Path | None]


def run_configs(args, run_dir: Path, robot_ids: list[str], listen: list[str] = ()) -> RunConfigs:
    """With --secure, fresh logins, certificates (the world's for the hosts it listens on) and the world's access
    control; else --zenoh-config (if any) for everyone."""
    if not args.secure:
        return RunConfigs(args.zenoh_config, args.zenoh_config, args.zenoh_config,
                          {r: args.zenoh_config for r in robot_ids})
    from tools.run.security import OPERATOR_USER, RECORDER_USER, write_secure_run

    secure = write_secure_run(run_dir, wire.Keys(args.namespace), robot_ids, base=args.zenoh_config,
                              world_hosts=[endpoint_host(ep) for ep in listen])
    logins = secure.client_configs
    return RunConfigs(secure.world_config, logins[RECORDER_USER], logins[OPERATOR_USER],
                      {r: logins[r] for r in robot_ids})


def endpoint_host(endpoint: str) -> str:
    """The HOST of PROTO/HOST:PORT, without IPv6 brackets."""
    return endpoint.partition("/")[2].rpartition(":")[0].strip("[]")


def allocation_circuits(allocation: str | None, robots: int, circuits: int = 2) -> list[int]:
    """The circuit of each robot index for a static allocation such as '3:3' (high-value circuit first)."""
    if allocation is None:
        counts = [robots // circuits + (1 if c < robots % circuits else 0) for c in range(circuits)]
    else:
        try:
            counts = [int(part) for part in allocation.split(":")]
        except ValueError:
            raise InputError(f"--allocation: expected counts such as 3:3, got {allocation!r}") from None
        if len(counts) != circuits or any(c < 0 for c in counts) or sum(counts) != robots:
            raise InputError(f"--allocation {allocation} does not split {robots} robots over {circuits} circuits")
    return [c + 1 for c, n in enumerate(counts) for _ in range(n)]


def _python(*args: str) -> list[str]:
    return [sys.executable, "-m", "tools", *args]


def agent_argv(robot_id: str, circuit: int, args, connect: list[str], zenoh_config: Path | None = None) -> list[str]:
    argv = _python("agent", "--id", robot_id, "--controller", args.controller, "--circuit", str(circuit),
                   "--seed", str(args.seed), "--namespace", args.namespace, "--wait", str(args.wait))
    argv += _checkpoint_args(args)
    argv += _config_args(zenoh_config)   # a file name only: credentials never go on a command line `ps` shows
    for ep in connect:
        argv += ["--connect", ep]
    if args.qtables is not None:
        argv += ["--qtable", str(args.qtables / f"{robot_id}.json")]
    if args.save_qtables is not None:
        argv += ["--save-qtable", str(args.save_qtables / f"{robot_id}.json")]
    return argv


def check_qtable_dirs(args, robot_ids: list[str]) -> None:
    if args.qtables is not None:
        missing = [r for r in robot_ids if not (args.qtables / f"{r}.json").is_file()]
        if not args.qtables.is_dir() or missing:
            raise InputError(f"--qtables {args.qtables}: no Q-table for {', '.join(missing) or 'any robot'}")
    if args.save_qtables is not None:
        args.save_qtables.mkdir(parents=True, exist_ok=True)


class ProcessGroup:
    """Child processes in their own sessions, so a terminal Ctrl-C reaches only us and we stop them in order."""

    def __init__(self, log_dir: Path | None):
        self.log_dir = log_dir
        self.children: dict[str, subprocess.Popen] = {}

    def start(self, name: str, argv: list[str]) -> subprocess.Popen:
        out = open(self.log_dir / f"{name}.log", "wb") if self.log_dir else None
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        child = subprocess.Popen(argv, stdout=out or None, stderr=subprocess.STDOUT if out else None,
                                 stdin=subprocess.DEVNULL, start_new_session=True, env=env)
        if out:
            out.close()
        self.children[name] = child
        return child

    def signal(self, name: str, sig: int) -> None:
        child = self.children.get(name)
        if child is not None and child.poll() is None:
            child.send_signal(sig)

    def wait(self, names: list[str], timeout: float) -> None:
        deadline = time.monotonic() + timeout
        for name in names:
            child = self.children.get(name)
            if child is None:
                continue
            try:
                child.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                child.terminate()
                try:
                    child.wait(3.0)
                except subprocess.TimeoutExpired:
                    child.kill()
                    child.wait()

    def stop_all(self) -> None:
        for name in list(self.children):
            self.signal(name, signal.SIGTERM)
        self.wait(list(self.children), 5.0)


def _world_argv(args, listen: list[str], seconds: float, zenoh_config: Path | None) -> list[str]:
    argv = _python("world", "--robots", str(args.robots), "--seed", str(args.seed), "--clock", args.clock,
                   "--speed", str(args.speed), "--sim-seconds", str(seconds), "--namespace", args.namespace)
    argv += _config_args(zenoh_config)
    for ep in listen:
        argv += ["--listen", ep]
    for ep in args.connect or []:
        argv += ["--connect", ep]
    if args.scenario is not None:
        argv += ["--scenario", str(args.scenario)]
    if args.values is not None:
        argv += ["--values", ",".join(f"{v:g}" for v in args.values)]
    if args.record:
        argv += ["--wait-recorder"]
    return argv + _checkpoint_args(args)


def _resumed_segment(args, run_dir: Path) -> segments.Segment:
    """The recording segment of a run going on from its newest whole checkpoint that the recording reaches past."""
    from world.protocol.checkpoints import latest_tick

    tick, world = latest_tick(args.checkpoint_dir)
    recorded = recorded_until(run_dir) if args.record else None
    if recorded is not None and recorded <= world["stamp_ns"]:   # a recorder killed before its last flush
        try:
            tick, world = latest_tick(args.checkpoint_dir, at_most=tick - 1)
        except ValueError:
            print(f"warning: the recording ends at {recorded / 1e9:g} simulated s, before every checkpoint; "
                  f"it will miss what came between", file=sys.stderr)
    print(f"resuming {run_dir} at tick {tick} ({world['stamp_ns'] / 1e9:g} simulated s)", file=sys.stderr)
    return segments.add_next(run_dir, tick, world["stamp_ns"])


def _checkpoint_args(args) -> list[str]:
    """The world's and each agent's: where the run's checkpoints go, and with a resume, where it goes on from."""
    every = getattr(args, "checkpoint_every", None)
    if every is None:
        return []
    argv = ["--checkpoint-every", str(every), "--checkpoint-dir", str(args.checkpoint_dir)]
    return argv + (["--resume", str(args.checkpoint_dir)] if getattr(args, "resuming", False) else [])


class Monitor:
    """The spawner's own view: world events and progress, for the progress bar and the summary."""

    def __init__(self, keys: wire.Keys):
        self.keys = keys
        self.events: list = []
        self.progress: wire.Progress | None = None
        self.lock = threading.Lock()

    def on_event(self, sample) -> None:
        try:
            msg = wire.decode(sample.payload.to_bytes())
        except wire.ProtocolError:
            return
        with self.lock:
            self.events.append(msg)

    def on_progress(self, sample) -> None:
        try:
            self.progress = wire.decode(sample.payload.to_bytes(), wire.Progress)
        except wire.ProtocolError:
            pass


def _wait_for_token(session, key: str, child: subprocess.Popen, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if child.poll() is not None:
            raise InputError(f"the process that should offer {key} exited with status {child.returncode}")
        if any(reply.ok is not None for reply in session.liveliness().get(key, timeout=0.5)):
            return
        time.sleep(0.05)
    raise InputError(f"nothing offered {key} within {timeout:.0f} s")


def wait_for_listener(child: subprocess.Popen, endpoint: str, log: Path, timeout: float = 30.0) -> None:
    """Until the world accepts connections; if it dies first, say why in one line."""
    host, _, port = endpoint.partition("/")[2].rpartition(":")
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if child.poll() is not None:
            lines = log.read_text(errors="replace").strip().splitlines() if log.exists() else []
            raise InputError(f"the world exited with status {child.returncode}: "
                             f"{lines[-1] if lines else 'no output'} (log: {log})")
        try:
            socket.create_connection((host.strip("[]"), int(port)), timeout=0.5).close()
            return
        except OSError:
            time.sleep(0.05)
    raise InputError(f"the world did not listen on {endpoint} within {timeout:.0f} s (log: {log})")


def _progress_bar(monitor: Monitor, world: subprocess.Popen, seconds: float, stop: threading.Event) -> None:
    from tools.run.progress import move_to, progress_bar

    with progress_bar(total=round(seconds), unit="sim s", desc="simulating", smoothing=0.1) as bar:
        while world.poll() is None:
            progress = monitor.progress
            if progress is not None:
                phase = "stopping" if stop.is_set() else progress.phase
                move_to(bar, round(progress.stamp_ns / 1e9), f"{progress.robots} robots, {phase}")
            elif stop.is_set():
                bar.set_postfix_str("stopping", refresh=False)
            time.sleep(0.2)
        progress = monitor.progress
        if progress is not None:
            move_to(bar, round(progress.stamp_ns / 1e9), f"{progress.robots} robots, {progress.phase}")


def run_processes(args, robot_ids: list[str], circuits: list[int], seconds: float, run_dir: Path,
                  listen: list[str], stop: threading.Event) -> int:
    """`vchain run` over Zenoh: the world listening on `listen`, the recorder (with args.record) and one agent
    process per robot, logs in run_dir/logs; until the world ends or `stop` is set. Returns the exit status."""
    if args.secure:   # what the secure configs make of them (world/protocol/session.py): TLS on every link
        listen = [as_tls(ep) for ep in listen]
    connect = [ep.replace("0.0.0.0", "127.0.0.1") for ep in listen[:1]]
    configs = run_configs(args, run_dir, robot_ids, listen)
    segment = _resumed_segment(args, run_dir) if getattr(args, "resuming", False) else None
    group = ProcessGroup(run_dir / "logs" if segment is None else segment.log_dir(run_dir))
    keys = wire.Keys(args.namespace)
    monitor = Monitor(keys)
    distractor = None
    try:
        resume_tick = [] if segment is None else ["--resume-tick", str(segment.from_tick)]
        world = group.start("world", _world_argv(args, listen, seconds, configs.world) + resume_tick)
        wait_for_listener(world, connect[0], (group.log_dir or run_dir / "logs") / "world.log")
        with open_session(session_config("client", connect=connect, config_file=configs.operator), 15.0) as session:
            session.declare_subscriber(keys.all_events, monitor.on_event)
            session.declare_subscriber(keys.progress, monitor.on_progress)
            _wait_for_token(session, keys.alive_world, world, 15.0)
            recording = run_dir / ("run.mcap" if segment is None else segment.file)
            if args.record:
                group.start("recorder", _python("record", "-o", str(recording), "--namespace", args.namespace,
                                                "--connect", connect[0],
                                                *_config_args(configs.recorder)))
            print(f"world pid {world.pid} listening on {', '.join(listen)} (namespace {args.namespace})",
                  file=sys.stderr)
            if args.secure:
                print(f"secure run: logins in {configs.world.parent}; change task values with vchain set-values "
                      f"... --connect {connect[0]} --namespace {args.namespace} --zenoh-config {configs.operator}",
                      file=sys.stderr)
            for robot_id, circuit in zip(robot_ids, circuits):
                child = group.start(robot_id, agent_argv(robot_id, circuit, args, connect, configs.agents[robot_id]))
                print(f"robot {robot_id} pid {child.pid}", file=sys.stderr)
            print("kill -9 a robot's pid to make it break down; Ctrl-C stops the run", file=sys.stderr)
            distractor = _distractor(args, robot_ids, seconds, group, session, keys)
            watcher = threading.Thread(target=_forward_stop, args=(stop, group), daemon=True)
            watcher.start()
            _progress_bar(monitor, world, seconds, stop)
            if distractor is not None:
                distractor.release(then=signal.SIGTERM)
            group.wait(robot_ids, _AGENT_GRACE_SECONDS)
            group.signal("recorder", signal.SIGINT)
            group.wait(["recorder"], 30.0)
    finally:
        if distractor is not None:
            distractor.release()   # a stopped process would not hear SIGTERM
        group.stop_all()
    if segment is not None and args.record:   # the summary of the whole run: every segment, cut where each resumed
        return _report_events(read_run(run_dir / "run.mcap").events, run_dir, recording, world.returncode)
    return _report(monitor, run_dir, recording if args.record else None, world.returncode)


def run_in_process(args, robot_ids: list[str], circuits: list[int], seconds: float, run_dir: Path,
                   scenario) -> int:
    """`vchain run --transport inproc`: the same world and agent cores in this process, recorded to
    run_dir/run.mcap with args.record; the summary at the end. Returns the exit status."""
    from robot_agent.node import AgentOptions
    from tools.recording.recorder import RecordingWriter, world_config_payload
    from tools.run.inproc import Checkpoints, run_inproc
    from tools.run.progress import move_to, progress_bar

    options = [AgentOptions(robot_id=r, controller=args.controller, circuit=c, seed=args.seed,
                            qtable=None if args.qtables is None else args.qtables / f"{r}.json",
                            save_qtable=args.save_qtables / f"{r}.json")
               for r, c in zip(robot_ids, circuits)]
    monitor = Monitor(wire.Keys(args.namespace))
    resume = _inproc_resume(run_dir) if getattr(args, "resuming", False) else None
    segment = None if resume is None else _inproc_segment(run_dir, resume, scenario)
    recording = (run_dir / ("run.mcap" if segment is None else segment.file)) if args.record else None
    writer = RecordingWriter(recording, metadata={"namespace": args.namespace}) if recording else None
    checkpoints = None
    if getattr(args, "checkpoint_every", None) is not None:   # the recording holds every tick a snapshot has
        checkpoints = Checkpoints(run_dir / INPROC_CHECKPOINT, args.checkpoint_every,
                                  keep=writer.flush if writer is not None else lambda: None)
    if writer is not None:   # first, as the recorder writes the world's config reply over Zenoh
        writer.write(wire.Keys(args.namespace).config, world_config_payload(scenario))
    events_prefix = f"{args.namespace}/world/event/"

    def on_message(key: str, msg) -> None:
        if key.startswith(events_prefix):
            monitor.events.append(msg)

    with progress_bar(total=round(seconds), unit="sim s", desc="simulating (inproc)") as bar:
        def on_tick(loop) -> None:
            if loop.world.tick % 50 == 0:
                move_to(bar, round(loop.world.stamp_ns / 1e9))
        try:
            run_inproc(scenario, options, args.seed, seconds, args.namespace,
                       writer.write if writer is not None else None, on_tick, on_message,
                       distraction_plan(args, robot_ids, seconds), checkpoints, resume)
        finally:
            if writer is not None:
                writer.finish()
        move_to(bar, bar.total)
    if segment is not None and recording is not None:   # the summary of the whole run, as over Zenoh
        return _report_events(read_run(run_dir / "run.mcap").events, run_dir, recording, 0)
    return _report(monitor, run_dir, recording, 0)


INPROC_CHECKPOINT = "checkpoint.pkl"   # an in-process run's one snapshot, replaced at every checkpoint


def _inproc_resume(run_dir: Path) -> dict:
    from world.checkpoint import SnapshotError, read_snapshot

    try:
        return read_snapshot(run_dir / INPROC_CHECKPOINT)
    except SnapshotError as exc:
        raise InputError(f"--resume {run_dir}: {exc}") from None


def _inproc_segment(run_dir: Path, snapshot: dict, scenario) -> segments.Segment:
    tick = snapshot["loop"]["world"]["tick"]
    stamp_ns = tick * int(round(scenario.clock.dt * 1e9))
    print(f"resuming {run_dir} at tick {tick} ({stamp_ns / 1e9:g} simulated s)", file=sys.stderr)
    return segments.add_next(run_dir, tick, stamp_ns)


def distraction_plan(args, robot_ids: list[str], seconds: float) -> tuple:
    """The run's distractions (none without --distraction-rate), from its seed (or --distraction-seed): the same
    on both transports."""
    from tools.run.distraction import schedule

    rate = getattr(args, "distraction_rate", None)
    if rate is None:
        return ()
    seed = args.seed if getattr(args, "distraction_seed", None) is None else args.distraction_seed
    plan = schedule(robot_ids, rate, args.distraction_seconds, seconds, seed)
    shown = ", ".join(f"{d.robot_id} at {d.leave_s:.1f} s" for d in plan[:6]) + (" ..." if len(plan) > 6 else "")
    print(f"{len(plan)} distraction(s) of {args.distraction_seconds:g} simulated s scheduled: {shown}",
          file=sys.stderr)
    return plan


def _distractor(args, robot_ids: list[str], seconds: float, group: ProcessGroup, session, keys: wire.Keys):
    """With a distraction schedule, the callbacks that stop and continue the agents on it (on the operator's
    session: the world's state and events); else None."""
    plan = distraction_plan(args, robot_ids, seconds)
    if not plan:
        return None
    from tools.run.distraction import ProcessDistractor

    distractor = ProcessDistractor(plan, group.signal)
    session.declare_subscriber(keys.state, distractor.on_state)
    session.declare_subscriber(keys.all_events, distractor.on_event)
    return distractor


def _config_args(zenoh_config: Path | None) -> list[str]:
    return [] if zenoh_config is None else ["--zenoh-config", str(zenoh_config)]


def _forward_stop(stop: threading.Event, group: ProcessGroup) -> None:
    stop.wait()
    group.signal("world", signal.SIGINT)


def _report(monitor: Monitor, run_dir: Path, recording: Path | None, world_status: int | None) -> int:
    with monitor.lock:
        events = list(monitor.events)
    return _report_events(events, run_dir, recording, world_status)


def _report_events(events: list, run_dir: Path, recording: Path | None, world_status: int | None) -> int:
    summary = summarize(events)
    (run_dir / "summary.json").write_text(json.dumps(summary.to_json(), indent=1))
    print(format_table(summary))
    if recording is not None:
        print(f"recording: {recording}")
    print(f"run directory: {run_dir}")
    if world_status not in (0, None):
        print(f"the world exited with status {world_status}; see {run_dir / 'logs' / 'world.log'}", file=sys.stderr)
        return 1
    return 0


def run_agents(args, robot_ids: list[str], circuits: list[int], configs: dict[str, Path | None],
               stop: threading.Event) -> int:
    """`vchain agents`: one agent process per robot (with its --zenoh-config file in `configs`) until all have
    ended or `stop` is set; 1 when one of them failed."""
    connect = args.connect or []   # none given: each agent takes its file's endpoints, or the default
    group = ProcessGroup(args.logs)
    try:
        for robot_id, circuit in zip(robot_ids, circuits):
            child = group.start(robot_id, agent_argv(robot_id, circuit, args, connect, configs[robot_id]))
            print(f"robot {robot_id} pid {child.pid}", file=sys.stderr)
        while not stop.is_set() and any(c.poll() is None for c in group.children.values()):
            stop.wait(0.2)
    finally:
        group.stop_all()
    failed = {n: c.returncode for n, c in group.children.items() if c.returncode not in (0, -signal.SIGTERM)}
    for name, status in failed.items():
        print(f"agent {name} exited with status {status}", file=sys.stderr)
    return 1 if failed else 0
