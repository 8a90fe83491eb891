"""`vchain play`: republish a recording on Zenoh with its original timing, like `ros2 bag play`.

Without a world, a replay looks like the live run to any subscriber: the player is a Zenoh router (or a client),
declares the liveliness tokens of the world and of each recorded robot while it is in the run, answers the
world's config query with the recorded config, and publishes every recorded payload byte for byte on its key.
"""
from __future__ import annotations

import argparse
import os
import select
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

from tools.info import RecordingInfo, epoch_of, open_recording, truncation_line
from tools.recorder import RecordingError, read_recording
from world import protocol as wire

NS_PER_S = 1_000_000_000
DEFAULT_LISTEN = "tcp/127.0.0.1:7447"
LINGER_SECONDS = 0.5      # after the last put: BLOCK queues it, the session must live until it is sent
STATUS_EVERY_SECONDS = 0.25

DESCRIPTION = (
    "Republish a recording's payloads on Zenoh, byte for byte on their recorded keys, with the original timing "
    "(the deltas of log time, which is simulated time), like `ros2 bag play`. Without a world the replay looks "
    "like the live run to any subscriber: the player is a Zenoh router on --listen (default "
    f"{DEFAULT_LISTEN}, like the world) or, with only --connect, a client of that router; it declares the "
    "liveliness tokens of the world and of each recorded robot while the robot is in the run, answers the "
    "world's config query with the recorded config (so `vchain record --connect ...` records a replay whole) "
    "and refuses set-values. Space pauses and resumes when stdin is a terminal; SIGUSR1 does the same from a "
    "script; Ctrl-C stops.")


@dataclass
class PlayOptions:
    recording: Path
    rate: float = 1.0
    loop: bool = False
    start_offset: float = 0.0
    topics: list[str] | None = None       # recorded keys or key expressions; None: every channel
    start_paused: bool = False
    wait_recorder: bool = False
    namespace: str | None = None          # republish under this namespace; None: the recording's
    listen: list[str] = field(default_factory=list)
    connect: list[str] = field(default_factory=list)


@dataclass
class PlayResult:
    published: int = 0
    keys: set[str] = field(default_factory=set)
    loops: int = 0
    first_s: float | None = None
    last_s: float | None = None
    interrupted: bool = False


class PlayError(ValueError):
    """Options that do not fit the recording (unknown topics, an offset past its end)."""


# ---------------------------------------------------------------- what to play
def _matches(pattern: str, topic: str) -> bool:
    if "*" not in pattern:
        return pattern == topic
    import zenoh
    try:
        return zenoh.KeyExpr(pattern).intersects(zenoh.KeyExpr(topic))
    except zenoh.ZError:
        return False


def select_topics(info: RecordingInfo, requested: list[str] | None, target_namespace: str) -> list[str]:
    """The recorded keys to publish: all, or those the requested keys or key expressions name.

    A request may use the recorded namespace or the target one. Raises PlayError naming what matches nothing.
    """
    # Only the raw channels, under the namespace: the Foxglove ones (/arena, ...) are drawn from them by the
    # recorder and are no Zenoh keys.
    recorded = sorted(t for t in info.channels if t.startswith(info.namespace + "/"))
    if not requested:
        return recorded
    source_prefix, target_prefix = info.namespace + "/", target_namespace + "/"
    chosen, unknown = set(), []
    for pattern in requested:
        as_recorded = (source_prefix + pattern[len(target_prefix):] if pattern.startswith(target_prefix)
                       and not pattern.startswith(source_prefix) else pattern)
        hits = {t for t in recorded if _matches(as_recorded, t)}
        if not hits:
            unknown.append(pattern)
        chosen |= hits
    if unknown:
        raise PlayError(f"unknown topic{'s' if len(unknown) > 1 else ''} {', '.join(unknown)}: not in "
                        f"{info.path} (its {len(recorded)} channels are listed by `vchain info {info.path}`)")
    return sorted(chosen)


