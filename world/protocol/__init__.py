"""The wire contract between world, agents and tools: key expressions, message types and validating msgpack codec.

Imported by every process; it must import neither zenoh nor pymunk nor any other world module.
"""
from __future__ import annotations

import math
import re
import threading
from dataclasses import MISSING, dataclass, fields
from typing import Any, ClassVar

import msgpack
import numpy as np

PROTOCOL_VERSION = 1
DEFAULT_NAMESPACE = "vc"
MAX_PAYLOAD_BYTES = 1 << 20
MAX_SPEED_ABS = 1e3  # anything beyond is garbage, not a command

_ROBOT_ID = re.compile(r"r(0|[1-9][0-9]{0,5})")
_NAMESPACE = re.compile(r"[A-Za-z0-9_\-]+(/[A-Za-z0-9_\-]+)*")


class ProtocolError(ValueError):
    """A payload that does not decode to the message it claims to be."""


def valid_robot_id(robot_id: str) -> bool:
    return isinstance(robot_id, str) and bool(_ROBOT_ID.fullmatch(robot_id))


def robot_id_of(index: int) -> str:
    return f"r{index}"


def robot_index(robot_id: str) -> int:
    return int(robot_id[1:])


def check_namespace(namespace: str) -> str:
    if not isinstance(namespace, str) or not _NAMESPACE.fullmatch(namespace):
        raise ValueError(f"invalid namespace {namespace!r}: use letters, digits, '_', '-' and '/'")
    return namespace


# ---------------------------------------------------------------- key expressions
class Keys:
    """Key expressions of one run, all under its namespace."""

    def __init__(self, namespace: str = DEFAULT_NAMESPACE):
        self.ns = check_namespace(namespace)

    def obs(self, robot_id: str) -> str:
        return f"{self.ns}/robot/{robot_id}/obs"

    def cmd(self, robot_id: str) -> str:
        return f"{self.ns}/robot/{robot_id}/cmd"

    def status(self, robot_id: str) -> str:
        return f"{self.ns}/robot/{robot_id}/status"

    @property
    def all_cmds(self) -> str:
        return f"{self.ns}/robot/*/cmd"

    @property
    def all_robot_status(self) -> str:
        return f"{self.ns}/robot/*/status"

    def alive_robot(self, robot_id: str) -> str:
        return f"{self.ns}/alive/robot/{robot_id}"

    @property
    def alive_robots(self) -> str:
        return f"{self.ns}/alive/robot/*"

    @property
    def alive_world(self) -> str:
        return f"{self.ns}/alive/world"

    @property
    def alive_recorder(self) -> str:
        return f"{self.ns}/alive/recorder"

    def event(self, kind: str) -> str:
        return f"{self.ns}/world/event/{kind}"

    @property
    def all_events(self) -> str:
        return f"{self.ns}/world/event/*"

    @property
    def state(self) -> str:
        return f"{self.ns}/world/state"

    @property
    def progress(self) -> str:
        return f"{self.ns}/world/progress"

    @property
    def config(self) -> str:
        return f"{self.ns}/world/config"

    @property
    def set_values(self) -> str:
        return f"{self.ns}/world/set_values"

    @property
    def everything(self) -> str:
        return f"{self.ns}/**"

    def robot_of(self, key: str) -> str | None:
        """The robot id in `<ns>/robot/<id>/...` or `<ns>/alive/robot/<id>`, else None."""
        rest = key[len(self.ns) + 1:] if key.startswith(self.ns + "/") else ""
        parts = rest.split("/")
        if len(parts) >= 2 and parts[0] == "robot" and valid_robot_id(parts[1]):
            return parts[1]
        if len(parts) == 3 and parts[:2] == ["alive", "robot"] and valid_robot_id(parts[2]):
            return parts[2]
        return None


# ---------------------------------------------------------------- field checks
def _finite(value: Any, limit: float = 1e9) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ProtocolError(f"expected a number, got {type(value).__name__}")
    value = float(value)
    if not math.isfinite(value) or abs(value) > limit:
        raise ProtocolError(f"number out of range: {value}")
    return value


