"""`vchain play`: republish a recording on Zenoh with its original timing, like `ros2 bag play`."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from tools.cli.args import UsageError, add_zenoh_config, endpoint, namespace, positive_float
from tools.recording.info import truncation_line
from tools.recording.playback import DEFAULT_LISTEN, Control, Keyboard, PlayError, PlayOptions, play, select_topics
from tools.recording.reader import RecordingError, open_recording
from world import protocol as wire
from world.protocol.session import SessionError, file_endpoints, open_session, session_config, tcp_port_in_use

HELP = "republish a recording on Zenoh with its original timing (like ros2 bag play)"
DESCRIPTION = (
    "Republish a recording's payloads on Zenoh, byte for byte on their recorded keys, with the original timing "
    "(the deltas of log time, which is simulated time), like `ros2 bag play`. Without a world the replay looks "
    "like the live run to any subscriber: the player is a Zenoh router on --listen (default "
    f"{DEFAULT_LISTEN}, like the world) or, with only --connect, a client of that router; it declares the "
    "liveliness tokens of the world and of each recorded robot while the robot is in the run, answers the "
    "world's config query with the recorded config (so `vchain record --connect ...` records a replay whole) "
    "and refuses set-values. Space pauses and resumes when stdin is a terminal; SIGUSR1 does the same from a "
    "script; Ctrl-C stops.")


def _offset(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not 0 <= value < float("inf"):
        raise argparse.ArgumentTypeError(f"must be a number of seconds >= 0, got {text}")
    return value


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("recording", type=Path, help="the .mcap recording to play")
    parser.add_argument("--rate", type=positive_float, default=1.0, metavar="FACTOR",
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
    add_zenoh_config(parser)


def main(args) -> int:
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
            with Keyboard(control):
                result = play(options, info, session, control)
    except SessionError as exc:
        raise UsageError(f"cannot open Zenoh as a {mode} ({', '.join(options.listen or options.connect)}): "
                         f"{str(exc).split(' at /')[0]}") from None
    span = "" if result.first_s is None else f", simulated {result.first_s:.1f} s to {result.last_s:.1f} s"
    loops = f" over {result.loops} loops" if result.loops > 1 else ""
    print(f"vchain play: published {result.published:,} messages on {len(result.keys)} keys{span}{loops}"
          f"{' (stopped)' if result.interrupted else ''}", file=sys.stderr)
    return 0
