"""What every verb shares: the parser whose errors are one line, the argument types and option groups, the
scenario and duration of a command line, signal handling, and UsageError (exit status 2).

Like ros2bag's api/: the verbs use these; the engines know nothing of them.
"""
from __future__ import annotations

import argparse
import contextlib
import math
import os
import sys
import threading
import warnings
from pathlib import Path

from tools.errors import InputError
from world import protocol as wire

EXIT_USAGE = 2


class UsageError(InputError):
    """Bad input found by the command line itself: reported, as every InputError, as one line with exit status 2."""


# Every character str.splitlines() breaks at, shown escaped: user input (a file name) cannot split an error line.
_LINE_BREAKS = {ord(c): repr(c)[1:-1] for c in "\n\r\v\f\x1c\x1d\x1e\x85\u2028\u2029"}


def one_line(text: str) -> str:
    return str(text).translate(_LINE_BREAKS)


class Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line on stderr and exit status 2."""

    def error(self, message: str):
        self.exit(EXIT_USAGE, f"{self.prog}: error: {one_line(message)}\n")


def positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text}")
    return value


def non_negative_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not 0 <= value < math.inf:
        raise argparse.ArgumentTypeError(f"must be zero or a positive number, got {text}")
    return value


def positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a whole number: {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {text}")
    return value


def circuit_values(text: str) -> tuple[float, ...]:
    try:
        values = tuple(float(part) for part in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected numbers such as 17,14; got {text!r}") from None
    if not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"values must be finite, got {text!r}")
    return values


def robot_id(text: str) -> str:
    if not wire.valid_robot_id(text):
        raise argparse.ArgumentTypeError(f"robot ids look like r0, r1, ...; got {text!r}")
    return text


def namespace(text: str) -> str:
    try:
        return wire.check_namespace(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def endpoint(text: str) -> str:
    proto, sep, rest = text.partition("/")
    if not sep or proto not in ("tcp", "udp", "quic", "tls", "ws", "unixsock-stream") or not rest:
        raise argparse.ArgumentTypeError(f"expected a Zenoh endpoint such as tcp/127.0.0.1:7447, got {text!r}")
    return text


def zenoh_config_file(text: str) -> Path:
    """A Zenoh json5 config file that loads (checked at parse time, so a bad one is a usage error)."""
    from world.protocol.session import ConfigFileError, load_config_file

    if "{id}" not in text:   # a per-robot path is checked once expanded, by the agent
        try:
            load_config_file(text)
        except ConfigFileError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
    return Path(text)


def add_zenoh_config(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--zenoh-config", type=zenoh_config_file, default=None, metavar="FILE",
                        help="Zenoh json5 config file (authentication, access control, TLS, ...); mode, scouting "
                             "and the agent's lease are set on top of it, and --listen/--connect replace its "
                             "endpoints (see deploy/README.md); for agents, {id} in the path is the robot id")


def add_network(parser: argparse.ArgumentParser, listen: bool = False) -> None:
    parser.add_argument("--namespace", type=namespace, default=wire.DEFAULT_NAMESPACE,
                        help="prefix of every key, so that two runs never cross (default: %(default)s)")
    parser.add_argument("--connect", type=endpoint, action="append", default=None, metavar="ENDPOINT",
                        help="Zenoh endpoint to connect to, e.g. tcp/HOST:7447 (repeatable)")
    if listen:
        parser.add_argument("--listen", type=endpoint, action="append", default=None, metavar="ENDPOINT",
                            help="Zenoh endpoint the world listens on (default: tcp/127.0.0.1:7447)")
    add_zenoh_config(parser)


def scheduler_address(text: str) -> str:
    """A Dask scheduler's address, tcp://HOST:PORT."""
    host, sep, port = text.removeprefix("tcp://").rpartition(":")
    if not text.startswith("tcp://") or not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise argparse.ArgumentTypeError(f"expected a Dask scheduler address such as tcp://HOST:8786, got {text!r}")
    return text


def add_engine_options(parser: argparse.ArgumentParser) -> None:
    """--jobs and --scheduler: where a batch of trials runs (tools/experiments/engine.py)."""
    parser.add_argument("--jobs", type=positive_int, default=None, metavar="N",
                        help="trials run at once on this machine, one single-threaded Dask worker process each "
                             f"(default: the CPU count, {os.cpu_count() or 1}); an error with --scheduler")
    parser.add_argument("--scheduler", type=scheduler_address, default=None, metavar="tcp://HOST:PORT",
                        help="run the trials on the workers of this Dask scheduler (started with `dask scheduler` "
                             "and `dask worker`, deploy/dask.md) instead of on local worker processes")


def engine_settings(args) -> dict:
    """Engine(**engine_settings(args)); --jobs with --scheduler is a UsageError."""
    if args.jobs is not None and args.scheduler is not None:
        raise UsageError("--jobs sets the local worker processes; with --scheduler the cluster's workers run the "
                         "trials (give one of the two)")
    return {"jobs": args.jobs, "scheduler": args.scheduler}


