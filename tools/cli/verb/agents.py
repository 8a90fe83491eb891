"""`vchain agents`: N robot agents as separate processes connected to a world (the spawn script of a second
machine)."""
from __future__ import annotations

from pathlib import Path

from tools.cli.args import UsageError, add_agent_group_arguments, add_network, positive_int, stop_on_signals
from tools.run import spawn
from world.protocol.session import ConfigFileError, load_config_file, per_robot_config

HELP = "spawn N agent processes (e.g. on a second machine)"
DESCRIPTION = "Start N robot agents as separate processes connected to a world."


def add_arguments(parser) -> None:
    parser.add_argument("--count", type=positive_int, required=True, help="number of agent processes")
    add_agent_group_arguments(parser)
    parser.add_argument("--seed", type=int, default=0, help="random seed (combined with each id)")
    parser.add_argument("--logs", type=Path, help="directory for each agent's log (default: inherit stderr)")
    add_network(parser)


def main(args) -> int:
    robot_ids = spawn.group_ids(args, args.count)
    circuits = spawn.allocation_circuits(args.allocation, len(robot_ids))
    spawn.check_qtable_dirs(args, robot_ids)
    if args.logs is not None:
        args.logs.mkdir(parents=True, exist_ok=True)
    configs = {r: per_robot_config(args.zenoh_config, r) for r in robot_ids}
    for robot_id, path in configs.items():
        if path is not None:
            try:
                load_config_file(path)
            except ConfigFileError as exc:
                raise UsageError(f"--zenoh-config for {robot_id}: {exc}") from None
    return spawn.run_agents(args, robot_ids, circuits, configs, stop_on_signals())
