"""A run's checkpoint directory, shared by the world, its agents and `vchain run`: one file per process and tick.

At a checkpoint tick T the world writes `world-T.pkl` once every robot has answered tick T, and each agent writes
`<robot id>-T.pkl` after its answer to tick T is computed and before it is sent, so a world file of tick T means
that the agents' files of T are there too. Each process keeps its own last KEEP files, so a kill between the agents'
files and the world's of a tick leaves the tick before it whole. A resume takes the newest tick whose world file and
whose present robots' files all exist (latest_tick).

The files are pickles, written and read by this code on one machine and never sent over the wire; unpickling runs
code, so never read a checkpoint directory that someone else could have written.

A snapshot's read-only numpy arrays can go to an ArrayStore instead: an append-only file beside the snapshots that
holds each such array once, the snapshot keeping only where it is. The world's journal (world/physics.py) is such
arrays, and it is nearly all of a world snapshot.
"""
from __future__ import annotations

import os
import pickle
from pathlib import Path
from typing import BinaryIO

import numpy as np

WORLD = "world"
KEEP = 2
SUFFIX = ".pkl"
ARRAYS_SUFFIX = ".arrays"


class CheckpointError(ValueError):
    """A checkpoint file that cannot be read, or a directory without a whole checkpoint."""


def every_ticks(every_s: float, dt: float) -> int:
    """The checkpoint interval in ticks, the same for the world and its agents (at least one tick)."""
    return max(1, round(every_s / dt))


def file_of(directory: Path, owner: str, tick: int) -> Path:
    return Path(directory) / f"{owner}-{tick:010d}{SUFFIX}"


def write(directory: Path, owner: str, tick: int, snapshot: dict, store: ArrayStore | None = None) -> Path:
    """`owner`'s snapshot of `tick`, replaced atomically (a kill mid-write leaves the last file whole); the owner's
    files before its last KEEP are removed. `store` (store_of(directory, owner)) keeps its read-only arrays."""
    path = file_of(directory, owner, tick)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomically(path, snapshot, store)
    for old in ticks_of(directory, owner)[:-KEEP]:
        file_of(directory, owner, old).unlink(missing_ok=True)
    return path


def write_atomically(path: Path, snapshot: dict, store: ArrayStore | None = None) -> None:
    """`snapshot` into `path`, replaced atomically; with a store, its read-only arrays go there (once each)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        if store is None:
            pickle.dump(snapshot, f, protocol=pickle.HIGHEST_PROTOCOL)
        else:
            _StoringPickler(f, store).dump(snapshot)
            store.sync()   # the arrays are on disk before the snapshot that refers to them
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def read(path: Path) -> dict:
    """A snapshot written by write (only ever one of ours: see the module docstring)."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            snapshot = _StoreReadingUnpickler(f, path.parent).load()
    except (OSError, pickle.UnpicklingError, EOFError, AttributeError, ImportError, ValueError) as exc:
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


# ---------------------------------------------------------------- the array store
def arrays_file(snapshot_path: Path) -> Path:
    """The store beside a snapshot file that is replaced in place (an in-process run's checkpoint.pkl)."""
    return Path(snapshot_path).with_suffix(ARRAYS_SUFFIX)


def store_of(directory: Path, owner: str) -> ArrayStore:
    """The store that `owner`'s files of a checkpoint directory share, appended to across resumes."""
    return ArrayStore(Path(directory) / f"{owner}{ARRAYS_SUFFIX}")


class ArrayStore:
    """An append-only file of the read-only numpy arrays that a run's snapshots hold, each written once.

    A journal's packed steps never change, so world/physics.py marks them read-only; they are nearly all of a world
    snapshot and grow with the run. Pickled whole into each snapshot, the last of a 7.5 h six-robot trial's 44
    snapshots were 26 MB each and the 44 took 3.7 s to write. Here each is written once and a snapshot refers to it
    by offset. Offsets only grow: a kill mid-append leaves the arrays that the last whole snapshot names as they
    were, and a run resumed from a snapshot appends after whatever is there (writing the arrays it read once more).
    """

    def __init__(self, path: Path, fresh: bool = False):
        self.path = Path(path)
        self._fresh = fresh   # empty the file at the first write: the run starts from nothing
        self._file: BinaryIO | None = None
        self._unsynced = False
        self._written: dict[int, tuple[np.ndarray, tuple]] = {}   # id -> (the array, kept so the id stays its, where)

    def reference(self, obj) -> tuple | None:
        """Where `obj` is in the store, written now if it is new; None for anything that is not a read-only array
        owning its data (pickled into the snapshot as usual)."""
        if type(obj) is not np.ndarray or obj.flags.writeable or not obj.flags.owndata or obj.dtype.hasobject:
            return None
        known = self._written.get(id(obj))
        if known is not None:
            return known[1]
        f = self._open()
        where = ("array", self.path.name, f.tell(), obj.dtype.str, obj.shape)
        f.write(np.ascontiguousarray(obj).data)
        self._written[id(obj)] = (obj, where)
        self._unsynced = True
        return where

    def sync(self) -> None:
        if self._unsynced and self._file is not None:
            self._file.flush()
            os.fsync(self._file.fileno())
            self._unsynced = False

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None

    def _open(self) -> BinaryIO:
        if self._file is None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file = open(self.path, "wb" if self._fresh else "ab")
            self._file.seek(0, os.SEEK_END)
        return self._file


class _StoringPickler(pickle.Pickler):
    def __init__(self, file, store: ArrayStore):
        super().__init__(file, protocol=pickle.HIGHEST_PROTOCOL)
        self.store = store

    def persistent_id(self, obj):
        return self.store.reference(obj)


class _StoreReadingUnpickler(pickle.Unpickler):
    """Reads the arrays a snapshot keeps in a store, from the store's file beside the snapshot."""

    def __init__(self, file, directory: Path):
        super().__init__(file)
        self.directory = directory
        self._stores: dict[str, BinaryIO] = {}

    def load(self):
        try:
            return super().load()
        finally:
            for f in self._stores.values():
                f.close()

    def persistent_load(self, where):
        kind, name, offset, dtype, shape = where
        if kind != "array" or Path(name).name != name:
            raise pickle.UnpicklingError(f"not a stored array: {where!r}")
        dtype = np.dtype(dtype)
        size = dtype.itemsize * int(np.prod(shape, dtype=np.int64))
        if name not in self._stores:
            self._stores[name] = open(self.directory / name, "rb")
        f = self._stores[name]
        f.seek(offset)
        data = f.read(size)
        if len(data) != size:
            raise pickle.UnpicklingError(f"{name}: {len(data)} of an array's {size} bytes at {offset}")
        array = np.frombuffer(data, dtype).reshape(shape).copy()
        array.flags.writeable = False   # as it was written: a journal's steps, never changed
        return array
