"""The world core's placement of robots: own start pose first, then a free spot clear of walls and blocks."""
from __future__ import annotations

import math

import pytest

from world import protocol as wire
from world.protocol.scenario import Scenario
from world.sim import World, clear_of_walls

PAPER = Scenario()


def test_the_first_robots_take_their_own_start_poses():
    world = World(PAPER, seed=3)
    for i in range(6):
        event = world.add_robot(wire.robot_id_of(i))
        pose = PAPER.start_poses[i]
        assert event.pose == pytest.approx((pose.x, pose.y, pose.theta))


def test_robots_beyond_the_start_poses_are_placed_clear_of_walls_blocks_and_each_other():
    world = World(PAPER, seed=3)
    poses = [world.add_robot(wire.robot_id_of(i)).pose for i in range(40)]
    block = (1.5, 1.7, 10.5, 6.3)
    for x, y, _ in poses[len(PAPER.start_poses):]:
        assert not (block[0] <= x <= block[2] and block[1] <= y <= block[3]), (x, y)
        assert clear_of_walls(PAPER.arena.walls, x, y, 0.4)
    for i, (x, y, _) in enumerate(poses):
        assert all(math.hypot(x - u, y - v) >= 0.7 for u, v, _ in poses[i + 1:])


@pytest.mark.parametrize("x, y, clear", [
    (6.0, 4.0, False),    # inside the central block
    (6.0, 6.5, False),    # 0.2 m from the block's top edge
    (6.0, 7.15, True),    # the middle of the top corridor
    (0.2, 4.0, True),     # the outer walls are the arena's border, not segments
])
def test_clear_of_walls(x, y, clear):
    assert clear_of_walls(PAPER.arena.walls, x, y, 0.4) is clear


def test_pose_rows_are_the_pose_array_as_python_floats_through_steps_removals_and_joins():
    world = World(PAPER, seed=4)
    for i in range(5):
        world.add_robot(wire.robot_id_of(i))

    def check():
        rows = world.physics.pose_rows(world.robot_ids)
        assert rows == [tuple(row) for row in world.physics.poses(world.robot_ids).tolist()]
        assert all(type(v) is float for row in rows for v in row)

    commands = {rid: wire.Command(0, 0, rid, 0.3, 0.5, -1, "test") for rid in world.robot_ids}
    for tick in range(30):
        world.step(commands)
        check()
        if tick == 10:
            world.remove_robot("r1", "test")
            check()
        if tick == 20:
            world.add_robot("r7")
            check()
    assert world.robot_ids == ["r0", "r2", "r3", "r4", "r7"]
