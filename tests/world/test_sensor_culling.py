"""Spatial culling at many robots gives exactly the readings of the full test: the same laser ranges to the bit
and the same beacon and blob readings, on scenes with robots near and beyond sensor range, crowded, overlapping,
inside blocks and outside the arena."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
from hypothesis import given, settings, strategies as st

from tests.world.test_sensor_equivalence import ALL_ROUND, MIXED, OUTSIDE_BEACONS
from tools.bench.scaling import bench_scenario
from world.protocol.scenario import Arena
from world.sensors import CULL_MIN_ROBOTS, SensorModel

BENCH = bench_scenario(60)                       # the paper's world tiled 2 x 3: blocks beyond laser range
LOOSE_TILES = replace(BENCH, arena=Arena(BENCH.arena.width, BENCH.arena.height,
                                         BENCH.arena.walls + ((5.0, 9.0, 7.0, 9.5), (20.0, 3.0, 20.0, 5.0))))
SCENES = {"bench": BENCH, "loose-tiles": LOOSE_TILES, "mixed": MIXED, "beacons-outside": OUTSIDE_BEACONS,
          "all-round": ALL_ROUND}


def readings(scenario, poses: np.ndarray, cull: bool, seed: int):
    model = SensorModel(scenario)
    model.cull_min_robots = 0 if cull else 10 ** 9
    full = model.sense(poses, np.random.default_rng(seed))
    blobs = model.sense(poses, np.random.default_rng(seed), laser=False).blobs
    return full.laser_ranges.tobytes(), full.beacons, full.blobs, blobs


def scene(scenario, rng: np.random.Generator, n: int, spread: float, anywhere: bool) -> np.ndarray:
    a = scenario.arena
    lo, hi = (-1.0, 1.0) if anywhere else (0.3, -0.3)
    poses = np.column_stack([rng.uniform(lo, a.width + hi, n), rng.uniform(lo, a.height + hi, n),
                             rng.uniform(-4.0, 4.0, n)])
    # a cluster: robots within (and just beyond) every sensor's range of each other
    k = n // 2
    poses[k:, :2] = poses[0, :2] + rng.normal(0.0, spread, (n - k, 2))
    return poses


@settings(max_examples=40, deadline=None)
@given(name=st.sampled_from(sorted(SCENES)), seed=st.integers(0, 2 ** 32 - 1), n=st.integers(2, 70),
       spread=st.sampled_from([0.3, 1.0, 4.0, 9.0]), anywhere=st.booleans())
def test_culling_gives_the_readings_of_the_full_test(name, seed, n, spread, anywhere):
    scenario = SCENES[name]
    poses = scene(scenario, np.random.default_rng(seed), n, spread, anywhere)
    assert readings(scenario, poses, True, seed) == readings(scenario, poses, False, seed)


def test_robots_just_inside_and_just_beyond_range():
    """Pairs at the laser's, the camera's and the beacon finder's range, a hair either side."""
    model = SensorModel(BENCH)
    reach = [model._max_range + model.body_radius, model._blob_max_range, model._beacon_detect]
    poses = [(3.0, 0.85, 0.0)]
    for r in reach:
        for d in (-1e-9, 0.0, 1e-9, -1e-4, 1e-4):
            poses.append((3.0 + r + d, 0.85 + 0.01 * len(poses), np.pi))
    poses = np.array(poses)
    assert readings(BENCH, poses, True, 0) == readings(BENCH, poses, False, 0)


def test_the_bench_crowd_is_culled_by_default():
    assert CULL_MIN_ROBOTS <= 100
