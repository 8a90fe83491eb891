"""`vchain`: the command line. Each verb is one module of tools/cli/verb/ with `add_arguments(parser)` and
`main(args) -> int`; the argument types they share are in tools/cli/args.py.

An InputError (the engines' error for input they cannot work with, tools/errors.py; UsageError is the command
line's own) or a SessionError becomes one line on stderr and exit status 2. The verbs are imported only when the
parser is built, so `python -m tools.cli.floor` and `python -m tools.cli.security` load none of them; and a
command line that names its verb (`vchain agent ...`) imports that verb alone, so an agent process loads neither
the recorder nor the experiments.
"""
from __future__ import annotations

import argparse
import importlib
import logging
import sys

from tools.cli.args import EXIT_USAGE, Parser, one_line

# Command name -> module in tools/cli/verb/, in the order `vchain --help` lists them.
VERBS = {"run": "run", "world": "world", "agent": "agent", "agents": "agents", "record": "record", "view": "view",
         "analyze": "analyze", "info": "info", "recover": "recover", "play": "play", "render": "render",
         "export": "export", "set-values": "set_values", "bench": "bench", "experiment": "experiment",
         "calibrate": "calibrate", "sweep": "sweep"}
LOG_LEVELS = ("DEBUG", "INFO", "WARNING", "ERROR")


def verb_module(name: str):
    """The module of the verb `name` (tools/cli/verb/<module>.py), imported on first use."""
    return importlib.import_module(f"tools.cli.verb.{VERBS[name]}")


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The whole parser; with `only` (a verb's name) that verb's arguments alone, the others as bare names."""
    parser = Parser(prog="vchain", description="Multi-robot task allocation through vacancy chains "
                    "(Dahl, Mataric, Sukhatme) as a distributed Zenoh system.")
    parser.add_argument("--log-level", default="WARNING", choices=LOG_LEVELS)
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=Parser)
    for name in VERBS:
        if only is not None and name != only:
            commands.add_parser(name)   # still a valid choice, never parsed: its verb is not loaded
            continue
        module = verb_module(name)
        options = {"description": module.DESCRIPTION} if module.DESCRIPTION is not None else {}
        sub = commands.add_parser(name, help=module.HELP, add_help=getattr(module, "ADD_HELP", True), **options)
        module.add_arguments(sub)
        sub.set_defaults(verb=module)
    return parser


def named_verb(argv: list[str]) -> str | None:
    """The verb a command line names before any -h (after the global --log-level), else None."""
    tokens = iter(argv)
    for token in tokens:
        if token == "--log-level":
            next(tokens, None)
        elif token.startswith("--log-level="):
            continue
        else:
            return token if token in VERBS else None
    return None


def main(argv: list[str] | None = None) -> int:
    from tools.errors import InputError
    from world.protocol.session import SessionError

    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == "record":   # the recorder parses the rest itself
        return verb_module("record").run(argv[1:])
    args = build_parser(named_verb(argv)).parse_args(argv)
    logging.basicConfig(level=args.log_level, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    try:
        return args.verb.main(args)
    except (InputError, SessionError) as exc:
        print(f"vchain {args.command}: error: {one_line(exc)}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        return 130
