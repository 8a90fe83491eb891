"""`vchain`: the command line. Each subcommand is a thin entry point that parses, validates and calls a run()."""
from __future__ import annotations

import argparse
import json
import logging
import math
import sys
import threading
from pathlib import Path

from world import protocol as wire

EXIT_USAGE = 2


class UsageError(Exception):
    """Bad input from the user: reported as one line with exit status 2."""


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


def add_agent_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--controller", choices=("vc", "random", "static"), default="vc",
                        help="vc: Q-learning vacancy chains; random; static: one fixed circuit (default: %(default)s)")
    parser.add_argument("--wait", type=positive_float, default=30.0,
                        help="seconds to wait for the world to come up (default: %(default)s)")


def build_parser() -> argparse.ArgumentParser:
    from tools import spawn

    parser = Parser(prog="vchain", description="Multi-robot task allocation through vacancy chains "
                    "(Dahl, Mataric, Sukhatme) as a distributed Zenoh system.")
    parser.add_argument("--log-level", default="WARNING", choices=("DEBUG", "INFO", "WARNING", "ERROR"))
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=Parser)

    run = commands.add_parser("run", help="world, N agent processes and a recorder, with a summary at the end",
                              description="Start the world, one OS process per robot and the recorder; print each "
                              "robot's pid (kill -9 one to cause a breakdown); print the summary at the end.")
    spawn.add_run_arguments(run)

    world = commands.add_parser("world", help="the world process alone (a Zenoh router)",
                                description="Simulate the arena; wait for --robots agents, then step.")
    add_world_options(world)
    add_duration(world, 3600.0)
    world.add_argument("--robots", type=positive_int, default=1,
                       help="agents to wait for before simulated time starts (default: %(default)s)")
    world.add_argument("--wait-recorder", action="store_true", help="also wait for a recorder before starting")
    add_network(world, listen=True)

    agent = commands.add_parser("agent", help="one robot agent process",
                                description="One robot: sees only its own observations and answers with commands. "
                                "If the world goes away the agent waits, and rejoins a world that comes back once "
                                "it has read its config (another map with the same tasks is taken on, keeping the "
                                "Q-table). Exit status: 0 at the run's end or on SIGINT/SIGTERM, 2 bad input, 3 the "
                                "world went away (with --exit-on-world-loss) or came back without answering, 4 a "
                                "world came back with other tasks.")
    agent.add_argument("--id", type=robot_id, required=True, help="robot id, e.g. r3")
    add_agent_options(agent)
    agent.add_argument("--circuit", type=positive_int, default=1, help="with --controller static: the circuit")
    agent.add_argument("--seed", type=int, default=0, help="random seed (combined with the id)")
    agent.add_argument("--qtable", type=Path, help="start from this Q-table file")
    agent.add_argument("--save-qtable", type=Path, help="save the Q-table here on exit, SIGTERM and every 30 s")
    agent.add_argument("--save-every", type=positive_float, default=30.0, metavar="SECONDS",
                       help="with --save-qtable: seconds between periodic saves (default: %(default)s)")
    agent.add_argument("--exit-on-world-loss", action="store_true",
                       help="exit with status 3 when the world disappears, instead of waiting for it")
    add_network(agent)

    agents = commands.add_parser("agents", help="spawn N agent processes (e.g. on a second machine)",
                                 description="Start N robot agents as separate processes connected to a world.")
    spawn.add_agents_arguments(agents)

    record = commands.add_parser("record", help="record the namespace to MCAP", add_help=False)
    record.add_argument("rest", nargs=argparse.REMAINDER)

    from tools import view
    view.add_arguments(commands.add_parser(
        "view", help="watch a running simulation live in the Foxglove app (WebSocket bridge)",
        description=view.DESCRIPTION))

    from tools import analysis
    analysis.add_arguments(commands.add_parser(
        "analyze", help="summary of an MCAP recording: states, deliveries, interference, vacancy chains",
        description=analysis.DESCRIPTION))

    from tools import info as recording_tools
    recording_tools.add_commands(commands)   # info, recover, play, render: recordings

    values = commands.add_parser("set-values", help="change the task values of a running world",
                                 description="e.g. vchain set-values circuit1=14 circuit2=17")
    values.add_argument("assignments", nargs="+", metavar="circuitN=VALUE")
    add_network(values)

    from tools import bench as benchmark
    bench = commands.add_parser("bench", help="ticks per second and real-time factor on this machine",
                                description="Ticks per second and real-time factor in-process, over Zenoh lockstep "
                                "(agents as processes) and on the bare Zenoh lockstep floor for several robot counts; "
                                "recorder throughput; an agent's peak memory. Progress on stderr.")
    benchmark.add_arguments(bench)

    from tools import experiments
    experiment = commands.add_parser("experiment", help="the paper's experiments (6.1-6.4) in parallel, with report",
                                     description="Run the paper's experiments as batches of trials in parallel, then "
                                     "write per-trial JSON, CSVs, figures and report.md (the paper's numbers next "
                                     "to ours, with a t-test per claim) into --out.")
    experiments.add_arguments(experiment)

    from tools import calibrate
    calibration = commands.add_parser(
        "calibrate", help="measure c(n, m), interference i(n, m) and slot values; check Eqs. 3 and 4",
        description="Run the static allocations m:6-m of six robots (m = 1..5), --repeats times each, in parallel "
        "in-process, and measure per circuit n and robot count m after the warm-up: deliveries per minute c(n, m), "
        "avoidances per traversal i(n, m), the slot value s(n, m) = r_n - p i(n, m) (Eq. 2) and the marginal slot "
        "value (c(n, m) - c(n, m-1)) r_n (Eq. 1). Prints the table and PASS/FAIL for Eq. 3, Eq. 4 and i(n, 3), "
        "i(n, 4) within 25% of the paper's 4 and 6; --out writes the calibration file that `vchain experiment "
        "... --calibration FILE` reads.")
    calibrate.add_arguments(calibration)
    return parser


