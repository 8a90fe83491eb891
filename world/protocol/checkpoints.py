"""A run's checkpoint directory, shared by the world, its agents and `vchain run`: one file per process and tick.

At a checkpoint tick T the world writes `world-T.pkl` once every robot has answered tick T, and each agent writes
`<robot id>-T.pkl` after its answer to tick T is computed and before it is sent, so a world file of tick T means
that the agents' files of T are there too. Each process keeps its own last KEEP files, so a kill between the agents'
files and the world's of a tick leaves the tick before it whole. A resume takes the newest tick whose world file and
whose present robots' files all exist (latest_tick).

The files are pickles, written and read by this code on one machine and never sent over the wire; unpickling runs
code, so never read a checkpoint directory that someone else could have written.
"""
from __future__ import annotations

import os
import pickle
from pathlib import Path

WORLD = "world"
KEEP = 2
SUFFIX = ".pkl"


class CheckpointError(ValueError):
    """A checkpoint file that cannot be read, or a directory without a whole checkpoint."""


def every_ticks(every_s: float, dt: float) -> int:
    """The checkpoint interval in ticks, the same for the world and its agents (at least one tick)."""
    return max(1, round(every_s / dt))


def file_of(directory: Path, owner: str, tick: int) -> Path:
    return Path(directory) / f"{owner}-{tick:010d}{SUFFIX}"


def write(directory: Path, owner: str, tick: int, snapshot: dict) -> Path:
    """`owner`'s snapshot of `tick`, replaced atomically (a kill mid-write leaves the last file whole); the owner's
    files before its last KEEP are removed."""
    path = file_of(directory, owner, tick)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomically(path, snapshot)
    for old in ticks_of(directory, owner)[:-KEEP]:
        file_of(directory, owner, old).unlink(missing_ok=True)
    return path


def write_atomically(path: Path, snapshot: dict) -> None:
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        pickle.dump(snapshot, f, protocol=pickle.HIGHEST_PROTOCOL)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def read(path: Path) -> dict:
    """A snapshot written by write (only ever one of ours: see the module docstring)."""
    try:
        with open(path, "rb") as f:
            snapshot = pickle.load(f)
    except (OSError, pickle.UnpicklingError, EOFError, AttributeError, ImportError) as exc:
        raise CheckpointError(f"{path}: not a readable snapshot ({exc})") from None
    if not isinstance(snapshot, dict):
        raise CheckpointError(f"{path}: not a snapshot")
    return snapshot


def ticks_of(directory: Path, owner: str) -> list[int]:
    """The ticks of `owner`'s files, oldest first."""
    prefix = f"{owner}-"
    found = []
    for path in Path(directory).glob(f"{prefix}*{SUFFIX}"):
        digits = path.name[len(prefix):-len(SUFFIX)]
        if digits.isdigit():
            found.append(int(digits))
    return sorted(found)


def latest_tick(directory: Path, at_most: int | None = None) -> tuple[int, dict]:
    """The newest whole checkpoint (of tick `at_most` or earlier, if given): its tick and the world's snapshot
    (which names the robots present)."""
    for tick in reversed(ticks_of(directory, WORLD)):
        if at_most is not None and tick > at_most:
            continue
        world = read(file_of(directory, WORLD, tick))
        if all(file_of(directory, robot, tick).is_file() for robot in world.get("robots", ())):
            return tick, world
    before = "" if at_most is None else f" of tick {at_most} or earlier"
    raise CheckpointError(f"{directory}: no checkpoint{before} with the world's file and all its robots' files")
