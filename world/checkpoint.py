"""Snapshots of the world's side of a run at a tick boundary, and fresh objects built from them that run on the same.

A snapshot is plain data (dicts, lists, tuples, numbers, strings, bytes, numpy arrays), taken between ticks: after
every robot has answered tick k, before the world steps. It holds everything that decides what comes next: the
tick, the world's RNG, the referee, the last laser scan (robots get it again until the laser's next update), the
loop's gathered commands and its counts, and the physics as its journal (world/physics.py: every input since the
start, replayed into a fresh Physics, because pymunk's copy of a Space does not step as the original does). The
bodies' motion is kept as well, to check the replay against.

The world's side and each agent's side (robot_agent/checkpoint.py) are taken and restored separately, so that a
world process and each agent process can each keep their own part of one tick.

Files are pickles: a snapshot is written and read by the same version of this code on one machine, as its
checkpoint, and never crosses the wire. pickle keeps the numpy arrays, the RNGs' 128-bit integers and tuples as
they are, with no schema to keep in step with the objects. Never read a snapshot that someone else could have
written: unpickling runs code.
"""
from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import numpy as np

from world import protocol as wire
from world.protocol import checkpoints
from world.loop import LockstepLoop
from world.physics import Journal
from world.protocol.scenario import Scenario
from world.referee import Arrival
from world.sim import World

SNAPSHOT_VERSION = 1


class SnapshotError(ValueError):
    """A snapshot that does not belong to this run or this code, or whose restore does not match it."""


# ---------------------------------------------------------------- the world
def world_snapshot(world: World) -> dict:
    """The world at its current tick boundary (its physics must have kept a journal from the start)."""
    physics = world.physics
    if physics.journal is None:
        raise SnapshotError("the world's physics keeps no journal: start it before the first robot joins")
    return {
        "version": SNAPSHOT_VERSION,
        "scenario": world.scenario.to_dict(),
        "seed": world.seed,
        "tick": world.tick,
        "rng": world.rng.bit_generator.state,
        "robot_ids": list(world.robot_ids),
        "targets": dict(world.targets),
        "stalled": dict(world.stalled),
        "arrivals": {rid: asdict(a) for rid, a in world.arrivals.items()},
        "values": world.referee.values,
        "carrying": dict(world.referee.carrying),
        "journal": list(physics.journal.pack()),
        "motion": {rid: physics.motion(rid) for rid in physics.bodies},
        "last_scan": _scan_snapshot(world._last_scan),
    }


def _scan_snapshot(scan) -> tuple | None:
    """The last laser update: its robot ids, its rows as one (N, beams) array, its beacon readings."""
    if scan is None:
        return None
    ids, rows, beacons = scan
    return list(ids), np.array(rows), [list(b) for b in beacons]


def restore_world(scenario: Scenario, snapshot: dict) -> World:
    """A world that runs on from the snapshot's tick as the snapshot's world would."""
    _check_version(snapshot)
    if snapshot["scenario"] != scenario.to_dict():
        raise SnapshotError("the snapshot is of a world with another scenario")
    world = World(scenario, snapshot["seed"])
    world.physics.replay(Journal(snapshot["journal"]))
    replayed = {rid: world.physics.motion(rid) for rid in world.physics.bodies}
    if replayed != snapshot["motion"]:
        raise SnapshotError("the physics replayed from the snapshot's journal is not where the snapshot's was")
    world.tick = snapshot["tick"]
    world.rng.bit_generator.state = snapshot["rng"]
    world.robot_ids = list(snapshot["robot_ids"])
    world.targets = dict(snapshot["targets"])
    world.stalled = dict(snapshot["stalled"])
    world.arrivals = {rid: Arrival(**a) for rid, a in snapshot["arrivals"].items()}
    world.referee.values = tuple(snapshot["values"])
    world.referee.carrying = dict(snapshot["carrying"])
    world._last_scan = _restored_scan(snapshot["last_scan"])
    return world


def _restored_scan(scan) -> tuple | None:
    if scan is None:
        return None
    ids, ranges, beacons = scan
    ranges = np.array(ranges)
    ranges.flags.writeable = False   # as World._sense leaves them: agents share these rows
    return list(ids), list(ranges), [list(b) for b in beacons]


def _check_version(snapshot: dict) -> None:
    if snapshot.get("version") != SNAPSHOT_VERSION:
        raise SnapshotError(f"snapshot version {snapshot.get('version')!r}, this code reads {SNAPSHOT_VERSION}")


# ---------------------------------------------------------------- the loop around it
def loop_snapshot(loop: LockstepLoop) -> dict:
    """The lockstep loop and its world at a tick boundary: every robot has answered, the world has not stepped."""
    if loop.awaiting:
        raise SnapshotError(f"tick {loop.world.tick} is not over: waiting for {sorted(loop.awaiting)}")
    return {
        "world": world_snapshot(loop.world),
        "namespace": loop.keys.ns,
        "end_tick": loop.end_tick,
        "expected_robots": loop.expected_robots,
        "lockstep": loop.lockstep,
        "phase": loop.phase,
        "rejects": loop.rejects.by_reason(),
        # as their bytes: what the wire keeps of a command is what the world acts on
        "commands": {rid: wire.encode(c) for rid, c in loop.commands.items()},
        "published": dict(loop.published),
        "pending_joins": list(loop._pending_joins),
        "pending_values": loop._pending_values,
        "need_recorder": loop.need_recorder,
        "recorder_present": loop.recorder_present,
    }


def restore_loop(scenario: Scenario, snapshot: dict) -> LockstepLoop:
    """A lockstep loop, with its world, that runs on from the snapshot's tick boundary."""
    world = restore_world(scenario, snapshot["world"])
    loop = LockstepLoop(world, wire.Keys(snapshot["namespace"]), snapshot["end_tick"], snapshot["expected_robots"],
                        snapshot["lockstep"])
    loop.phase = snapshot["phase"]
    for reason, count in snapshot["rejects"].items():
        setattr(loop.rejects, reason, count)
    loop.commands = {rid: wire.decode(payload, wire.Command) for rid, payload in snapshot["commands"].items()}
    loop.published = dict(snapshot["published"])
    loop._pending_joins = list(snapshot["pending_joins"])
    loop._pending_values = snapshot["pending_values"]
    loop.need_recorder = snapshot["need_recorder"]
    loop.recorder_present = snapshot["recorder_present"]
    return loop


# ---------------------------------------------------------------- files
def write_snapshot(path: Path, snapshot: dict, store: checkpoints.ArrayStore | None = None) -> None:
    """One file, replaced atomically: a kill mid-write leaves the last snapshot whole. With `store`
    (checkpoints.arrays_file(path) beside it), the journal's packed steps are written there once each."""
    checkpoints.write_atomically(path, snapshot, store)


def read_snapshot(path: Path) -> dict:
    """A snapshot written by write_snapshot (only ever one of ours: see the module docstring)."""
    try:
        return checkpoints.read(path)
    except checkpoints.CheckpointError as exc:
        raise SnapshotError(str(exc)) from None