def rename(topic: str, source_namespace: str, target_namespace: str) -> str:
    """A recorded key under the target namespace (keys outside the recorded namespace stay as they are)."""
    prefix = source_namespace + "/"
    return target_namespace + "/" + topic[len(prefix):] if topic.startswith(prefix) else topic


def _messages(info: RecordingInfo, topics: list[str], starting_at: int) -> Iterator[tuple[str, int, bytes]]:
    """(topic, log time, payload) in file order from `starting_at` on: through the index when there is one."""
    wanted = set(topics)
    if info.indexed:
        from mcap.reader import make_reader
        with open(info.path, "rb") as stream:
            reader = make_reader(stream)
            for _, channel, message in reader.iter_messages(topics=topics, starting_at=starting_at,
                                                            log_time_order=False):
                yield channel.topic, message.log_time, message.data
        return
    import warnings
    from tools.recorder import TruncatedRecordingWarning
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TruncatedRecordingWarning)   # said once, before playing
        for topic, log_time, payload in read_recording(info.path):
            if topic in wanted and log_time >= starting_at:
                yield topic, log_time, payload


class Presence:
    """Which robots are in the run at a recorded time, from the join and removal events."""

    def __init__(self, info: RecordingInfo):
        changes = [(t, robot, True) for t, robot in info.joins] + [(t, robot, False) for t, robot, _ in info.removals]
        changes.sort(key=lambda c: (c[0], not c[2]))   # a removal after a join at the same time
        self.changes = changes
        joined = {robot for _, robot in info.joins}
        self.always = [r for r in info.robots if r not in joined]   # seen on keys, never joined in the file

    def at(self, seconds: float) -> set[str]:
        present = set(self.always)
        for t, robot, joined in self.changes:
            if t > seconds:
                break
            (present.add if joined else present.discard)(robot)
        return present


# ---------------------------------------------------------------- pause, resume, stop
class Control:
    """Pause and stop, from the terminal (space), SIGUSR1 and SIGINT/SIGTERM."""

    def __init__(self, paused: bool):
        self.stop = threading.Event()
        self.lock = threading.Lock()
        self.paused = paused
        self.paused_since = time.monotonic() if paused else None
        self.paused_total = 0.0
        self.changed = threading.Event()

    def toggle(self) -> None:
        with self.lock:
            now = time.monotonic()
            if self.paused:
                self.paused_total += now - self.paused_since
                self.paused, self.paused_since = False, None
            else:
                self.paused, self.paused_since = True, now
        self.changed.set()

    def pause_offset(self) -> float:
        """Wall seconds spent paused so far (including a pause in progress)."""
        with self.lock:
            ongoing = time.monotonic() - self.paused_since if self.paused else 0.0
            return self.paused_total + ongoing

    def install_signals(self) -> None:
        signal.signal(signal.SIGINT, lambda *_: self.stop.set())
        signal.signal(signal.SIGTERM, lambda *_: self.stop.set())
        signal.signal(signal.SIGUSR1, lambda *_: self.toggle())


class _Keyboard:
    """Space toggles pause while stdin is a terminal (cbreak mode, restored on exit)."""

    def __init__(self, control: Control):
        self.control = control
        self.saved = None
        self.thread: threading.Thread | None = None
        self.done = threading.Event()

    def __enter__(self) -> _Keyboard:
        if not sys.stdin.isatty() or os.tcgetpgrp(sys.stdin.fileno()) != os.getpgrp():
            return self   # no terminal, or in the background (touching the terminal would stop us)
        import termios
        import tty
        fd = sys.stdin.fileno()
        self.saved = termios.tcgetattr(fd)
        tty.setcbreak(fd)   # keys one by one, no echo; Ctrl-C still signals
        self.thread = threading.Thread(target=self._read, args=(fd,), daemon=True)
        self.thread.start()
        return self

    def _read(self, fd: int) -> None:
        while not self.done.is_set():
            ready, _, _ = select.select([fd], [], [], 0.1)
            if ready:
                key = os.read(fd, 1)
                if key == b" ":
                    self.control.toggle()
                elif not key:
                    return

    def __exit__(self, *exc) -> None:
        self.done.set()
        if self.saved is not None:
            import termios
            if self.thread is not None:
                self.thread.join(0.5)
            termios.tcsetattr(sys.stdin.fileno(), termios.TCSADRAIN, self.saved)


