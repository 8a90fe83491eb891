"""The checkpoint directory's contract: each process keeps its last two files, and a resume takes the newest tick
that the world and every robot it names have written."""
from __future__ import annotations

import numpy as np
import pytest

from world.protocol import checkpoints as ck


def _world(directory, tick, robots=("r0", "r1")):
    ck.write(directory, ck.WORLD, tick, {"tick": tick, "robots": list(robots)})


def test_each_owner_keeps_its_last_two_files(tmp_path):
    for tick in (100, 200, 300):
        ck.write(tmp_path, "r0", tick, {"tick": tick})
    assert ck.ticks_of(tmp_path, "r0") == [200, 300]
    assert ck.read(ck.file_of(tmp_path, "r0", 300)) == {"tick": 300}
    assert not list(tmp_path.glob("*.tmp"))


def test_the_newest_tick_with_every_robots_file_is_the_one_resumed(tmp_path):
    for tick in (100, 200):
        _world(tmp_path, tick)
        ck.write(tmp_path, "r0", tick, {})
    ck.write(tmp_path, "r1", 100, {})          # r1 was killed before its file of tick 200
    assert ck.latest_tick(tmp_path)[0] == 100
    ck.write(tmp_path, "r1", 200, {})
    assert ck.latest_tick(tmp_path)[0] == 200
    assert ck.latest_tick(tmp_path, at_most=199)[0] == 100
    _world(tmp_path, 300, robots=("r0",))      # r1 had left the arena: only r0's file is needed
    ck.write(tmp_path, "r0", 300, {})
    assert ck.latest_tick(tmp_path) == (300, {"tick": 300, "robots": ["r0"]})


def test_a_directory_without_a_whole_checkpoint_or_a_damaged_file_is_a_checkpoint_error(tmp_path):
    with pytest.raises(ck.CheckpointError, match="no checkpoint"):
        ck.latest_tick(tmp_path)
    _world(tmp_path, 100)
    with pytest.raises(ck.CheckpointError, match="no checkpoint of tick 50 or earlier"):
        ck.latest_tick(tmp_path, at_most=50)
    ck.file_of(tmp_path, "r0", 100).write_bytes(b"not a pickle")
    with pytest.raises(ck.CheckpointError, match="not a readable snapshot"):
        ck.read(ck.file_of(tmp_path, "r0", 100))


def _steps(n: int, start: float = 0.0) -> np.ndarray:
    """A journal's packed steps: read-only, owning their data (world/physics.py's Journal.pack)."""
    steps = np.arange(start, start + 2 * n, dtype=np.float64).reshape(n, 1, 2).copy()
    steps.flags.writeable = False
    return steps


def test_a_store_holds_each_read_only_array_once_and_snapshots_read_back_equal(tmp_path):
    store = ck.store_of(tmp_path, ck.WORLD)
    journal = [("steps", ("r0",), 0.1, 1, _steps(1000))]
    ck.write(tmp_path, ck.WORLD, 100, {"journal": list(journal), "q": np.zeros((2, 2))}, store)
    size = store.path.stat().st_size
    assert size == 1000 * 2 * 8
    journal.append(("steps", ("r0",), 0.1, 1, _steps(10, start=5.0)))
    ck.write(tmp_path, ck.WORLD, 200, {"journal": list(journal), "q": np.ones((2, 2))}, store)
    assert store.path.stat().st_size == size + 10 * 2 * 8          # only the new steps were appended
    assert ck.file_of(tmp_path, ck.WORLD, 200).stat().st_size < 1000  # the snapshot keeps where they are
    store.close()
    back = ck.read(ck.file_of(tmp_path, ck.WORLD, 200))
    for (*_, read_steps), (*_, steps) in zip(back["journal"], journal, strict=True):
        assert read_steps.tobytes() == steps.tobytes() and read_steps.shape == steps.shape
        assert not read_steps.flags.writeable
    assert back["q"].flags.writeable and (back["q"] == 1).all()   # a writable array is pickled as usual
    assert (ck.read(ck.file_of(tmp_path, ck.WORLD, 100))["journal"][0][4] == journal[0][4]).all()


def test_a_kill_mid_append_leaves_the_last_whole_snapshot_readable_and_a_resumed_store_appends_after(tmp_path):
    store = ck.store_of(tmp_path, ck.WORLD)
    first = _steps(100)
    ck.write(tmp_path, ck.WORLD, 100, {"journal": [first]}, store)
    store.close()
    with open(store.path, "ab") as f:   # half an array of a snapshot that was never finished
        f.write(b"\x01" * 77)
    later = ck.store_of(tmp_path, ck.WORLD)   # the resumed world's store: its arrays are new objects
    read_back = ck.read(ck.file_of(tmp_path, ck.WORLD, 100))["journal"][0]
    ck.write(tmp_path, ck.WORLD, 200, {"journal": [read_back, _steps(3, start=1.0)]}, later)
    later.close()
    assert (ck.read(ck.file_of(tmp_path, ck.WORLD, 100))["journal"][0] == first).all()
    again = ck.read(ck.file_of(tmp_path, ck.WORLD, 200))["journal"]
    assert (again[0] == first).all() and (again[1] == _steps(3, start=1.0)).all()


def test_a_fresh_store_empties_its_file_and_a_snapshot_whose_store_is_short_is_a_checkpoint_error(tmp_path):
    path = tmp_path / "checkpoint.pkl"
    ck.write_atomically(path, {"journal": [_steps(50)]}, ck.ArrayStore(ck.arrays_file(path)))
    ck.write_atomically(path, {"journal": [_steps(5)]}, fresh := ck.ArrayStore(ck.arrays_file(path), fresh=True))
    fresh.close()
    assert ck.arrays_file(path).stat().st_size == 5 * 2 * 8
    assert (ck.read(path)["journal"][0] == _steps(5)).all()
    with open(ck.arrays_file(path), "r+b") as f:
        f.truncate(40)
    with pytest.raises(ck.CheckpointError, match="not a readable snapshot"):
        ck.read(path)
