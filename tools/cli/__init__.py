"""`vchain`: the command line. Each verb is one module of tools/cli/verb/ with `add_arguments(parser)` and
`main(args) -> int`; the argument types they share are in tools/cli/args.py.

An InputError (the engines' error for input they cannot work with, tools/errors.py; UsageError is the command
line's own) or a SessionError becomes one line on stderr and exit status 2. The verbs are imported only when the
parser is built, so `python -m tools.cli.floor` and `python -m tools.cli.security` load none of them.
"""
from __future__ import annotations

import argparse
import logging
import sys

from tools.cli.args import EXIT_USAGE, Parser, one_line

def verb_modules() -> dict:
    """Command name -> its verb module, in the order `vchain --help` lists them."""
    from tools.cli.verb import (agent, agents, analyze, bench, calibrate, experiment, info, play, record, recover,
                                render, run, set_values, view, world)

    modules = {"run": run, "world": world, "agent": agent, "agents": agents, "record": record, "view": view,
               "analyze": analyze, "info": info, "recover": recover, "play": play, "render": render,
               "set-values": set_values, "bench": bench, "experiment": experiment, "calibrate": calibrate}
    return modules


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(prog="vchain", description="Multi-robot task allocation through vacancy chains "
                    "(Dahl, Mataric, Sukhatme) as a distributed Zenoh system.")
    parser.add_argument("--log-level", default="WARNING", choices=("DEBUG", "INFO", "WARNING", "ERROR"))
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=Parser)
    for name, verb in verb_modules().items():
        options = {"description": verb.DESCRIPTION} if verb.DESCRIPTION is not None else {}
        sub = commands.add_parser(name, help=verb.HELP, add_help=getattr(verb, "ADD_HELP", True), **options)
        verb.add_arguments(sub)
        sub.set_defaults(verb=verb)
    return parser


def main(argv: list[str] | None = None) -> int:
    from tools.errors import InputError
    from world.protocol.session import SessionError

    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == "record":   # the recorder parses the rest itself
        from tools.cli.verb import record
        return record.run(argv[1:])
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=args.log_level, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    try:
        return args.verb.main(args)
    except (InputError, SessionError) as exc:
        print(f"vchain {args.command}: error: {one_line(exc)}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        return 130
