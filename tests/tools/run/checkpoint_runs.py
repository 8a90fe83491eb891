"""The in-process runs of the checkpoint tests, and the resumed one as its own process (`python -m` this module).

A run is described by a small dict (robots, controller, seed, seconds, distraction rate) so that the resuming
process builds the same arguments from it alone; what a run produced comes back as an `Outcome`.
"""
from __future__ import annotations

import json
import pickle
import subprocess
import sys
from dataclasses import asdict, dataclass
from pathlib import Path

from tools.run.distraction import schedule
from tools.run.inproc import Checkpoints, default_agents, run_inproc
from world import protocol as wire
from world.checkpoint import read_snapshot
from world.protocol.scenario import Scenario

PAPER = Scenario()


@dataclass
class Outcome:
    payloads: list[tuple[str, bytes]]   # every (key, payload) published, in order
    qtables: dict[str, list]            # each robot's final Q-table
    world: bytes                        # the final world state, encoded
    avoidances: dict[str, int]


class Stop(Exception):
    """Raised from on_tick: the run is killed at that tick boundary."""


def arguments(run: dict, qtables: Path | None) -> tuple:
    """run_inproc's scenario, agents, seed and seconds, and its keyword arguments, for the run `run`."""
    agents = default_agents(run["robots"], run["controller"], run["seed"], save_qtables=qtables)
    kw = {}
    if run.get("distraction_rate"):
        ids = [a.robot_id for a in agents]
        kw["distractions"] = schedule(ids, run["distraction_rate"], 30.0, run["seconds"], run["seed"])
    return (PAPER, agents, run["seed"], run["seconds"]), kw


def run_to_end(run: dict, qtables: Path | None = None, **extra) -> Outcome:
    """The run from its start (or from `resume`, in extra) to its end."""
    payloads: list[tuple[str, bytes]] = []
    if qtables is not None:
        qtables.mkdir(parents=True, exist_ok=True)
    args, kw = arguments(run, qtables)
    result = run_inproc(*args, sink=lambda key, payload: payloads.append((key, payload)), **kw, **extra)
    return Outcome(payloads, {rid: agent.policy.q.tolist() for rid, agent in result.agents.items()},
                   wire.encode(result.loop.world.state()),
                   {rid: agent.tally.avoidances for rid, agent in result.agents.items()})


def run_until_snapshot(run: dict, tick: int, path: Path) -> list[tuple[str, bytes]]:
    """The run stopped just past the snapshot it takes at `tick` (into `path`); what it had published by the
    snapshot."""
    payloads: list[tuple[str, bytes]] = []
    args, kw = arguments(run, None)

    def stop(loop) -> None:
        if loop.world.tick > tick:
            raise Stop

    keep = Checkpoints(path, tick * PAPER.clock.dt, keep=lambda: list(payloads))
    try:
        run_inproc(*args, sink=lambda key, payload: payloads.append((key, payload)), on_tick=stop,
                   checkpoints=keep, **kw)
    except Stop:
        return read_snapshot(path)["kept"]
    raise AssertionError(f"the run ended before tick {tick}")


def resume_elsewhere(run: dict, snapshot: Path, out: Path, qtables: Path) -> Outcome:
    """The run resumed from `snapshot` in a new Python process; its outcome (from the snapshot on)."""
    subprocess.run([sys.executable, "-m", __name__, json.dumps(run), str(snapshot), str(out), str(qtables)],
                   check=True, timeout=600, stdin=subprocess.DEVNULL)
    return Outcome(**pickle.loads(out.read_bytes()))


def main(run_json: str, snapshot: str, out: str, qtables: str) -> None:
    outcome = run_to_end(json.loads(run_json), Path(qtables), resume=read_snapshot(Path(snapshot)))
    Path(out).write_bytes(pickle.dumps(asdict(outcome)))   # as a dict: this module is __main__ here


if __name__ == "__main__":
    main(*sys.argv[1:])
