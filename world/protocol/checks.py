"""Field validators of the messages: each returns a field's value as a message holds it, or raises ProtocolError."""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from world.protocol.keys import valid_robot_id

MAX_SPEED_ABS = 1e3  # anything beyond is garbage, not a command


class ProtocolError(ValueError):
    """A payload that does not decode to the message it claims to be."""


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
