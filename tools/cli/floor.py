"""`python -m tools.cli.floor world|agent ...`: the two sides of the bare Zenoh lockstep floor that `vchain bench`
starts as processes (tools/bench/zenoh_floor.py); each prints its result as one JSON line on stdout."""
from __future__ import annotations

import argparse
import json
import sys

from tools.bench.zenoh_floor import FloorError, run_agent, run_world
from tools.cli.args import Parser, endpoint, namespace, positive_int, robot_id


def _parser() -> argparse.ArgumentParser:
    parser = Parser(prog="python -m tools.cli.floor",
                    description="The bare Zenoh lockstep floor: the world/agent message pattern with no simulation "
                                "and no controller.")
    sides = parser.add_subparsers(dest="side", required=True, parser_class=Parser)
    world = sides.add_parser("world", help="the router that publishes observations and waits for commands")
    world.add_argument("--robots", type=positive_int, required=True)
    world.add_argument("--ticks", type=positive_int, required=True)
    world.add_argument("--listen", type=endpoint, required=True)
    world.add_argument("--scenario", help="TOML scenario whose observations are sent (default: the paper's)")
    world.add_argument("--wait-recorder", action="store_true", help="start only once a recorder is there")
    agent = sides.add_parser("agent", help="a client that answers each observation with a command")
    agent.add_argument("--id", type=robot_id, required=True)
    agent.add_argument("--connect", type=endpoint, required=True)
    agent.add_argument("--wait", type=float, default=30.0, help="seconds to wait for the world")
    for side in (world, agent):
        side.add_argument("--namespace", type=namespace, required=True)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run one side and print its result as one JSON line on stdout."""
    args = _parser().parse_args(argv)
    try:
        if args.side == "world":
            from world.protocol.scenario import ScenarioError, load
            try:
                scenario = load(args.scenario)
            except ScenarioError as exc:
                print(f"zenoh_floor: error: {exc}", file=sys.stderr)
                return 2
            result = run_world(args.robots, args.ticks, args.namespace, [args.listen], scenario,
                               args.wait_recorder)
        else:
            result = run_agent(args.id, args.namespace, [args.connect], args.wait)
    except FloorError as exc:
        print(f"zenoh_floor {args.side}: error: {exc}", file=sys.stderr)
        return 1
    print(json.dumps(result), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
