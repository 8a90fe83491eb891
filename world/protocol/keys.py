"""Key expressions of a run, under its namespace, and the checks of namespaces and robot ids."""
from __future__ import annotations

import re

DEFAULT_NAMESPACE = "vc"

_ROBOT_ID = re.compile(r"r(0|[1-9][0-9]{0,5})")
_NAMESPACE = re.compile(r"[A-Za-z0-9_\-]+(/[A-Za-z0-9_\-]+)*")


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
