"""The codec: one encode and one decode (versioned msgpack, every field validated), peek, and as_received.

The general encode and decode define the format and every check. Observations and commands, the messages of every
tick, also get fast paths built from the same field lists: they give the same bytes and the same objects, and hand
anything they are not sure of to the general path, so its answers and errors stay the rule.
"""
from __future__ import annotations

import threading
from typing import Any

import msgpack
import numpy as np

from world.protocol.checks import MAX_SPEED_ABS, ProtocolError, _float32_array
from world.protocol.keys import valid_robot_id
from world.protocol.messages import _REGISTRY, Command, Observation

PROTOCOL_VERSION = 1
MAX_PAYLOAD_BYTES = 1 << 20


def _wire_value(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.astype("<f4", copy=False).tobytes()
    return value


_packers = threading.local()
_FLOAT32_LE = np.dtype("<f4")   # the laser's wire type


def _pack(body: dict) -> bytes:
    """msgpack.packb(body, use_bin_type=True) with a Packer kept per thread."""
    try:
        packer = _packers.packer
    except AttributeError:
        packer = _packers.packer = msgpack.Packer(use_bin_type=True)
    return packer.pack(body)


def _encode_general(msg: Any, cls: Any) -> bytes:
    body = {"v": PROTOCOL_VERSION, "type": cls.__name__}
    for name in cls.CHECKS:   # field order, cached on the class
        body[name] = _wire_value(getattr(msg, name))
    return _pack(body)


def _make_encoder(cls: Any):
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