def _int(value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ProtocolError(f"expected an integer, got {type(value).__name__}")
    if not -(1 << 62) <= value <= (1 << 62):
        raise ProtocolError("integer out of range")
    return value


def _bool(value: Any) -> bool:
    if not isinstance(value, bool):
        raise ProtocolError(f"expected a bool, got {type(value).__name__}")
    return value


def _str(value: Any) -> str:
    if not isinstance(value, str) or len(value) > 256:
        raise ProtocolError("expected a short string")
    return value


def _robot_id(value: Any) -> str:
    if not valid_robot_id(value):
        raise ProtocolError(f"invalid robot id {value!r}")
    return value


def _number_list(value: Any, count: int | None, limit: float) -> tuple[float, ...]:
    # The hot path of every observation: exact class tests (bool is not a number here), NaN fails the range test.
    if value.__class__ not in (list, tuple) or len(value) > 4096:
        raise ProtocolError("expected a list of numbers")
    if count is not None and len(value) != count:
        raise ProtocolError(f"expected {count} numbers, got {len(value)}")
    numbers = []
    for v in value:
        cls = v.__class__
        if cls is not float and cls is not int:
            raise ProtocolError(f"expected a number, got {cls.__name__}")
        if not -limit <= v <= limit:
            raise ProtocolError(f"number out of range: {v}")
        numbers.append(float(v))
    return tuple(numbers)


def _floats(count: int | None = None, limit: float = 1e9):
    def check(value: Any) -> tuple[float, ...]:
        return _number_list(value, count, limit)
    return check


def _rows(width: int, limit: int = 1024):
    def check(value: Any) -> tuple[tuple[float, ...], ...]:
        if value.__class__ not in (list, tuple) or len(value) > limit:
            raise ProtocolError("expected a list of rows")
        return tuple(_number_list(row, width, 1e9) for row in value)
    return check


def _list_of(check, limit: int = 100000):
    def checked(value: Any) -> tuple:
        if not isinstance(value, (list, tuple)) or len(value) > limit:
            raise ProtocolError("expected a list")
        return tuple(check(v) for v in value)
    return checked


def _float32_array(value: Any) -> np.ndarray:
    if not isinstance(value, (bytes, bytearray)) or len(value) % 4 or len(value) > 64 * 1024:
        raise ProtocolError("expected float32 bytes")
    array = np.frombuffer(value, dtype="<f4")
    if not np.isfinite(array).all():
        raise ProtocolError("non-finite value in float32 array")
    return array


def _optional(check):
    def optional(value: Any):
        return None if value is None else check(value)
    return optional


def _dict(value: Any) -> dict:
    if not isinstance(value, dict):
        raise ProtocolError("expected a map")
    return value


# ---------------------------------------------------------------- messages
_REGISTRY: dict[str, type] = {}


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


def _wire_value(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.astype("<f4", copy=False).tobytes()
    return value


# ---------------------------------------------------------------- codec
# The general encode and decode below define the format and every check. Observations and commands, the messages
# of every tick, also get fast paths built from the same field lists: they give the same bytes and the same
# objects, and hand anything they are not sure of to the general path, so its answers and errors stay the rule.

_packers = threading.local()
_FLOAT32_LE = np.dtype("<f4")   # the laser's wire type


def _pack(body: dict) -> bytes:
    """msgpack.packb(body, use_bin_type=True) with a Packer kept per thread."""
    try:
        packer = _packers.packer
    except AttributeError:
        packer = _packers.packer = msgpack.Packer(use_bin_type=True)
    return packer.pack(body)


def _encode_general(msg: Any, cls: type) -> bytes:
    body = {"v": PROTOCOL_VERSION, "type": cls.__name__}
    for name in cls.CHECKS:   # field order, cached on the class
        body[name] = _wire_value(getattr(msg, name))
    return _pack(body)


def _make_encoder(cls: type):
    """encode for one class as straight-line code: a dict display in field order, float32 fields converted.

    Any other field holding an array makes msgpack raise TypeError, and encode then takes the general path.
    """
    names = list(cls.CHECKS)
    arrays = [name for name in names if cls.CHECKS[name] is _float32_array]
    lines = [f"def encode_{cls.__name__}(msg):"]
    for name in arrays:
        lines += [f"    {name} = msg.{name}",
                  f"    if isinstance({name}, _ndarray):",
                  f"        {name} = ({name} if {name}.dtype is _f4 else {name}.astype(_f4)).tobytes()"]
    items = [f"'v': {PROTOCOL_VERSION!r}", f"'type': {cls.__name__!r}"]
    items += [f"{name!r}: {name if name in arrays else 'msg.' + name}" for name in names]
    lines.append(f"    return _pack({{{', '.join(items)}}})")
    namespace = {"_pack": _pack, "_ndarray": np.ndarray, "_f4": _FLOAT32_LE}
    exec("\n".join(lines), namespace)   # names are the class's own field identifiers
    return namespace[f"encode_{cls.__name__}"]


_ENCODERS: dict[type, Any] = {cls: _make_encoder(cls) for cls in _REGISTRY.values()}


def encode(msg: Any) -> bytes:
    cls = type(msg)
    encoder = _ENCODERS.get(cls)
    if encoder is None or _REGISTRY.get(cls.__name__) is not cls:
        raise TypeError(f"not a protocol message: {cls.__name__}")
    try:
        return encoder(msg)
    except TypeError:
        return _encode_general(msg, cls)


def _unpack(payload: bytes | bytearray | memoryview) -> tuple[type, dict]:
    if len(payload) > MAX_PAYLOAD_BYTES:
        raise ProtocolError(f"payload of {len(payload)} bytes is too large")
    try:
        body = msgpack.unpackb(bytes(payload), raw=False, strict_map_key=True)
    except Exception as exc:  # msgpack raises several unrelated types
        raise ProtocolError(f"not msgpack: {exc}") from None
    if not isinstance(body, dict):
        raise ProtocolError("message is not a map")
    version, name = body.get("v"), body.get("type")
    if type(version) is not int or version != PROTOCOL_VERSION:
        raise ProtocolError(f"protocol version {version!r}, expected {PROTOCOL_VERSION}")
    cls = _REGISTRY.get(name) if isinstance(name, str) else None
    if cls is None:
        raise ProtocolError(f"unknown message type {name!r}")
    return cls, body


def peek(payload: bytes | bytearray | memoryview) -> tuple[type, int | None]:
    """A payload's message type and stamp_ns without checking its other fields: cheap, for recorders."""
    cls, body = _unpack(payload)
    stamp_ns = body.get("stamp_ns")
    return cls, stamp_ns if type(stamp_ns) is int else None


def decode(payload: bytes | bytearray | memoryview, expected: type | None = None) -> Any:
    """Decode and validate one message; raises ProtocolError on anything malformed."""
    # _unpack, written out: this runs for every observation and command
    if len(payload) > MAX_PAYLOAD_BYTES:
        raise ProtocolError(f"payload of {len(payload)} bytes is too large")
    try:
        body = _unpackb(payload if payload.__class__ is bytes else bytes(payload), raw=False, strict_map_key=True)
    except Exception as exc:  # msgpack raises several unrelated types
        raise ProtocolError(f"not msgpack: {exc}") from None
    if body.__class__ is dict:   # the messages of every tick, well formed: the checks below, written out
        name, version = body.get("type"), body.get("v")
        if name.__class__ is str and version.__class__ is int and version == PROTOCOL_VERSION:
            fast = _FAST_DECODERS.get(name)
            if fast is not None and (expected is None or expected is fast[0]):
                msg = fast[1](body)
                if msg is not None:
                    return msg
    if not isinstance(body, dict):
        raise ProtocolError("message is not a map")
    version, name = body.get("v"), body.get("type")
    if type(version) is not int or version != PROTOCOL_VERSION:
        raise ProtocolError(f"protocol version {version!r}, expected {PROTOCOL_VERSION}")
    cls = _REGISTRY.get(name) if isinstance(name, str) else None
    if cls is None:
        raise ProtocolError(f"unknown message type {name!r}")
    if expected is not None and cls is not expected:
        raise ProtocolError(f"expected {expected.__name__}, got {cls.__name__}")
    values = {}
    for name, check in cls.CHECKS.items():
        if name not in body:
            raise ProtocolError(f"{cls.__name__} lacks field {name!r}")
        try:
            values[name] = check(body[name])
        except ProtocolError as exc:
            raise ProtocolError(f"{cls.__name__}.{name}: {exc}") from None
    return cls(**values)


_unpackb = msgpack.unpackb


# Fast decoders: exact-class and range tests written out for the common well-formed case. They return None, never
# raise, for anything else (a missing field, an int where a float usually is, a bad value): decode then runs the
# general checks, which accept the odd-but-valid input or raise the proper error.
_INT_LIMIT = 1 << 62
_known_ids: set[str] = set()


def _fast_robot_id(value: Any) -> bool:
    if value.__class__ is not str:
        return False
    if value in _known_ids:
        return True
    if not valid_robot_id(value):
        return False
    if len(_known_ids) < 4096:
        _known_ids.add(value)
    return True


def _fast_rows3(rows: Any, limit: float = 1e9) -> tuple | None:
    """_rows(3) for lists of 3-float lists, else None."""
    if rows.__class__ is not list or len(rows) > 1024:
        return None
    out = []
    for row in rows:
        if row.__class__ is not list or len(row) != 3:
            return None
        a, b, c = row
        if a.__class__ is not float or b.__class__ is not float or c.__class__ is not float \
                or not (-limit <= a <= limit and -limit <= b <= limit and -limit <= c <= limit):
            return None
        out.append((a, b, c))
    return tuple(out)


def _fast_floats3(value: Any, limit: float = 1e9) -> tuple | None:
    if value.__class__ is not list or len(value) != 3:
        return None
    a, b, c = value
    if a.__class__ is not float or b.__class__ is not float or c.__class__ is not float \
            or not (-limit <= a <= limit and -limit <= b <= limit and -limit <= c <= limit):
        return None
    return (a, b, c)


def _fast_observation(body: dict) -> Observation | None:
    try:
        tick, stamp_ns, robot_id = body["tick"], body["stamp_ns"], body["robot_id"]
        laser, stalled, carrying, final = body["laser_ranges"], body["stalled"], body["carrying"], body["final"]
        pose, beacons, blobs, arrival = body["pose"], body["beacons"], body["blobs"], body["arrival"]
    except KeyError:
        return None
    if tick.__class__ is not int or stamp_ns.__class__ is not int \
            or not (-_INT_LIMIT <= tick <= _INT_LIMIT and -_INT_LIMIT <= stamp_ns <= _INT_LIMIT) \
            or stalled.__class__ is not bool or carrying.__class__ is not bool or final.__class__ is not bool \
            or laser.__class__ is not bytes or len(laser) & 3 or len(laser) > 64 * 1024 \
            or pose.__class__ is not list or len(pose) != 3 \
            or not (robot_id.__class__ is str and (robot_id in _known_ids or _fast_robot_id(robot_id))):
        return None
    x, y, heading = pose
    if x.__class__ is not float or y.__class__ is not float or heading.__class__ is not float \
            or not (-1e9 <= x <= 1e9 and -1e9 <= y <= 1e9 and -1e9 <= heading <= 1e9):
        return None
    beacons = () if beacons.__class__ is list and not beacons else _fast_rows3(beacons)
    blobs = () if blobs.__class__ is list and not blobs else _fast_rows3(blobs)
    if beacons is None or blobs is None:
        return None
    if arrival is not None:
        arrival = _fast_floats3(arrival)
        if arrival is None:
            return None
    ranges = _frombuffer(laser, _FLOAT32_LE)
    # A float32 is inf or nan only if its top byte (little-endian: the 4th) is 0x7f or 0xff; byte tests are much
    # cheaper than a ufunc, so the exact test runs only when such a byte is there (huge finite values pass it).
    high = laser[3::4]
    if (b"\x7f" in high or b"\xff" in high) and b"\x00" in _isfinite_array(ranges).tobytes():
        return None   # a non-finite value: the general path says which error
    msg = _object_new(Observation)
    _object_setattr(msg, "__dict__", {
        "tick": tick, "stamp_ns": stamp_ns, "robot_id": robot_id, "pose": (x, y, heading), "laser_ranges": ranges,
        "beacons": beacons, "blobs": blobs, "stalled": stalled, "carrying": carrying, "arrival": arrival,
        "final": final})
    return msg


_frombuffer, _isfinite_array = np.frombuffer, np.isfinite
_object_new, _object_setattr = object.__new__, object.__setattr__


def _fast_command(body: dict) -> Command | None:
    try:
        tick, stamp_ns, robot_id = body["tick"], body["stamp_ns"], body["robot_id"]
        linear, angular, target, behaviour = body["linear"], body["angular"], body["target"], body["behaviour"]
    except KeyError:
        return None
    if tick.__class__ is not int or stamp_ns.__class__ is not int or target.__class__ is not int \
            or not (-_INT_LIMIT <= tick <= _INT_LIMIT and -_INT_LIMIT <= stamp_ns <= _INT_LIMIT
                    and -_INT_LIMIT <= target <= _INT_LIMIT) \
            or linear.__class__ is not float or angular.__class__ is not float \
            or not (-MAX_SPEED_ABS <= linear <= MAX_SPEED_ABS and -MAX_SPEED_ABS <= angular <= MAX_SPEED_ABS) \
            or behaviour.__class__ is not str or len(behaviour) > 256 \
            or not (robot_id.__class__ is str and (robot_id in _known_ids or _fast_robot_id(robot_id))):
        return None
    msg = _object_new(Command)
    _object_setattr(msg, "__dict__", {"tick": tick, "stamp_ns": stamp_ns, "robot_id": robot_id, "linear": linear,
                                      "angular": angular, "target": target, "behaviour": behaviour})
    return msg


# by type name (as the payload says it): the class and its fast decoder
_FAST_DECODERS: dict[str, tuple[type, Any]] = {"Observation": (Observation, _fast_observation),
                                               "Command": (Command, _fast_command)}


def as_received(msg: Any) -> Any:
    """`msg` as its receiver would decode it from its bytes, for messages handed over in-process: `msg` itself
    when it already is exactly that (for a command, checked without encoding it), else decode(encode(msg)),
    which converts what the wire converts and raises ProtocolError for what a receiver would drop."""
    if msg.__class__ is Command and _fast_command(msg.__dict__) is not None:
        return msg
    return decode(encode(msg), type(msg))


def message_types() -> dict[str, type]:
    return dict(_REGISTRY)
