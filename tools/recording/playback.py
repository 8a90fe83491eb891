"""`vchain play`: republish a recording on Zenoh with its original timing, like `ros2 bag play`.

Without a world, a replay looks like the live run to any subscriber: the player is a Zenoh router (or a client),
declares the liveliness tokens of the world and of each recorded robot while it is in the run, answers the
world's config query with the recorded config, and publishes every recorded payload byte for byte on its key.
"""
from __future__ import annotations

import os
import select
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from tools.recording.reader import RecordingInfo, epoch_of, read_messages
from world import protocol as wire

NS_PER_S = 1_000_000_000
DEFAULT_LISTEN = "tcp/127.0.0.1:7447"
LINGER_SECONDS = 0.5      # after the last put: BLOCK queues it, the session must live until it is sent
STATUS_EVERY_SECONDS = 0.25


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


class Keyboard:
    """Space toggles pause while stdin is a terminal (cbreak mode, restored on exit)."""

    def __init__(self, control: Control):
        self.control = control
        self.saved = None
        self.thread: threading.Thread | None = None
        self.done = threading.Event()

    def __enter__(self) -> Keyboard:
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
    for _, _, payload in read_messages(info, [key], 0):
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
            for topic, log_time, payload in read_messages(info, topics, starting_at):
                rec = log_time if last_rec is None else max(log_time, last_rec)   # never back in time
                last_rec = rec
                if origin_rec is None:
                    origin_wall, origin_rec = time.monotonic(), rec
                due = origin_rec, origin_wall

                def deadline(rec=rec, due=due, pause_base=pause_base) -> float:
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
