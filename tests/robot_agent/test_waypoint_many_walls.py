"""With many walls (the tiled bench arena) waypoint tests them in one numpy pass; it must pick the same point
as the wall-by-wall loop, to the bit."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from robot_agent import behaviours
from tools.bench.scaling import bench_scenario


def both_ways(pose, target, walls):
    vector = behaviours.waypoint(pose, target, walls)
    with pytest.MonkeyPatch.context() as m:   # not the monkeypatch fixture: hypothesis calls this many times a test
        m.setattr(behaviours, "_VECTOR_WALLS", 10 ** 9)
        loop = behaviours.waypoint(pose, target, walls)
    return vector, loop


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2 ** 32 - 1), walls=st.integers(32, 200))
def test_random_walls_same_waypoint(seed, walls):
    rng = np.random.default_rng(seed)
    segments = tuple(tuple(float(v) for v in rng.uniform(0, 30, 4)) for _ in range(walls))
    for _ in range(20):
        pose, target = tuple(rng.uniform(0, 30, 3)), tuple(float(v) for v in rng.uniform(0, 30, 2))
        vector, loop = both_ways(pose, target, segments)
        assert vector == loop


def test_bench_arena_same_waypoint():
    scenario = bench_scenario(500)
    walls = scenario.arena.walls
    assert len(walls) >= behaviours._VECTOR_WALLS
    rng = np.random.default_rng(3)
    changed = 0
    for p in scenario.start_poses:
        for b in scenario.beacons:
            pose = (p.x + rng.normal(0, 0.3), p.y + rng.normal(0, 0.3), p.theta)
            vector, loop = both_ways(pose, (b.x, b.y), walls)
            assert vector == loop
            changed += vector != (b.x, b.y)
    assert changed > 0, "no wall was ever in the way: the comparison proves little"
