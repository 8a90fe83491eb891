"""The checkpoint directory's contract: each process keeps its last two files, and a resume takes the newest tick
that the world and every robot it names have written."""
from __future__ import annotations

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