def parse_values(assignments: list[str], circuits: int) -> tuple[float, ...]:
    values: dict[int, float] = {}
    for item in assignments:
        name, sep, number = item.partition("=")
        if not sep or not name.startswith("circuit") or not name[7:].isdigit():
            raise UsageError(f"expected circuitN=VALUE, got {item!r}")
        try:
            values[int(name[7:])] = float(number)
        except ValueError:
            raise UsageError(f"not a number in {item!r}") from None
    if sorted(values) != list(range(1, circuits + 1)):
        raise UsageError(f"give a value for each of circuit1..circuit{circuits}")
    return tuple(values[c] for c in range(1, circuits + 1))


def load_scenario(args):
    """The scenario named on the command line, with --values applied; a bad one is a usage error."""
    from world.protocol.scenario import ScenarioError, load, validate

    try:
        scenario = load(args.scenario)
        return scenario if args.values is None else validate(scenario.with_values(args.values))
    except ScenarioError as exc:
        raise UsageError(str(exc)) from None


def cmd_world(args) -> int:
    from world import node
    from world.protocol.session import resolve_endpoints, tcp_port_in_use

    scenario = load_scenario(args)
    listen = tuple(resolve_endpoints(args.listen, args.zenoh_config, "listen", "router"))
    for ep in listen:
        if tcp_port_in_use(ep):
            raise UsageError(f"cannot listen on {ep}: the port is in use")
    options = node.WorldOptions(scenario=scenario, seed=args.seed, namespace=args.namespace, listen=listen,
                                connect=tuple(args.connect or ()), clock=args.clock, speed=args.speed,
                                sim_seconds=sim_seconds(args, 3600.0), robots=args.robots,
                                wait_recorder=args.wait_recorder, zenoh_config=args.zenoh_config)
    stop = stop_on_signals()
    loop = node.run(options, stop)
    print(json.dumps({"ticks": loop.world.tick, "robots": loop.world.robot_ids, "rejected": loop.rejects.total,
                      "published": sum(loop.published.values()), "published_by_key": loop.published,
                      "rejected_by_reason": loop.rejects.by_reason()}), file=sys.stderr)
    return 0


