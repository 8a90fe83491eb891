"""`vchain world`: the world process alone (a Zenoh router): waits for --robots agents, then steps."""
from __future__ import annotations

import json
import sys

from tools.cli.args import (UsageError, add_checkpoints, add_duration, add_network, add_world_options,
                            check_checkpoint_args, load_scenario, positive_int, sim_seconds, stop_on_signals)
from world.protocol import checkpoints
from world.protocol.session import resolve_endpoints, tcp_port_in_use

HELP = "the world process alone (a Zenoh router)"
DESCRIPTION = "Simulate the arena; wait for --robots agents, then step."


def add_arguments(parser) -> None:
    add_world_options(parser)
    add_duration(parser, 3600.0)
    parser.add_argument("--robots", type=positive_int, default=1,
                        help="agents to wait for before simulated time starts (default: %(default)s)")
    parser.add_argument("--wait-recorder", action="store_true", help="also wait for a recorder before starting")
    add_network(parser, listen=True)
    add_checkpoints(parser, "go on from the newest whole checkpoint in DIR (the world's and its robots' files of "
                            "one tick), with the seed, namespace and scenario it was taken with; agents still "
                            "running roll back to it, new ones need `vchain agent --resume DIR`")
    parser.add_argument("--resume-tick", type=positive_int, default=None, metavar="T",
                        help="with --resume: the newest whole checkpoint of tick T or earlier instead")


def main(args) -> int:
    from world import node
    from world.checkpoint import SnapshotError

    scenario = load_scenario(args)
    listen = tuple(resolve_endpoints(args.listen, args.zenoh_config, "listen", "router"))
    for ep in listen:
        if tcp_port_in_use(ep):
            raise UsageError(f"cannot listen on {ep}: the port is in use")
    check_checkpoint_args(args)
    check_world_checkpoints(args)
    options = node.WorldOptions(scenario=scenario, seed=args.seed, namespace=args.namespace, listen=listen,
                                connect=tuple(args.connect or ()), clock=args.clock, speed=args.speed,
                                sim_seconds=sim_seconds(args, 3600.0), robots=args.robots,
                                wait_recorder=args.wait_recorder, zenoh_config=args.zenoh_config,
                                checkpoint_every_s=args.checkpoint_every or 0.0,
                                checkpoint_dir=args.checkpoint_dir or args.resume,
                                resume=None if args.resume is None else resumed_checkpoint(args, scenario))
    stop = stop_on_signals()
    try:
        loop = node.run(options, stop)
    except SnapshotError as exc:   # its physics does not replay to where it was: another code version
        raise UsageError(f"--resume {args.resume}: {exc}") from None
    print(json.dumps({"ticks": loop.world.tick, "robots": loop.world.robot_ids, "rejected": loop.rejects.total,
                      "published": sum(loop.published.values()), "published_by_key": loop.published,
                      "rejected_by_reason": loop.rejects.by_reason()}), file=sys.stderr)
    return 0


def check_world_checkpoints(args) -> None:
    if args.resume is not None and args.clock != "lockstep":
        raise UsageError("--resume needs --clock lockstep: a checkpoint is of a lockstep run")
    if args.resume is not None and args.checkpoint_dir not in (None, args.resume):
        raise UsageError("--resume DIR goes on writing its checkpoints into DIR: leave out --checkpoint-dir")
    fresh = args.checkpoint_dir if args.resume is None else None
    if fresh is not None and fresh.is_dir() and any(fresh.glob(f"*{checkpoints.SUFFIX}")):
        raise UsageError(f"--checkpoint-dir {fresh} holds another run's checkpoints: resume it with --resume, or "
                         f"give a new directory")


def resumed_checkpoint(args, scenario) -> dict:
    """The newest whole checkpoint in --resume, checked to be of this seed, namespace and scenario."""
    from world.node import WORLD_CHECKPOINT_VERSION

    try:
        tick, snapshot = checkpoints.latest_tick(args.resume, args.resume_tick)
    except checkpoints.CheckpointError as exc:
        raise UsageError(f"--resume: {exc}") from None
    if snapshot.get("version") != WORLD_CHECKPOINT_VERSION:
        raise UsageError(f"--resume {args.resume}: its checkpoint of tick {tick} is of version "
                         f"{snapshot.get('version')!r}; this code reads {WORLD_CHECKPOINT_VERSION}")
    for name, value in (("seed", args.seed), ("namespace", args.namespace)):
        if snapshot.get(name) != value:
            raise UsageError(f"--resume {args.resume}: its checkpoint of tick {tick} is of --{name} "
                             f"{snapshot.get(name)}, not {value}")
    if snapshot["loop"]["world"]["scenario"] != scenario.to_dict():
        raise UsageError(f"--resume {args.resume}: its checkpoint of tick {tick} is of another scenario")
    return snapshot

