"""A heterogeneous world: each robot moves, collides and is seen as the body of its kind, whatever it commands."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from world import protocol as wire
from world.protocol.scenario import Arena, RobotKind, Scenario, load
from world.sensors import SensorModel
from world.sim import World

HETERO = load("heterogeneous")
OPEN = replace(Scenario(arena=Arena()), laser=replace(Scenario().laser, noise_std=0.0))
BIG = RobotKind("big", ("r1",), length=1.0, width=0.8)


def distances_driven(scenario: Scenario, linear: float, angular: float, ticks: int) -> dict[str, float]:
    """How far each of six robots really moved (from the world's true poses) under one command for all."""
    world = World(scenario, seed=1)
    for i in range(6):
        world.add_robot(wire.robot_id_of(i))
    start = {r: p[:2] for r, p in zip(world.robot_ids, world.physics.pose_rows(world.robot_ids))}
    commands = {r: wire.Command(0, 0, r, linear, angular, -1, "test") for r in world.robot_ids}
    for _ in range(ticks):
        world.step(commands)
    return {r: math.dist(start[r], p[:2]) for r, p in zip(world.robot_ids, world.physics.pose_rows(world.robot_ids))}


def headings_turned(scenario: Scenario, angular: float, ticks: int) -> dict[str, float]:
    world = World(scenario, seed=1)
    for i in range(6):
        world.add_robot(wire.robot_id_of(i))
    turned = dict.fromkeys(world.robot_ids, 0.0)
    before = [p[2] for p in world.physics.pose_rows(world.robot_ids)]
    for _ in range(ticks):
        world.step({r: wire.Command(0, 0, r, 0.0, angular, -1, "test") for r in world.robot_ids})
        after = [p[2] for p in world.physics.pose_rows(world.robot_ids)]
        for r, a, b in zip(world.robot_ids, after, before):
            turned[r] += abs(math.remainder(a - b, math.tau))
        before = after
    return turned


def test_fast_robots_drive_twice_as_far_as_slow_ones_on_the_same_command():
    # 3 s at a command of 2 m/s, more than either kind can do: the world caps each body at its kind's speed
    # (the robots start at the ends, facing up the 2.8 m free gap, so nothing stops them in 3 s)
    moved = distances_driven(HETERO, 2.0, 0.0, 30)
    fast, slow = [moved[r] for r in ("r0", "r1", "r2")], [moved[r] for r in ("r3", "r4", "r5")]
    assert fast == pytest.approx([1.5] * 3, abs=0.01) and slow == pytest.approx([0.75] * 3, abs=0.01)


def test_without_kinds_every_robot_has_the_default_body():
    moved = distances_driven(Scenario(), 2.0, 0.0, 30)
    assert list(moved.values()) == pytest.approx([1.5] * 6, abs=0.01)


def test_slow_robots_turn_at_their_kinds_rate():
    turned = headings_turned(HETERO, 10.0, 5)   # 0.5 s
    assert [turned[r] for r in ("r0", "r1", "r2")] == pytest.approx([math.pi / 4] * 3, abs=1e-3)
    assert [turned[r] for r in ("r3", "r4", "r5")] == pytest.approx([math.pi / 6] * 3, abs=1e-3)


def test_a_slow_robot_is_slow_backwards_too():
    moved = distances_driven(HETERO, -2.0, 0.0, 5)
    assert moved["r4"] == pytest.approx(0.125, abs=0.005) and moved["r0"] == pytest.approx(0.25, abs=0.005)


def test_the_physics_body_has_the_kinds_size():
    world = World(replace(OPEN, robot_kinds=(BIG,)), seed=0)
    for i in range(2):
        world.add_robot(wire.robot_id_of(i))
    corners = [next(iter(world.physics.bodies[r].shapes)).get_vertices() for r in ("r0", "r1")]
    sizes = [2 * max(abs(c[axis]) for c in box) for box in corners for axis in (0, 1)]   # in the body's frame
    assert sizes == pytest.approx([0.44, 0.38, 1.0, 0.8])


def test_the_laser_meets_a_big_robot_at_its_own_size():
    # r0 looks along +x at r1 2 m ahead: the beam ends at r1's rear, half r1's length short of its centre
    poses = np.array([(6.0, 4.0, 0.0), (8.0, 4.0, 0.0)])
    scenario = replace(OPEN, robot_kinds=(BIG,))
    ranges = SensorModel(scenario).sense(poses, np.random.default_rng(0), robot_ids=["r0", "r1"]).laser_ranges
    assert ranges[0, 90] == pytest.approx(2.0 - 0.5, abs=1e-6)
    swapped = SensorModel(scenario).sense(poses[::-1].copy(), np.random.default_rng(0),
                                          robot_ids=["r0", "r1"]).laser_ranges
    assert swapped[1, 90] == pytest.approx(2.0 - 0.22, abs=1e-6)   # r1 behind r0 meets r0's default body


def test_a_big_robot_looks_bigger_to_the_camera_and_hides_what_is_behind_it():
    poses = np.array([(4.0, 4.0, 0.0), (6.0, 4.0, 0.0), (8.0, 4.6, 0.0)])
    default = SensorModel(OPEN).sense(poses, np.random.default_rng(0), robot_ids=["r0", "r1", "r2"]).blobs[0]
    kinds = replace(OPEN, robot_kinds=(BIG,))
    big = SensorModel(kinds).sense(poses, np.random.default_rng(0), robot_ids=["r0", "r1", "r2"]).blobs[0]
    # the sight line to r2 passes 0.3 m off r1's centre: outside the default body's half width, inside BIG's
    assert len(default) == 2 and len(big) == 1
    assert big[0][2] == pytest.approx(2 * math.atan2(0.4, 2.0) / math.radians(60.0) * 160, rel=1e-6)
    assert big[0][2] > max(size for _, _, size in default)