def cmd_agent(args) -> int:
    from robot_agent import node
    from robot_agent.policies import QTableError
    from world.protocol.session import ConfigFileError, load_config_file, per_robot_config, resolve_endpoints

    zenoh_config = per_robot_config(args.zenoh_config, args.id)
    if zenoh_config is not None:
        try:
            load_config_file(zenoh_config)
        except ConfigFileError as exc:
            raise UsageError(f"--zenoh-config {exc}") from None
    if args.qtable is not None and not args.qtable.is_file():
        raise UsageError(f"{args.qtable}: no such Q-table file")
    if args.save_qtable is not None and not args.save_qtable.parent.is_dir():
        raise UsageError(f"{args.save_qtable.parent}: no such directory for --save-qtable")
    options = node.AgentOptions(
        robot_id=args.id, namespace=args.namespace,
        connect=tuple(resolve_endpoints(args.connect, zenoh_config, "connect", "client")),
        controller=args.controller, circuit=args.circuit, seed=args.seed, qtable=args.qtable,
        save_qtable=args.save_qtable, wait_seconds=args.wait, exit_on_world_loss=args.exit_on_world_loss,
        zenoh_config=zenoh_config, save_every_seconds=args.save_every)
    stop = stop_on_signals()
    try:
        return node.run(options, stop)
    except QTableError as exc:
        raise UsageError(str(exc)) from None
    except TimeoutError as exc:
        raise UsageError(str(exc)) from None


def cmd_analyze(args) -> int:
    from tools import analysis
    return analysis.cmd_analyze(args)


def cmd_set_values(args) -> int:
    from world.protocol.session import open_session, resolve_endpoints, session_config

    keys = wire.Keys(args.namespace)
    connect = resolve_endpoints(args.connect, args.zenoh_config, "connect", "client")
    config = session_config("client", connect=connect, config_file=args.zenoh_config)
    with open_session(config, 5.0) as session:
        circuits = None
        for reply in session.get(keys.config, timeout=5.0):
            if reply.ok is not None:
                circuits = len(wire.decode(reply.ok.payload.to_bytes(), wire.WorldConfig).values)
        if circuits is None:
            raise UsageError(f"no world answered on namespace {args.namespace!r}")
        request = wire.SetValues(parse_values(args.assignments, circuits))
        for reply in session.get(keys.set_values, payload=wire.encode(request), timeout=5.0):
            if reply.ok is not None:
                answer = wire.decode(reply.ok.payload.to_bytes(), wire.ValuesReply)
                if not answer.accepted:
                    raise UsageError(f"the world refused: {answer.error}")
                print("values set: " + ", ".join(f"circuit{i + 1}={v:g}" for i, v in enumerate(answer.values)))
                return 0
    raise UsageError("the world did not answer the value change")


def stop_on_signals() -> threading.Event:
    import signal

    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    return stop


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == "record":
        from tools import recorder
        return recorder.main(argv[1:])
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=args.log_level, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    from tools import spawn
    from world.protocol.session import SessionError

    from tools import bench
    from tools import experiments
    from tools import calibrate

    handlers = {"bench": bench.main, "run": spawn.cmd_run, "world": cmd_world, "agent": cmd_agent, "agents": spawn.cmd_agents,
                "analyze": cmd_analyze, "set-values": cmd_set_values,
                "experiment": experiments.cmd_experiment, "calibrate": calibrate.cmd_calibrate}
    from tools import info as recording_tools
    handlers.update(recording_tools.handlers())
    from tools import view
    handlers["view"] = view.cmd_view
    from tools import recorder   # `vchain --log-level X record ...`: the recorder parses the rest itself
    handlers["record"] = lambda args: recorder.main(args.rest)
    try:
        return handlers[args.command](args)
    except (UsageError, SessionError) as exc:
        print(f"vchain {args.command}: error: {one_line(exc)}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        return 130
