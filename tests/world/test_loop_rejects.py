"""The lockstep loop's rejection counters: every dropped message is counted under its reason, never fatal."""
from __future__ import annotations

from world import protocol as wire
from world.loop import REJECT_REASONS, LockstepLoop
from world.protocol.scenario import Scenario
from world.sim import World


def test_each_bad_message_is_counted_under_its_reason():
    loop = LockstepLoop(World(Scenario(), 0), wire.Keys("t"), end_tick=100, expected_robots=1)
    loop.on_join("r0")
    loop.start()
    loop.on_command("r0", b"\xff garbage")
    loop.on_command("r0", wire.encode(wire.Command(0, 0, "r1", 0.0, 0.0, -1, "x")))
    loop.on_command("r5", wire.encode(wire.Command(0, 0, "r5", 0.0, 0.0, -1, "x")))
    loop.on_command("r0", wire.encode(wire.Command(99, 0, "r0", 0.0, 0.0, -1, "x")))
    loop.on_set_values((1.0, 2.0, 3.0))
    assert loop.rejects.by_reason() == {"undecodable": 1, "wrong_robot": 1, "unknown_robot": 1, "stale": 1,
                                        "bad_values": 1}
    assert set(REJECT_REASONS) == set(loop.rejects.by_reason()) and loop.rejects.total == 5
    loop.on_command("r0", wire.encode(wire.Command(0, 0, "r0", 0.0, 0.0, -1, "x")))
    assert loop.rejects.total == 5 and loop.ready()


def test_a_finished_run_takes_no_more_commands_and_counts_none_as_rejected():
    loop = LockstepLoop(World(Scenario(), 0), wire.Keys("t"), end_tick=1, expected_robots=1)
    loop.on_join("r0")
    loop.start()
    loop.on_command("r0", wire.encode(wire.Command(0, 0, "r0", 0.5, 0.0, -1, "x")))
    loop.advance()   # tick 1 is the final observation
    assert loop.phase == "finished"
    late = wire.encode(wire.Command(1, 0, "r0", 0.5, 0.0, -1, "x"))
    for payload in (late, b"\xff garbage"):
        loop.on_command("r0", payload)
    assert loop.rejects.total == 0 and loop.commands == {} and not loop.ready()