class _Status:
    """A one-line progress display on a terminal's stderr; silent otherwise."""

    def __init__(self, info: RecordingInfo, rate: float):
        self.enabled = sys.stderr.isatty()
        self.info, self.rate = info, rate
        self.next = 0.0

    def show(self, seconds: float, published: int, paused: bool, force: bool = False) -> None:
        if not self.enabled or (not force and time.monotonic() < self.next):
            return
        self.next = time.monotonic() + STATUS_EVERY_SECONDS
        state = "paused  (space resumes)" if paused else f"playing x{self.rate:g} (space pauses)"
        sys.stderr.write(f"\r{state}  {seconds:8.1f} / {self.info.end_s or 0:.1f} s  {published:,} messages ")
        sys.stderr.flush()

    def done(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")


# ---------------------------------------------------------------- playing
class _World:
    """What the world offers besides its publications: liveliness tokens, the config queryable, set-values."""

    def __init__(self, session, keys: wire.Keys, info: RecordingInfo, config: bytes | None):
        self.session, self.keys = session, keys
        self.robot_tokens: dict[str, object] = {}
        self.queryables = []
        if config is not None:
            self.queryables.append(session.declare_queryable(keys.config, lambda q: q.reply(keys.config, config)))
            values = wire.decode(config, wire.WorldConfig).values
        else:
            values = ()
        refusal = wire.encode(wire.ValuesReply(False, values, f"this is a replay of {Path(info.path).name}: "
                                                              "its values cannot change"))
        self.queryables.append(session.declare_queryable(keys.set_values, lambda q: q.reply(keys.set_values, refusal)))
        self.world_token = session.liveliness().declare_token(keys.alive_world)

    def set_robots(self, robots: set[str]) -> None:
        for robot in sorted(set(self.robot_tokens) - robots):
            self.robot_tokens.pop(robot).undeclare()
        for robot in sorted(robots - set(self.robot_tokens)):
            self.robot_tokens[robot] = self.session.liveliness().declare_token(self.keys.alive_robot(robot))

    def close(self) -> None:
        self.set_robots(set())
        self.world_token.undeclare()
        for queryable in self.queryables:
            queryable.undeclare()


def _recorded_config(info: RecordingInfo) -> bytes | None:
    key = wire.Keys(info.namespace).config
    if key not in info.channels:
        return None
    for _, _, payload in _messages(info, [key], 0):
        return payload
    return None


def _wait_for_recorder(session, keys: wire.Keys, control: Control) -> bool:
    seen = threading.Event()
    import zenoh

    def on_token(sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            seen.set()
    watcher = session.liveliness().declare_subscriber(keys.alive_recorder, on_token, history=True)
    try:
        while not seen.wait(0.1):
            if control.stop.is_set():
                return False
        return True
    finally:
        watcher.undeclare()


def _sleep_until(deadline_of, control: Control, on_wait=lambda: None) -> bool:
    """Sleep until deadline_of() (re-evaluated: pauses move it), in short slices; False when stopped."""
    while not control.stop.is_set():
        on_wait()
        if control.paused:
            control.changed.wait(0.1)
            control.changed.clear()
            continue
        remaining = deadline_of() - time.monotonic()
        if remaining <= 0:
            return True
        control.stop.wait(min(remaining, 0.05))
    return False


def play(options: PlayOptions, info: RecordingInfo, session, control: Control,
         say=lambda text: print(text, file=sys.stderr)) -> PlayResult:
    """Play the recording on an open session until its end (or forever with loop) or until control.stop."""
    import zenoh

    target_ns = options.namespace or info.namespace
    keys = wire.Keys(target_ns)
    config_key = wire.Keys(info.namespace).config
    topics = [t for t in select_topics(info, options.topics, target_ns) if t != config_key]
    epoch = epoch_of(info)
    start_s = (info.start_s or 0.0) + options.start_offset
    starting_at = epoch + int(round(start_s * NS_PER_S))
    presence = Presence(info)
    world = _World(session, keys, info, _recorded_config(info))
    publishers: dict[str, object] = {}
    result = PlayResult()
    status = _Status(info, options.rate)
    try:
        world.set_robots(presence.at(start_s))
        if options.wait_recorder:
            say(f"vchain play: waiting for a recorder ({keys.alive_recorder})")
            if not _wait_for_recorder(session, keys, control):
                result.interrupted = True
                return result
        if control.paused:
            say("vchain play: paused: space or SIGUSR1 starts the replay")
        while not control.stop.is_set():
            result.loops += 1
            origin_wall = origin_rec = None
            pause_base = control.pause_offset()
            last_rec = None
            world.set_robots(presence.at(start_s))
            for topic, log_time, payload in _messages(info, topics, starting_at):
                rec = log_time if last_rec is None else max(log_time, last_rec)   # never back in time
                last_rec = rec
                if origin_rec is None:
                    origin_wall, origin_rec = time.monotonic(), rec
                due = origin_rec, origin_wall

                def deadline(rec=rec, due=due) -> float:
                    return due[1] + (rec - due[0]) / NS_PER_S / options.rate + control.pause_offset() - pause_base
                if not _sleep_until(deadline, control, lambda: status.show(
                        result.last_s or start_s, result.published, control.paused)):
                    break
                seconds = (rec - epoch) / NS_PER_S
                world.set_robots(presence.at(seconds))
                key = rename(topic, info.namespace, target_ns)
                publisher = publishers.get(key)
                if publisher is None:
                    publisher = session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
                    publishers[key] = publisher
                publisher.put(payload)
                result.published += 1
                result.keys.add(key)
                result.first_s = seconds if result.first_s is None else result.first_s
                result.last_s = seconds
                status.show(seconds, result.published, control.paused)
            if not options.loop or control.stop.is_set():
                break
        result.interrupted = control.stop.is_set()
        status.show(result.last_s or 0.0, result.published, False, force=True)
        status.done()
        control.stop.wait(LINGER_SECONDS)   # let BLOCK's queue drain before the session closes
    finally:
        for publisher in publishers.values():
            publisher.undeclare()
        world.close()
    return result


# ---------------------------------------------------------------- command line
def _rate(text: str) -> float:
    from tools.cli import positive_float
    return positive_float(text)


def _offset(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not 0 <= value < float("inf"):
        raise argparse.ArgumentTypeError(f"must be a number of seconds >= 0, got {text}")
    return value


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from tools.cli import endpoint, namespace

    parser.add_argument("recording", type=Path, help="the .mcap recording to play")
    parser.add_argument("--rate", type=_rate, default=1.0, metavar="FACTOR",
                        help="playback speed: 2 plays twice as fast as recorded (default: 1)")
    parser.add_argument("--loop", action="store_true", help="start again at the end, until Ctrl-C")
    parser.add_argument("--start-offset", type=_offset, default=0.0, metavar="SECONDS",
                        help="start this many simulated seconds into the recording (default: 0)")
    parser.add_argument("--topics", nargs="+", metavar="KEY",
                        help="play only these recorded keys; key expressions with * and ** are allowed, and "
                             "keys may be given under --namespace; put them after the recording (default: every "
                             "channel)")
    parser.add_argument("--start-paused", action="store_true",
                        help="start paused; space (on a terminal) or SIGUSR1 starts the replay")
    parser.add_argument("--wait-recorder", action="store_true",
                        help="wait for a `vchain record` on the namespace before playing, as the world does")
    parser.add_argument("--namespace", type=namespace, default=None,
                        help="replay into this namespace: every key's prefix is rewritten (default: the "
                             "recording's namespace)")
    parser.add_argument("--listen", type=endpoint, action="append", default=None, metavar="ENDPOINT",
                        help=f"be a Zenoh router listening here, like the world (default: {DEFAULT_LISTEN} "
                             "unless --connect is given); repeatable")
    parser.add_argument("--connect", type=endpoint, action="append", default=None, metavar="ENDPOINT",
                        help="connect to this Zenoh router (a client of it, unless --listen is given too); "
                             "repeatable")
    from tools.cli import add_zenoh_config
    add_zenoh_config(parser)


def cmd_play(args) -> int:
    from tools.cli import UsageError
    from world.protocol.session import SessionError, file_endpoints, open_session, session_config, tcp_port_in_use

    try:
        info = open_recording(args.recording)
    except RecordingError as exc:
        raise UsageError(str(exc)) from None
    options = PlayOptions(recording=args.recording, rate=args.rate, loop=args.loop, start_offset=args.start_offset,
                          topics=args.topics, start_paused=args.start_paused, wait_recorder=args.wait_recorder,
                          namespace=args.namespace, listen=list(args.listen or []), connect=list(args.connect or []))
    target_ns = options.namespace or info.namespace
    try:
        topics = select_topics(info, options.topics, target_ns)
    except PlayError as exc:
        raise UsageError(str(exc)) from None
    playable = [t for t in topics if t != wire.Keys(info.namespace).config]
    if info.messages == 0 or not playable:
        raise UsageError(f"{args.recording}: nothing to play (no recorded messages on the chosen keys)")
    if options.start_offset >= info.duration_s and options.start_offset > 0:
        raise UsageError(f"--start-offset {options.start_offset:g} s is past the end of the recording "
                         f"({info.duration_s:.1f} s long)")
    if not options.listen and not options.connect and args.zenoh_config:   # the file's endpoints, if any
        options.listen = file_endpoints(args.zenoh_config, "listen", "router")
        options.connect = [] if options.listen else file_endpoints(args.zenoh_config, "connect", "client")
    if not options.listen and not options.connect:
        options.listen = [DEFAULT_LISTEN]
    for ep in options.listen:
        if tcp_port_in_use(ep):
            raise UsageError(f"cannot listen on {ep}: the port is in use (a world or another player?)")
    if not info.complete:
        print(f"vchain play: warning: {truncation_line(info)}", file=sys.stderr)
    mode = "router" if options.listen else "client"
    control = Control(paused=options.start_paused)
    control.install_signals()
    try:
        with open_session(session_config(mode, listen=options.listen, connect=options.connect,
                                         config_file=args.zenoh_config),
                          5.0 if mode == "client" else 0.0) as session:
            where = ", ".join(options.listen or options.connect)
            print(f"vchain play: {args.recording} ({info.duration_s:.1f} s, {len(playable)} keys) into namespace "
                  f"{target_ns} as a Zenoh {mode} {'on' if options.listen else 'of'} {where}", file=sys.stderr)
            with _Keyboard(control):
                result = play(options, info, session, control)
    except SessionError as exc:
        raise UsageError(f"cannot open Zenoh as a {mode} ({', '.join(options.listen or options.connect)}): "
                         f"{str(exc).split(' at /')[0]}") from None
    span = "" if result.first_s is None else f", simulated {result.first_s:.1f} s to {result.last_s:.1f} s"
    loops = f" over {result.loops} loops" if result.loops > 1 else ""
    print(f"vchain play: published {result.published:,} messages on {len(result.keys)} keys{span}{loops}"
          f"{' (stopped)' if result.interrupted else ''}", file=sys.stderr)
    return 0
