"""The lockstep loop's rejection counters: every dropped message is counted under its reason, never fatal."""
from __future__ import annotations

import math

import numpy as np

from world import protocol as wire
from world.loop import LockstepLoop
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
    assert loop.rejects.total == 5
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


def test_an_in_process_command_is_checked_as_its_bytes_would_be():
    loop = LockstepLoop(World(Scenario(), 0), wire.Keys("t"), end_tick=100, expected_robots=2)
    loop.on_join("r0")
    loop.on_join("r1")
    loop.start()
    loop.on_local_command("r0", wire.Command(0, 0, "r0", math.nan, 0.0, -1, "x"))
    loop.on_local_command("r0", wire.Command(0, 0, "r0", 0.1, 5e3, -1, "x"))
    loop.on_local_command("r0", wire.Command(0, 0, "r1", 0.1, 0.0, -1, "x"))
    assert loop.rejects.by_reason()["undecodable"] == 2 and loop.rejects.wrong_robot == 1
    exact = wire.Command(0, 0, "r0", 0.25, 0.0, 2, "x")
    loop.on_local_command("r0", exact)
    loop.on_local_command("r1", wire.Command(0, 0, "r1", 1, np.float64(0.5), 2, "x"))
    assert loop.commands["r0"] is exact   # already what its bytes decode to: taken as it is
    converted = loop.commands["r1"]
    assert (type(converted.linear), type(converted.angular)) == (float, float)
    assert (converted.linear, converted.angular) == (1.0, 0.5) and loop.ready() and loop.rejects.total == 3
