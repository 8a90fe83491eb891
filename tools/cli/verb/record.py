"""`vchain record -o FILE.mcap`: record every message of a run (<namespace>/**) into an MCAP file.

The recorder parses its own arguments (`vchain record` hands it the rest of the command line), so its errors end
with "(see --help)" and it can be told apart from the world's options.
"""
from __future__ import annotations

import argparse
import signal
import sys
import threading
import typing
from pathlib import Path

from tools.cli.args import add_zenoh_config, one_line
from tools.recording.recorder import record
from world.protocol import DEFAULT_NAMESPACE, Keys
from world.protocol.session import DEFAULT_ENDPOINT, SessionError, resolve_endpoints

HELP = "record the namespace to MCAP"
DESCRIPTION = None
ADD_HELP = False   # `vchain record --help` is the recorder's own


def add_arguments(parser) -> None:
    parser.add_argument("rest", nargs=argparse.REMAINDER)


def main(args) -> int:
    return run(args.rest)


class _OneLineParser(argparse.ArgumentParser):
    def error(self, message: str) -> typing.NoReturn:
        # a file name with a line break in it cannot split the error line
        self.exit(2, f"{self.prog}: error: {one_line(message)} (see --help)\n")


def record_parser() -> argparse.ArgumentParser:
    """The recorder's own parser (`vchain record ...`)."""
    parser = _OneLineParser(
        prog="vchain record",
        description="Record every message of a run (<namespace>/**) into an MCAP file, one msgpack channel "
                    "per key with a JSON Schema per message type; log time = 2024-01-01T00:00Z + simulated "
                    "time. The world waits for this recorder before it starts. Stop with Ctrl-C (SIGINT) "
                    "or SIGTERM; the file is flushed every second, so even a killed recorder leaves a "
                    "readable file (`vchain recover` makes it indexed again). The world's config (its "
                    "answer on <namespace>/world/config) is recorded first, so a recording describes its arena. "
                    "Beside the raw channels it writes JSON channels that the Foxglove app shows without "
                    "plugins: /arena and /scene (foxglove.SceneUpdate: walls, beacons, robots coloured by the "
                    "circuit of their last target), /robot/<id>/laser (foxglove.LaserScan), /tf "
                    "(foxglove.FrameTransforms), /robot/<id>/status and /group (Q-values, reward, avoidances, "
                    "h:l state, performance: plottable).")
    parser.add_argument("-o", "--output", required=True, type=Path, metavar="FILE.mcap",
                        help="the MCAP file to write (overwritten if it exists)")
    parser.add_argument("--namespace", default=DEFAULT_NAMESPACE,
                        help=f"the run's key namespace (default: {DEFAULT_NAMESPACE})")
    parser.add_argument("--connect", action="append", metavar="ENDPOINT",
                        help=f"the world's Zenoh endpoint; repeatable (default: {DEFAULT_ENDPOINT})")
    parser.add_argument("--wait", type=float, default=30.0, metavar="SECONDS",
                        help="how long to wait for the world to come up (default: 30)")
    parser.add_argument("--no-foxglove", dest="foxglove", action="store_false",
                        help="write only the raw msgpack channels, not the Foxglove channels beside them")
    add_zenoh_config(parser)
    return parser


def _argument_problem(args: argparse.Namespace) -> str | None:
    if args.output.is_dir():
        return f"output {args.output} is a directory"
    if not args.output.parent.is_dir():
        return f"output directory {args.output.parent} does not exist"
    try:
        Keys(args.namespace)
    except ValueError as exc:
        return str(exc)
    if not args.wait >= 0:
        return f"--wait must be a number of seconds >= 0, got {args.wait}"
    bad = [endpoint for endpoint in args.connect if "/" not in endpoint]
    if bad:
        return f"bad endpoint {bad[0]!r}: expected e.g. {DEFAULT_ENDPOINT}"
    return None


def _install_stop_handlers(stop: threading.Event, recording: threading.Event) -> None:
    def on_signal(signum, frame) -> None:
        if not recording.is_set():
            raise KeyboardInterrupt  # still connecting: nothing to save, just leave
        stop.set()
    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)


def _summary(counts: dict[str, int], output: Path, foxglove_counts: dict[str, int] | None = None) -> str:
    per_key = ", ".join(f"{key} {count}" for key, count in sorted(counts.items()))
    line = f"vchain record: {sum(counts.values())} messages on {len(counts)} keys in {output}" + (
        f" ({per_key})" if per_key else "")
    if foxglove_counts is not None:
        line += f"; Foxglove: {sum(foxglove_counts.values())} messages on {len(foxglove_counts)} channels"
    return line


def run(argv: list[str] | None = None) -> int:
    """`vchain record` with these arguments: record until SIGINT or SIGTERM; the exit status."""
    parser = record_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help (0) or a bad argument (2), already reported
        return exc.code if isinstance(exc.code, int) else 2
    args.connect = resolve_endpoints(args.connect, args.zenoh_config, "connect", "client")
    problem = _argument_problem(args)
    if problem:
        print(f"{parser.prog}: error: {problem}", file=sys.stderr)
        return 2
    stop, recording = threading.Event(), threading.Event()
    _install_stop_handlers(stop, recording)

    def on_ready() -> None:
        recording.set()
        print(f"{parser.prog}: writing {args.output} ({args.namespace}/** from {', '.join(args.connect)})",
              file=sys.stderr)
    try:
        writer = record(args.output, args.namespace, args.connect, stop, args.wait, on_ready=on_ready,
                        zenoh_config=args.zenoh_config, foxglove=args.foxglove)
    except SessionError as exc:
        print(f"{parser.prog}: error: no Zenoh router at {', '.join(args.connect)} after {args.wait:g} s: {exc}",
              file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"{parser.prog}: error: cannot write {args.output}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{parser.prog}: interrupted before recording started", file=sys.stderr)
        return 130
    if writer.foxglove_rejected:
        print(f"{parser.prog}: {writer.foxglove_rejected} messages could not be shown in Foxglove (kept raw)",
              file=sys.stderr)
    print(_summary(dict(writer.counts), args.output, writer.foxglove_counts if args.foxglove else None),
          file=sys.stderr)
    return 0

