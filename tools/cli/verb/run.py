"""`vchain run`: the world, one process per robot and the recorder (or the same cores in-process), with the summary
at the end."""
from __future__ import annotations

import json
import sys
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
    parser.add_argument("--checkpoint-every", type=positive_float, default=None, metavar="S",
                        help="with --clock lockstep: a checkpoint every S simulated seconds, from which --resume "
                             "goes on bit for bit after a kill: over Zenoh the world and every agent keep their own "
                             "in OUT/<run>/checkpoints (their last two), in-process the run keeps one, "
                             "OUT/<run>/checkpoint.pkl (default: none)")
    parser.add_argument("--resume", type=Path, default=None, metavar="RUNDIR",
                        help="go on with the run in RUNDIR (made with --checkpoint-every) from its newest whole "
                             "checkpoint, with the settings it was started with (other options are ignored): new "
                             "world, agent and recorder processes, the recording in a new segment (run.1.mcap, "
                             "...) that `vchain analyze` and `render` read with run.mcap as one run")
    parser.add_argument("--secure", action="store_true",
                        help="per-run credentials (one login per agent, the recorder and the operator) and Zenoh "
                             "access control on the world: each agent may only use its own keys, the recorder "
                             "only listens, only the operator may change task values (see docs/security.md); "
                             "the logins are in OUT/<run>/secure, the operator's for `vchain set-values "
                             "--zenoh-config OUT/<run>/secure/operator.json5`")


RUN_SETTINGS = "run.json"   # what --resume needs of a checkpointed run's options
_SAVED = ("robots", "ids", "first_index", "controller", "allocation", "qtables", "save_qtables", "wait", "scenario",
          "seed", "clock", "values", "speed", "record", "namespace", "checkpoint_every", "zenoh_config", "transport",
          "distraction_rate", "distraction_seconds", "distraction_seed")


def main(args) -> int:
    if args.resume is not None:
        return resume(args)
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
    check_checkpoints(args)
    run_dir = args.out / datetime.now().strftime("%Y%m%d-%H%M%S-%f")
    (run_dir / "logs").mkdir(parents=True)
    if args.save_qtables is None:
        args.save_qtables = run_dir / "qtables"
        args.save_qtables.mkdir()
    if args.checkpoint_every is not None:
        args.checkpoint_dir = run_dir / "checkpoints"
        save_settings(args, seconds, run_dir)
    if args.transport == "inproc":
        return spawn.run_in_process(args, robot_ids, circuits, seconds, run_dir, load_scenario(args))
    return spawn.run_processes(args, robot_ids, circuits, seconds, run_dir, listen, stop_on_signals())


def check_checkpoints(args) -> None:
    if args.checkpoint_every is None:
        return
    zenoh = args.transport == "zenoh"
    for refused, why in ((args.clock != "lockstep", "--clock lockstep"),
                         (zenoh and args.distraction_rate is not None, "--transport inproc with --distraction-rate"),
                         (args.secure, "no --secure")):
        if refused:
            raise UsageError(f"--checkpoint-every needs {why}")


def save_settings(args, seconds: float, run_dir: Path) -> None:
    settings = {name: getattr(args, name) for name in _SAVED}
    settings["sim_seconds"] = seconds
    (run_dir / RUN_SETTINGS).write_text(json.dumps(settings, indent=1, default=str))


def resume(args) -> int:
    """`vchain run --resume RUNDIR`: the run's own settings, new processes, from its newest whole checkpoint."""
    from world.protocol.checkpoints import CheckpointError, latest_tick

    run_dir = args.resume
    try:
        settings = json.loads((run_dir / RUN_SETTINGS).read_text())
        if not isinstance(settings, dict) or "sim_seconds" not in settings:
            raise ValueError(f"{RUN_SETTINGS} is not a run's settings")
        settings.setdefault("transport", "zenoh")   # run.json before in-process checkpoints
        if settings["transport"] == "zenoh":
            latest_tick(run_dir / "checkpoints")
    except (OSError, ValueError) as exc:   # CheckpointError is a ValueError, as a bad run.json is
        kind = "checkpoint" if isinstance(exc, CheckpointError) else RUN_SETTINGS
        raise UsageError(f"--resume {run_dir}: no {kind} of a run made with --checkpoint-every ({exc})") from None
    for name, value in settings.items():
        setattr(args, name, Path(value) if name in ("qtables", "save_qtables", "scenario", "zenoh_config")
                and value is not None else value)
    args.values = None if settings.get("values") is None else tuple(settings["values"])
    args.secure, args.checkpoint_dir, args.resuming = False, run_dir / "checkpoints", True
    if not args.record:
        print("warning: the run is not recorded, so its summary will be of the resumed part only", file=sys.stderr)
    robot_ids = spawn.group_ids(args, args.robots)
    circuits = spawn.allocation_circuits(args.allocation, len(robot_ids))
    if args.transport == "inproc":
        return spawn.run_in_process(args, robot_ids, circuits, settings["sim_seconds"], run_dir,
                                    load_scenario(args))
    listen = [f"tcp/127.0.0.1:{free_port()}"]
    return spawn.run_processes(args, robot_ids, circuits, settings["sim_seconds"], run_dir, listen,
                               stop_on_signals())
