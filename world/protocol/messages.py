"""The frozen message types: what each message holds, with a validator per field (its CHECKS)."""
from __future__ import annotations

from dataclasses import MISSING, dataclass, fields
from typing import Any, ClassVar, dataclass_transform

import numpy as np

from world.protocol.checks import (MAX_SPEED_ABS, _bool, _dict, _finite, _float32_array, _floats, _int, _list_of,
                                   _optional, _robot_id, _rows, _str)

_REGISTRY: dict[str, Any] = {}   # type name -> message class (each has CHECKS)


@dataclass_transform(frozen_default=True)   # so that type checkers see each message as the frozen dataclass it is
def message(cls):
    """Register a frozen message dataclass; CHECKS maps each field to its validator."""
    cls = dataclass(frozen=True)(cls)
    missing = {f.name for f in fields(cls)} ^ set(cls.CHECKS)
    assert not missing, f"{cls.__name__}: checks and fields differ: {missing}"
    cls.CHECKS = {f.name: cls.CHECKS[f.name] for f in fields(cls)}   # encode writes fields in this order
    _fill_in_one_step(cls)
    _REGISTRY[cls.__name__] = cls
    return cls


def _fill_in_one_step(cls) -> None:
    """Give a frozen dataclass without defaults an __init__ that sets all fields at once.

    The generated frozen __init__ calls object.__setattr__ once per field; this one stores the same field values,
    in the same order, in one step: a message of every tick is built about twice as fast.
    """
    if any(f.default is not MISSING or f.default_factory is not MISSING or not f.init for f in fields(cls)) \
            or "__post_init__" in vars(cls):
        return
    names = [f.name for f in fields(cls)]
    values = ", ".join(f"{name!r}: {name}" for name in names)
    namespace = {"_object_setattr": object.__setattr__}
    exec(f"def __init__(self, {', '.join(names)}):\n    _object_setattr(self, '__dict__', {{{values}}})\n",
         namespace)
    init = namespace["__init__"]
    init.__qualname__ = f"{cls.__qualname__}.__init__"
    init.__annotations__ = dict(getattr(cls.__init__, "__annotations__", {}))
    cls.__init__ = init


@message
class Observation:
    """What one robot senses at one tick; sent only to that robot."""
    tick: int
    stamp_ns: int
    robot_id: str
    pose: tuple[float, float, float]            # odometry x [m], y [m], heading [rad]
    laser_ranges: np.ndarray                    # float32 [m], beams from -fov/2 to +fov/2
    beacons: tuple[tuple[float, float, float], ...]  # (beacon id or -1 if unread, range m, bearing rad)
    blobs: tuple[tuple[float, float, float], ...]    # (bearing rad, range m, size px)
    stalled: bool
    carrying: bool
    arrival: tuple[float, float, float] | None  # (target id, circuit, reward) when this tick reached a target
    final: bool                                  # the world stops after this tick
    CHECKS: ClassVar = dict(
        tick=_int, stamp_ns=_int, robot_id=_robot_id, pose=_floats(3), laser_ranges=_float32_array,
        beacons=_rows(3), blobs=_rows(3), stalled=_bool, carrying=_bool,
        arrival=_optional(_floats(3)), final=_bool)


@message
class Command:
    """A robot's answer to one observation: wheel speeds and the target its behaviour approaches."""
    tick: int
    stamp_ns: int
    robot_id: str
    linear: float        # m/s
    angular: float       # rad/s
    target: int          # beacon id approached, -1 for none
    behaviour: str
    CHECKS: ClassVar = dict(
        tick=_int, stamp_ns=_int, robot_id=_robot_id, linear=lambda v: _finite(v, MAX_SPEED_ABS),
        angular=lambda v: _finite(v, MAX_SPEED_ABS), target=_int, behaviour=_str)


@message
class AgentStatus:
    """A robot's learning state, published at each decision point for plots and analysis."""
    stamp_ns: int
    robot_id: str
    controller: str
    carrying: bool
    target: int
    q_values: tuple[float, ...]   # row-major [carrying][action], 2 x actions
    cumulative_reward: float
    avoidances: int
    decisions: int
    CHECKS: ClassVar = dict(
        stamp_ns=_int, robot_id=_robot_id, controller=_str, carrying=_bool, target=_int,
        q_values=_floats(), cumulative_reward=_finite, avoidances=_int, decisions=_int)


@message
class JoinEvent:
    stamp_ns: int
    robot_id: str
    pose: tuple[float, float, float]
    CHECKS: ClassVar = dict(stamp_ns=_int, robot_id=_robot_id, pose=_floats(3))


@message
class RemovalEvent:
    stamp_ns: int
    robot_id: str
    reason: str
    CHECKS: ClassVar = dict(stamp_ns=_int, robot_id=_robot_id, reason=_str)


@message
class ArrivalEvent:
    stamp_ns: int
    robot_id: str
    target: int
    circuit: int
    delivery: bool       # False: a pick-up at a source
    reward: float
    CHECKS: ClassVar = dict(stamp_ns=_int, robot_id=_robot_id, target=_int, circuit=_int,
                            delivery=_bool, reward=_finite)


@message
class ValuesEvent:
    stamp_ns: int
    values: tuple[float, ...]     # reward per circuit, circuit 1 first
    CHECKS: ClassVar = dict(stamp_ns=_int, values=_floats())


@message
class RunEvent:
    """The world's run boundaries: 'start' when simulated time starts, 'finish' when it ends."""
    stamp_ns: int
    phase: str
    robots: tuple[str, ...]
    seed: int
    CHECKS: ClassVar = dict(stamp_ns=_int, phase=_str, robots=_list_of(_robot_id),
                            seed=_int)


@message
class WorldState:
    """Ground truth at a low rate, for recordings: one row per robot."""
    stamp_ns: int
    tick: int
    robot_ids: tuple[str, ...]
    poses: tuple[tuple[float, float, float], ...]
    carrying: tuple[bool, ...]
    targets: tuple[int, ...]
    values: tuple[float, ...]
    CHECKS: ClassVar = dict(
        stamp_ns=_int, tick=_int, robot_ids=_list_of(_robot_id), poses=_rows(3, 100000),
        carrying=_list_of(_bool), targets=_list_of(_int), values=_floats())


@message
class Progress:
    """Wall-clock progress of the world, about once a second."""
    tick: int
    stamp_ns: int
    end_ns: int
    robots: int
    phase: str            # waiting, running, finished
    wall_seconds: float
    CHECKS: ClassVar = dict(tick=_int, stamp_ns=_int, end_ns=_int, robots=_int, phase=_str,
                            wall_seconds=_finite)


@message
class WorldConfig:
    """The world's answer to a config query: the scenario as a plain mapping."""
    scenario: dict
    values: tuple[float, ...]
    CHECKS: ClassVar = dict(scenario=_dict, values=_floats())


@message
class SetValues:
    """An operator's request to change the reward of each circuit."""
    values: tuple[float, ...]
    CHECKS: ClassVar = dict(values=_floats(limit=1e6))


@message
class ValuesReply:
    accepted: bool
    values: tuple[float, ...]
    error: str
    CHECKS: ClassVar = dict(accepted=_bool, values=_floats(), error=_str)


def message_types() -> dict[str, type]:
    return dict(_REGISTRY)