def add_duration(parser: argparse.ArgumentParser, default_seconds: float) -> None:
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--sim-hours", type=positive_float, help="simulated hours to run")
    group.add_argument("--sim-seconds", type=positive_float,
                       help=f"simulated seconds to run (default: {default_seconds:g})")


def sim_seconds(args, default_seconds: float) -> float:
    if args.sim_hours:
        return args.sim_hours * 3600.0
    return args.sim_seconds or default_seconds


def add_world_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", type=Path, help="scenario TOML file (default: the paper's world)")
    parser.add_argument("--seed", type=int, default=0, help="random seed of the world (default: %(default)s)")
    parser.add_argument("--clock", choices=("lockstep", "realtime"), default="lockstep",
                        help="lockstep: step when every robot answered (deterministic, fast); "
                             "realtime: paced by the wall clock (default: %(default)s)")
    parser.add_argument("--values", type=circuit_values, default=None, metavar="R1,R2",
                        help="task value of each circuit at the start, e.g. 14,17 (default: the scenario's)")
    parser.add_argument("--speed", type=positive_float, default=1.0,
                        help="with --clock realtime: simulated seconds per wall second (default: %(default)s)")


def add_checkpoints(parser: argparse.ArgumentParser, resume_help: str) -> None:
    parser.add_argument("--checkpoint-every", type=positive_float, default=None, metavar="S",
                        help="with --clock lockstep: a checkpoint every S simulated seconds into --checkpoint-dir, "
                             "from which --resume goes on bit for bit (default: none)")
    parser.add_argument("--checkpoint-dir", type=Path, default=None, metavar="DIR",
                        help="the run's checkpoint directory, shared by the world and its agents")
    parser.add_argument("--resume", type=Path, default=None, metavar="DIR", help=resume_help)


def check_checkpoint_args(args) -> None:
    if args.checkpoint_every is not None and args.checkpoint_dir is None:
        raise UsageError("--checkpoint-every needs --checkpoint-dir")
    if args.checkpoint_every is not None and getattr(args, "clock", "lockstep") != "lockstep":
        raise UsageError("--checkpoint-every needs --clock lockstep: only a lockstep run has whole ticks to keep")


def add_agent_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--controller", choices=("vc", "random", "static"), default="vc",
                        help="vc: Q-learning vacancy chains; random; static: one fixed circuit (default: %(default)s)")
    parser.add_argument("--wait", type=positive_float, default=30.0,
                        help="seconds to wait for the world to come up (default: %(default)s)")


def add_agent_group_arguments(parser) -> None:
    add_agent_options(parser)
    parser.add_argument("--allocation", default=None, metavar="H:L",
                        help="with --controller static: robots per circuit, e.g. 3:3 (default: even split)")
    parser.add_argument("--qtables", type=Path, help="directory of Q-tables (<id>.json) to start from")
    parser.add_argument("--save-qtables", type=Path, help="directory to save each robot's Q-table into")
    parser.add_argument("--first-index", type=int, default=0, help="ids start at r<first-index> (default: 0)")
    parser.add_argument("--ids", type=robot_ids, help="exact robot ids, e.g. r0,r1,r3,r4,r5 (overrides the count)")


def robot_ids(text: str) -> list[str]:
    ids = [part.strip() for part in text.split(",") if part.strip()]
    bad = [r for r in ids if not wire.valid_robot_id(r)]
    if not ids or bad or len(set(ids)) != len(ids):
        raise argparse.ArgumentTypeError(f"expected distinct ids such as r0,r1,r3; got {text!r}")
    return ids


def load_scenario(args):
    """The scenario named on the command line, with --values applied; a bad one is a usage error."""
    from world.protocol.scenario import ScenarioError, load, validate

    try:
        scenario = load(args.scenario)
        return scenario if args.values is None else validate(scenario.with_values(args.values))
    except ScenarioError as exc:
        raise UsageError(str(exc)) from None


def check_kinds(scenario, robot_ids: list[str]) -> None:
    """A usage error if the scenario's robot kinds name a robot that the run does not have."""
    from world.protocol.scenario import ScenarioError

    try:
        scenario.check_robots(robot_ids)
    except ScenarioError as exc:
        raise UsageError(f"--scenario: {exc}") from None


def scenario_file(name: Path) -> Path:
    """The file of a scenario named on the command line (a path, or a packaged scenario's name), checked to load;
    a bad one is a usage error."""
    from world.protocol.scenario import ScenarioError, load, scenario_path

    try:
        load(name)
    except ScenarioError as exc:
        raise UsageError(str(exc)) from None
    return scenario_path(name).resolve()


def stop_on_signals() -> threading.Event:
    import signal

    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    return stop


@contextlib.contextmanager
def truncation_reported(prog: str):
    """Within this block a TruncatedRecordingWarning prints as one 'PROG: warning: ...' line on stderr."""
    from tools.recording.reader import TruncatedRecordingWarning

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", TruncatedRecordingWarning)
        try:
            yield
        finally:
            for warning in caught:
                if issubclass(warning.category, TruncatedRecordingWarning):
                    print(f"{prog}: warning: {warning.message}", file=sys.stderr)
                else:
                    warnings.showwarning(warning.message, warning.category, warning.filename, warning.lineno)
