"""The vectorised sensor model against the straightforward reference (tests/world/sensor_reference.py): the same
laser ranges up to rounding, and the same beacon and blob readings, in every arena shape the fast paths treat
differently (blocks, loose walls, both; robots overlapping, inside a block, outside the arena; a 360 degree laser)."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from tests.world import sensor_reference
from tests.world.test_sensors import NO_NOISE, random_poses
from world.protocol.scenario import SINK, SOURCE, Arena, Beacon, Scenario
from world.sensors import SensorModel, axis_rectangles

QUIET_LASER = replace(Scenario().laser, noise_std=0.0)
PAPER = replace(Scenario(), laser=QUIET_LASER)                       # one block: the paper's arena
LOOSE = replace(NO_NOISE, arena=Arena(walls=((6.0, 1.0, 6.0, 3.5), (2.0, 6.5, 4.5, 7.0))))
MIXED = replace(PAPER, arena=replace(PAPER.arena, walls=PAPER.arena.walls + ((11.0, 7.0, 11.5, 7.5),
                                                                           (3.0, 0.5, 3.0, 1.2))))
TWO_BLOCKS = replace(NO_NOISE, arena=Arena(walls=(
    (1.0, 1.0, 3.0, 1.0), (3.0, 1.0, 3.0, 2.0), (3.0, 2.0, 1.0, 2.0), (1.0, 2.0, 1.0, 1.0),
    (7.0, 5.0, 7.0, 6.5), (9.0, 6.5, 7.0, 6.5), (9.0, 5.0, 9.0, 6.5), (7.0, 5.0, 9.0, 5.0))))
# beacons off the arena's edge: the arena walls must then be tested like any other wall
OUTSIDE_BEACONS = replace(PAPER, beacons=(Beacon(0, 1, SOURCE, -0.5, 7.1), Beacon(1, 1, SINK, 12.5, 7.1),
                                          Beacon(2, 2, SOURCE, 6.0, 8.4), Beacon(3, 2, SINK, 12.0, 0.9)))
ALL_ROUND = replace(PAPER, laser=replace(QUIET_LASER, beams=361, fov_deg=360.0, max_range=5.0))
NOISY = Scenario()
SCENARIOS = {"paper": PAPER, "loose-walls": LOOSE, "block-and-walls": MIXED, "two-blocks": TWO_BLOCKS,
             "beacons-outside": OUTSIDE_BEACONS, "all-round": ALL_ROUND, "noisy": NOISY}


def assert_same_readings(scenario: Scenario, poses: np.ndarray, seed: int = 0) -> None:
    fast = SensorModel(scenario).sense(poses, np.random.default_rng(seed))
    reference = sensor_reference.SensorModel(scenario).sense(poses, np.random.default_rng(seed))
    assert fast.laser_ranges.dtype == np.float32 and fast.laser_ranges.shape == reference.laser_ranges.shape
    np.testing.assert_allclose(fast.laser_ranges, reference.laser_ranges, rtol=0, atol=2e-6)
    for name in ("beacons", "blobs"):
        got, want = getattr(fast, name), getattr(reference, name)
        assert [len(r) for r in got] == [len(r) for r in want], name
        for got_robot, want_robot in zip(got, want):
            for g, w in zip(got_robot, want_robot):
                assert g == pytest.approx(w, abs=1e-9), name
    blobs_only = SensorModel(scenario).sense(poses, np.random.default_rng(seed), laser=False)
    assert blobs_only.laser_ranges is None and blobs_only.beacons is None
    assert blobs_only.blobs == fast.blobs


@pytest.mark.parametrize("name", sorted(SCENARIOS))
@pytest.mark.parametrize("seed", range(25))
def test_same_readings_as_the_reference_in_free_space(name, seed):
    scenario = SCENARIOS[name]
    rng = np.random.default_rng(seed)
    assert_same_readings(scenario, random_poses(scenario, int(rng.integers(0, 12)), rng, gap=0.002), seed)


@pytest.mark.parametrize("name", sorted(SCENARIOS))
@pytest.mark.parametrize("seed", range(25))
def test_same_readings_as_the_reference_anywhere(name, seed):
    """Poses the physics never makes: bodies overlapping, centres inside a block or outside the arena."""
    scenario = SCENARIOS[name]
    rng = np.random.default_rng(1000 + seed)
    n = int(rng.integers(1, 10))
    poses = np.column_stack([rng.uniform(-1, 13, n), rng.uniform(-1, 9, n), rng.uniform(-4, 4, n)])
    if seed % 3 == 0:
        poses[1:] = poses[:1] + rng.normal(0, 0.2, (n - 1, 3))
    assert_same_readings(scenario, poses, seed)


def test_a_crowd_matches_the_reference():
    rng = np.random.default_rng(7)
    assert_same_readings(PAPER, random_poses(PAPER, 40, rng, gap=0.002))


def test_a_run_of_the_paper_arena_matches_the_reference():
    """Robots as the world moves them: in the corridors, in queues, seeing each other and the beacons."""
    from tools.run.inproc import default_agents, run_inproc
    poses = []
    run_inproc(Scenario(), default_agents(6, seed=2), 2, 60, on_tick=lambda loop: poses.append(
        loop.world.physics.poses(loop.world.robot_ids).copy()))
    seen = 0
    for tick in range(0, len(poses), 7):
        assert_same_readings(NOISY, poses[tick], tick)
        seen += sum(map(len, SensorModel(NOISY).sense(poses[tick], np.random.default_rng(0)).blobs))
    assert seen > 0, "no robot ever saw another: the comparison proves little"


def test_the_paper_block_is_found_as_one_rectangle():
    rectangles, rest = axis_rectangles(Scenario().arena.walls)
    assert rectangles == [(1.5, 1.7, 10.5, 6.3)] and rest == []


def test_rectangles_in_any_wall_order_and_direction_and_loose_walls_kept():
    walls = [(3.0, 2.0, 1.0, 2.0), (5.0, 5.0, 6.0, 6.0), (1.0, 1.0, 1.0, 2.0), (3.0, 1.0, 3.0, 2.0),
             (3.0, 1.0, 1.0, 1.0), (0.5, 0.5, 0.5, 3.0)]
    rectangles, rest = axis_rectangles(walls)
    assert rectangles == [(1.0, 1.0, 3.0, 2.0)]
    assert sorted(rest) == sorted([(5.0, 5.0, 6.0, 6.0), (0.5, 0.5, 0.5, 3.0)])


def test_an_open_box_is_not_a_rectangle():
    walls = [(1.0, 1.0, 3.0, 1.0), (3.0, 1.0, 3.0, 2.0), (3.0, 2.0, 1.0, 2.0)]
    assert axis_rectangles(walls) == ([], walls)


def test_a_beam_along_an_axis_gives_no_warning():
    # exact zeros in the beam directions: x / 0 inside the sensors must stay silent
    with np.errstate(all="raise"):
        frame = SensorModel(PAPER).sense(np.array([(0.75, 4.0, 0.0), (0.75, 5.0, math.pi / 2)]),
                                         np.random.default_rng(0))
    assert np.isfinite(frame.laser_ranges).all()
