"""`vchain run`: the world, one process per robot and the recorder (or the same cores in-process), with the summary
at the end."""
from __future__ import annotations

from datetime import datetime
from pathlib import Path

from tools.cli.args import (UsageError, add_agent_group_arguments, add_duration, add_network, add_world_options,
                            check_kinds, load_scenario, positive_float, positive_int, scenario_file, sim_seconds,
                            stop_on_signals)
from tools.run import spawn
from world.protocol.session import free_port, tcp_port_in_use

DISTRACTION_SECONDS = 60.0

HELP = "world, N agent processes and a recorder, with a summary at the end"
DESCRIPTION = ("Start the world, one OS process per robot and the recorder; print each robot's pid (kill -9 one to "
               "cause a breakdown); print the summary at the end.")


def add_arguments(parser) -> None:
    parser.add_argument("--robots", type=positive_int, default=6, help="number of robots (default: %(default)s)")
    add_agent_group_arguments(parser)
    add_world_options(parser)
    add_duration(parser, 3600.0)
    parser.add_argument("--record", dest="record", action="store_true", default=True,
                        help="record the whole namespace to OUT/run.mcap (default)")
    parser.add_argument("--no-record", dest="record", action="store_false", help="do not record")
    parser.add_argument("--transport", choices=("zenoh", "inproc"), default="zenoh",
                        help="zenoh: one OS process per robot (default); inproc: the same cores in this "
                             "process, no Zenoh (for batches; the same recording for the same seed)")
    parser.add_argument("--out", type=Path, default=Path("runs"),
                        help="directory under which a run directory is made (default: %(default)s)")
    add_network(parser, listen=True)
    parser.add_argument("--distraction-rate", type=positive_float, metavar="PER_HOUR",
                        help="distract each robot at random, this many times per hour of work (a Poisson schedule "
                             "from --seed, the same on both transports): over Zenoh SIGSTOP to its process, "
                             "SIGCONT when it is due back; in-process its agent leaves the loop and comes back")
    parser.add_argument("--distraction-seconds", type=positive_float, metavar="D",
                        help="how long each distraction lasts, in simulated seconds (default: 60)")
    parser.add_argument("--distraction-seed", type=int, metavar="N",
                        help="seed of the distraction schedule (default: --seed)")
    parser.add_argument("--secure", action="store_true",
                        help="per-run credentials (one login per agent, the recorder and the operator) and Zenoh "
                             "access control on the world: each agent may only use its own keys, the recorder "
                             "only listens, only the operator may change task values (see docs/security.md); "
                             "the logins are in OUT/<run>/secure, the operator's for `vchain set-values "
                             "--zenoh-config OUT/<run>/secure/operator.json5`")


def main(args) -> int:
    seconds = sim_seconds(args, 3600.0)
    if args.scenario is not None:   # a file, or a packaged scenario's name: the world process gets its path
        args.scenario = scenario_file(args.scenario)
    if args.out.exists() and not args.out.is_dir():
        raise UsageError(f"--out {args.out} is a file, not a directory")
    if args.secure and args.transport == "inproc":
        raise UsageError("--secure secures Zenoh sessions: it needs --transport zenoh")
    if args.distraction_rate is None and (args.distraction_seconds, args.distraction_seed) != (None, None):
        raise UsageError("--distraction-seconds and --distraction-seed need --distraction-rate")
    if args.distraction_seconds is None:
        args.distraction_seconds = DISTRACTION_SECONDS
    robot_ids = spawn.group_ids(args, args.robots)
    args.robots = len(robot_ids)
    check_kinds(load_scenario(args), robot_ids)
    circuits = spawn.allocation_circuits(args.allocation, args.robots)
    spawn.check_qtable_dirs(args, robot_ids)
    listen = args.listen or [f"tcp/127.0.0.1:{free_port()}"]
    for ep in listen:
        if tcp_port_in_use(ep):
            raise UsageError(f"cannot listen on {ep}: the port is in use")
    run_dir = args.out / datetime.now().strftime("%Y%m%d-%H%M%S-%f")
    (run_dir / "logs").mkdir(parents=True)
    if args.save_qtables is None:
        args.save_qtables = run_dir / "qtables"
        args.save_qtables.mkdir()
    if args.transport == "inproc":
        return spawn.run_in_process(args, robot_ids, circuits, seconds, run_dir, load_scenario(args))
    return spawn.run_processes(args, robot_ids, circuits, seconds, run_dir, listen, stop_on_signals())
