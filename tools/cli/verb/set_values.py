"""`vchain set-values circuit1=14 circuit2=17`: change the task values of a running world."""
from __future__ import annotations

from tools.cli.args import UsageError, add_network
from world import protocol as wire
from world.protocol.session import open_session, resolve_endpoints, session_config

HELP = "change the task values of a running world"
DESCRIPTION = "e.g. vchain set-values circuit1=14 circuit2=17"


def add_arguments(parser) -> None:
    parser.add_argument("assignments", nargs="+", metavar="circuitN=VALUE")
    add_network(parser)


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


def main(args) -> int:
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
