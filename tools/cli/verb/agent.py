"""`vchain agent`: one robot agent process; it sees only its own observations and answers with commands."""
from __future__ import annotations

from pathlib import Path

from tools.cli.args import (UsageError, add_agent_options, add_checkpoints, add_network, check_checkpoint_args,
                            positive_float, positive_int, robot_id, stop_on_signals)
from world.protocol.session import ConfigFileError, load_config_file, per_robot_config, resolve_endpoints

HELP = "one robot agent process"
DESCRIPTION = ("One robot: sees only its own observations and answers with commands. If the world goes away the "
               "agent waits, and rejoins a world that comes back once it has read its config (another map with the "
               "same tasks is taken on, keeping the Q-table). Exit status: 0 at the run's end or on SIGINT/SIGTERM, "
               "2 bad input, 3 the world went away (with --exit-on-world-loss) or came back without answering, 4 a "
               "world came back with other tasks, 5 --resume found no checkpoint of the tick the world resumed "
               "from. With --checkpoint-dir, an agent whose world goes back in time (a world resumed from a "
               "checkpoint) rolls back to its own file of that tick.")


def add_arguments(parser) -> None:
    parser.add_argument("--id", type=robot_id, required=True, help="robot id, e.g. r3")
    add_agent_options(parser)
    parser.add_argument("--circuit", type=positive_int, default=1, help="with --controller static: the circuit")
    parser.add_argument("--seed", type=int, default=0, help="random seed (combined with the id)")
    parser.add_argument("--qtable", type=Path, help="start from this Q-table file")
    parser.add_argument("--save-qtable", type=Path, help="save the Q-table here on exit, SIGTERM and every 30 s")
    parser.add_argument("--save-every", type=positive_float, default=30.0, metavar="SECONDS",
                        help="with --save-qtable: seconds between periodic saves (default: %(default)s)")
    parser.add_argument("--exit-on-world-loss", action="store_true",
                        help="exit with status 3 when the world disappears, instead of waiting for it")
    add_checkpoints(parser, "start from this robot's file in DIR of the tick a resumed world goes on from "
                            "(`vchain world --resume DIR`); exit status 5 if there is none")
    add_network(parser)


def main(args) -> int:
    from robot_agent import node
    from robot_agent.policies import QTableError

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
    check_checkpoint_args(args)
    if args.resume is not None and args.checkpoint_dir not in (None, args.resume):
        raise UsageError("--resume DIR goes on writing its checkpoints into DIR: leave out --checkpoint-dir")
    if args.resume is not None and not args.resume.is_dir():
        raise UsageError(f"--resume {args.resume}: no such checkpoint directory")
    options = node.AgentOptions(
        robot_id=args.id, namespace=args.namespace,
        connect=tuple(resolve_endpoints(args.connect, zenoh_config, "connect", "client")),
        controller=args.controller, circuit=args.circuit, seed=args.seed, qtable=args.qtable,
        save_qtable=args.save_qtable, wait_seconds=args.wait, exit_on_world_loss=args.exit_on_world_loss,
        zenoh_config=zenoh_config, save_every_seconds=args.save_every,
        checkpoint_every_s=args.checkpoint_every or 0.0, checkpoint_dir=args.checkpoint_dir or args.resume,
        resume=args.resume is not None)
    stop = stop_on_signals()
    try:
        return node.run(options, stop)
    except QTableError as exc:
        raise UsageError(str(exc)) from None
    except TimeoutError as exc:
        raise UsageError(str(exc)) from None
