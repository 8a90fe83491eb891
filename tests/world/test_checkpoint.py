"""The world's snapshot: a world restored from it steps, senses and pushes bodies about exactly as the original,
contacts included; a snapshot of another world, or one whose physics does not replay to its bodies, is refused."""
from __future__ import annotations

import pickle

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from world import protocol as wire
from world.checkpoint import SnapshotError, loop_snapshot, restore_world, world_snapshot
from world.loop import LockstepLoop
from world.protocol.scenario import Scenario
from world.sim import World

PAPER = Scenario()
ROBOTS = 12   # every start pose taken: the corridors are crowded and the robots push each other and the walls


def crowded_world(seed: int = 3) -> World:
    world = World(PAPER, seed)
    world.physics.start_journal()
    for i in range(ROBOTS):
        world.add_robot(wire.robot_id_of(i))
    return world


def drive(world: World, ticks: int, rng: np.random.Generator) -> list[bytes]:
    """Random wheel speeds for every robot each tick; what the world published, encoded."""
    out = []
    for _ in range(ticks):
        commands = {rid: wire.Command(world.tick, world.stamp_ns, rid, float(rng.uniform(-0.3, 0.5)),
                                      float(rng.uniform(-1.5, 1.5)), int(rng.integers(-1, 4)), "test")
                    for rid in world.robot_ids}
        out += [wire.encode(e) for e in world.step(commands)]
        out += [wire.encode(o) for o in world.observe().values()] + [wire.encode(world.state())]
    return out


def copied(snapshot: dict) -> dict:
    return pickle.loads(pickle.dumps(snapshot))   # as from its file: nothing shared with the original


@settings(max_examples=4, deadline=None)
@given(st.integers(0, 250))
def test_a_restored_world_runs_on_as_the_original_did(k):
    world = crowded_world()
    commands = np.random.default_rng(k)
    drive(world, k, commands)
    restored = restore_world(PAPER, copied(world_snapshot(world)))
    then = commands.bit_generator.state
    expected = drive(world, 150, commands)
    commands.bit_generator.state = then
    assert drive(restored, 150, commands) == expected
    assert world_snapshot(restored)["motion"] == world_snapshot(world)["motion"]


def test_the_crowded_world_has_bodies_pushing_each_other():
    world = crowded_world()
    commands = np.random.default_rng(0)
    stalls = 0
    for _ in range(200):
        drive(world, 1, commands)
        stalls += sum(world.stalled.values())
    assert stalls > 20


def test_removals_and_joins_replay_too():
    world = crowded_world()
    commands = np.random.default_rng(1)
    drive(world, 40, commands)
    world.remove_robot("r3", "test")
    drive(world, 40, commands)
    world.add_robot("r3")
    drive(world, 5, commands)
    restored = restore_world(PAPER, copied(world_snapshot(world)))
    then = commands.bit_generator.state
    expected = drive(world, 100, commands)
    commands.bit_generator.state = then
    assert drive(restored, 100, commands) == expected


def test_a_journal_that_does_not_replay_to_the_bodies_is_refused():
    world = crowded_world()
    drive(world, 30, np.random.default_rng(2))
    snapshot = copied(world_snapshot(world))
    steps = next(entry for entry in snapshot["journal"] if entry[0] == "steps")
    steps[4][10, 0, 0] += 1e-9   # one robot's wheel speed, one tick, a little off
    with pytest.raises(SnapshotError, match="not where"):
        restore_world(PAPER, snapshot)


def test_a_snapshot_of_another_scenario_or_without_a_journal_is_refused():
    world = crowded_world()
    with pytest.raises(SnapshotError, match="another scenario"):
        restore_world(PAPER.with_values((1.0, 1.0)), world_snapshot(world))
    with pytest.raises(SnapshotError, match="journal"):
        world_snapshot(World(PAPER, 0))


def test_a_loop_is_snapshotted_only_between_ticks():
    world = crowded_world()
    loop = LockstepLoop(world, wire.Keys("t"), end_tick=100)
    loop.phase = "running"
    loop._observe()
    with pytest.raises(SnapshotError, match="not over"):
        loop_snapshot(loop)


def test_a_loop_restored_for_a_zenoh_world_waits_for_its_robots_and_recorder_then_steps_as_the_original():
    from world.checkpoint import restore_loop

    world = World(PAPER, 5)
    world.physics.start_journal()
    loop = LockstepLoop(world, wire.Keys("hold"), end_tick=50, expected_robots=2)
    loop.need_recorder = True
    for rid in ("r0", "r1"):
        loop.on_join(rid)
    loop.recorder_present = True
    pending = loop.start()
    for _ in range(3):   # three ticks answered, then the snapshot at the boundary
        for _, msg in pending:
            if isinstance(msg, wire.Observation):
                loop.on_local_command(msg.robot_id, wire.Command(msg.tick, msg.stamp_ns, msg.robot_id, 0.2, 0.1,
                                                                 -1, "test"))
        snapshot = copied(loop_snapshot(loop))
        pending = loop.advance()
    restored = restore_loop(PAPER, snapshot)
    restored.hold_for_robots()
    assert restored.ready() is False and restored.rejoining == {"r0", "r1"}
    restored.on_join("r1")
    restored.on_join("r0")
    assert not restored.can_go_on()             # the robots are back, the recorder is not
    restored.recorder_present = True
    assert restored.can_go_on() and restored.go_on() == [] and restored.ready()
    assert [wire.encode(m) for _, m in restored.advance()] == [wire.encode(m) for _, m in pending]
    assert restored.world.robot_ids == ["r0", "r1"] and not restored._pending_joins   # no second body
