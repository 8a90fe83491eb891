"""Foxglove messages from the protocol's messages, as JSON-serialisable dicts with the JSON Schemas they follow:
the arena and robots (SceneUpdate), lasers (LaserScan), poses (FrameTransforms) and plottable values.

No I/O but reading the vendored Foxglove schemas (foxglove_schemas/, package data)."""
from __future__ import annotations

import functools
import json
import math
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import orjson

from robot_agent.agent import actions_of
from tools.analysis.colours import CIRCUIT_HEX, NO_CIRCUIT_HEX, rgba
from tools.analysis.states import NS_PER_S, StateTracker, value_order
from world import protocol as wire
from world.protocol.scenario import RobotBody, Scenario, SINK, SOURCE, from_dict

SCENE_UPDATE, LASER_SCAN, FRAME_TRANSFORMS = "foxglove.SceneUpdate", "foxglove.LaserScan", "foxglove.FrameTransforms"
ROBOT_STATUS, GROUP_STATE, GROUP_STATE_K = "vchain.RobotStatus", "vchain.GroupState", "vchain.GroupStateK"
FOXGLOVE_SCHEMA_DIR = Path(__file__).with_name("foxglove_schemas")

ARENA_TOPIC, SCENE_TOPIC, TF_TOPIC, GROUP_TOPIC = "/arena", "/scene", "/tf", "/group"
WORLD_FRAME = "world"

LASER_PERIOD_S = 0.5    # 2 Hz, at the world states: every 5 Hz scan would add about 10% more to a recorded run
ARENA_PERIOD_S = 10.0   # the static arena again, for viewers that connect late
RECENT_PERFORMANCE_S = 300.0   # the window of the recent performance, as analysis bins it

# Circuit colours (RGBA 0-1), the PNGs' (tools/analysis/colours.py); grey for none.
CIRCUIT_COLOURS = tuple(rgba(c) for c in CIRCUIT_HEX)
NO_CIRCUIT_COLOUR = rgba(NO_CIRCUIT_HEX)
WALL_COLOUR, BLOCK_COLOUR, TEXT_COLOUR = (0.35, 0.35, 0.38, 1.0), (0.25, 0.25, 0.28, 1.0), (1.0, 1.0, 1.0, 1.0)
WALL_HEIGHT, WALL_THICKNESS, ROBOT_HEIGHT = 0.5, 0.08, 0.3


# ---------------------------------------------------------------- schemas
@functools.cache
def foxglove_schema(name: str) -> dict:
    """The published JSON Schema of a Foxglove type, e.g. 'foxglove.LaserScan' (vendored in foxglove_schemas/)."""
    return json.loads((FOXGLOVE_SCHEMA_DIR / f"{name.removeprefix('foxglove.')}.json").read_text())


_TIME_SCHEMA = {"type": "object", "title": "time", "required": ["sec", "nsec"],
                "properties": {"sec": {"type": "integer", "minimum": 0},
                               "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}}}
_NUMBERS_BY_NAME = {"type": "object", "additionalProperties": {"type": "number"}}
_VCHAIN_SCHEMAS = {
    ROBOT_STATUS: {
        "title": ROBOT_STATUS, "type": "object",
        "description": "A robot's learning state at its last decision (from its AgentStatus), for plots",
        "properties": {
            "timestamp": _TIME_SCHEMA, "robot_id": {"type": "string"}, "controller": {"type": "string"},
            "carrying": {"type": "boolean"}, "target": {"type": "integer", "description": "beacon id, -1 none"},
            "target_circuit": {"type": "integer", "description": "circuit of the target, 0 when none"},
            "cumulative_reward": {"type": "number"}, "avoidances": {"type": "integer"},
            "decisions": {"type": "integer"},
            "q_values": {"type": "array", "items": {"type": "number"},
                         "description": "row-major [carrying][action], as in AgentStatus"},
            "q": {"type": "object", "description": "the applicable Q-values by state and action, e.g. q.carrying.sink1",
                  "properties": {"empty": _NUMBERS_BY_NAME, "carrying": _NUMBERS_BY_NAME}},
        },
        "required": ["timestamp", "robot_id", "controller", "carrying", "target", "target_circuit",
                     "cumulative_reward", "avoidances", "decisions", "q_values"],
    },
    GROUP_STATE: {
        "title": GROUP_STATE, "type": "object",
        "description": "The group at each world state: h:l (robots whose last target was on the high-value / "
                       "low-value circuit, as vchain analyze counts them) and the weighted delivery rate",
        "properties": {
            "timestamp": _TIME_SCHEMA, "state": {"type": "string", "description": "h:l, or 'unassigned'"},
            "high": {"type": "integer"}, "low": {"type": "integer"},
            "unassigned": {"type": "integer", "description": "robots that have reached no target yet"},
            "robots": {"type": "integer"}, "high_circuit": {"type": "integer"},
            "performance_per_min": {"type": "number", "description": "weighted deliveries per minute since start"},
            "recent_performance_per_min": {"type": "number",
                                           "description": f"the same over the last {RECENT_PERFORMANCE_S:g} s"},
            "deliveries": _NUMBERS_BY_NAME, "values": _NUMBERS_BY_NAME,
        },
        "required": ["timestamp", "state", "high", "low", "unassigned", "robots", "high_circuit",
                     "performance_per_min", "recent_performance_per_min", "deliveries", "values"],
    },
}
# Three circuits or more: the two-circuit message and its counts per circuit. A schema of its own, so that the
# two-circuit one, which every two-circuit recording carries, stays as it was.
_VCHAIN_SCHEMAS[GROUP_STATE_K] = {
    **_VCHAIN_SCHEMAS[GROUP_STATE], "title": GROUP_STATE_K,
    "description": "The group at each world state over three circuits or more: h:m:l (robots whose last target was "
                   "on each circuit, from the most valuable down, as vchain analyze counts them) and the weighted "
                   "delivery rate",
    "properties": {
        **_VCHAIN_SCHEMAS[GROUP_STATE]["properties"],
        "state": {"type": "string", "description": "h:m:l, or 'unassigned'"},
        "low": {"type": "integer", "description": "robots on every circuit but the high-value one"},
        "order": {"type": "array", "items": {"type": "integer"},
                  "description": "the circuits from the most valuable down"},
        "counts": {"type": "array", "items": {"type": "integer"},
                   "description": "robots whose last target was on each circuit of order"},
    },
    "required": [*_VCHAIN_SCHEMAS[GROUP_STATE]["required"], "order", "counts"],
}


def schema(name: str) -> dict:
    """The JSON Schema of a channel's message type: a Foxglove one or one of ours (vchain.*)."""
    return _VCHAIN_SCHEMAS[name] if name in _VCHAIN_SCHEMAS else foxglove_schema(name)


def laser_topic(robot_id: str) -> str:
    return f"/robot/{robot_id}/laser"


def status_topic(robot_id: str) -> str:
    return f"/robot/{robot_id}/status"


def robot_frame(robot_id: str) -> str:
    return robot_id


# ---------------------------------------------------------------- building blocks
def time_of(stamp_ns: int, epoch_ns: int) -> dict:
    sec, nsec = divmod(epoch_ns + stamp_ns, NS_PER_S)
    return {"sec": sec, "nsec": nsec}


def circuit_colour(circuit: int | None) -> tuple[float, float, float, float]:
    if circuit is None or circuit < 1:
        return NO_CIRCUIT_COLOUR
    return CIRCUIT_COLOURS[(circuit - 1) % len(CIRCUIT_COLOURS)]


def _colour(rgba, alpha: float | None = None) -> dict:
    r, g, b, a = rgba
    return {"r": r, "g": g, "b": b, "a": a if alpha is None else alpha}


def _vector(x: float, y: float, z: float) -> dict:
    return {"x": x, "y": y, "z": z}


def _yaw(theta: float) -> dict:
    return {"x": 0.0, "y": 0.0, "z": math.sin(theta / 2.0), "w": math.cos(theta / 2.0)}


def _pose(x: float, y: float, z: float = 0.0, theta: float = 0.0) -> dict:
    return {"position": _vector(x, y, z), "orientation": _yaw(theta)}


def _cube(x, y, z, theta, size, colour) -> dict:
    return {"pose": _pose(x, y, z, theta), "size": _vector(*size), "color": _colour(colour)}


def _text(x, y, z, text: str, font_size: float = 14.0) -> dict:
    return {"pose": _pose(x, y, z), "billboard": True, "font_size": font_size, "scale_invariant": True,
            "color": _colour(TEXT_COLOUR), "text": text}


def _entity(entity_id: str, timestamp: dict, **primitives) -> dict:
    entity = {"timestamp": timestamp, "frame_id": WORLD_FRAME, "id": entity_id, "lifetime": {"sec": 0, "nsec": 0},
              "frame_locked": False, "metadata": []}
    for kind in ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts", "models"):
        entity[kind] = primitives.get(kind, [])
    return entity


def _wall_cube(x1: float, y1: float, x2: float, y2: float, colour=WALL_COLOUR) -> dict:
    length = math.hypot(x2 - x1, y2 - y1)
    return _cube((x1 + x2) / 2, (y1 + y2) / 2, WALL_HEIGHT / 2, math.atan2(y2 - y1, x2 - x1),
                 (length + WALL_THICKNESS, WALL_THICKNESS, WALL_HEIGHT), colour)


def closed_rectangle(walls) -> tuple[float, float, float, float] | None:
    """(x0, y0, x1, y1) when the walls are the four sides of an axis-aligned rectangle (a solid block), else None."""
    if len(walls) != 4 or any(x1 != x2 and y1 != y2 for x1, y1, x2, y2 in walls):
        return None
    ends: dict[tuple[float, float], int] = {}
    for x1, y1, x2, y2 in walls:
        for point in ((x1, y1), (x2, y2)):
            ends[point] = ends.get(point, 0) + 1
    if len(ends) != 4 or set(ends.values()) != {2}:
        return None
    xs, ys = [p[0] for p in ends], [p[1] for p in ends]
    return min(xs), min(ys), max(xs), max(ys)


# ---------------------------------------------------------------- Foxglove messages
def arena_update(scenario: Scenario, values: tuple[float, ...], stamp_ns: int, epoch_ns: int) -> dict:
    """SceneUpdate of what does not move: outer walls, inner walls (filled when they close a block), beacons."""
    t = time_of(stamp_ns, epoch_ns)
    w, h = scenario.arena.width, scenario.arena.height
    border = [(0.0, 0.0, w, 0.0), (w, 0.0, w, h), (w, h, 0.0, h), (0.0, h, 0.0, 0.0)]
    walls = [_wall_cube(*wall) for wall in border + [tuple(wall) for wall in scenario.arena.walls]]
    block = closed_rectangle(scenario.arena.walls)
    if block is not None:
        x0, y0, x1, y1 = block
        walls.append(_cube((x0 + x1) / 2, (y0 + y1) / 2, WALL_HEIGHT / 2, 0.0,
                           (x1 - x0, y1 - y0, WALL_HEIGHT), BLOCK_COLOUR))
    entities = [_entity("arena/walls", t, cubes=walls)]
    radius = scenario.referee.arrival_radius
    for beacon in scenario.beacons:
        colour = circuit_colour(beacon.circuit)
        value = values[beacon.circuit - 1] if 0 < beacon.circuit <= len(values) else None
        label = f"{beacon.role} {beacon.circuit}" + ("" if value is None else f" (r={value:g})")
        entities.append(_entity(
            f"arena/beacon/{beacon.id}", t,
            cubes=[_cube(beacon.x, beacon.y, 0.3, 0.0, (0.1, 0.3, 0.6), colour)],
            cylinders=[{"pose": _pose(beacon.x, beacon.y, 0.005), "size": _vector(2 * radius, 2 * radius, 0.01),
                        "bottom_scale": 1.0, "top_scale": 1.0, "color": _colour(colour, 0.25)}],
            texts=[_text(beacon.x, beacon.y, 0.9, label)]))
    return {"deletions": [], "entities": entities}


def robots_update(state: wire.WorldState, circuits: dict[str, int], behaviours: dict[str, str],
                  gone: list[str], body: RobotBody, epoch_ns: int) -> dict:
    """SceneUpdate of the robots in a WorldState: a box coloured by the circuit of its last target (grey when it
    has none), a heading arrow, a marker on top while carrying, and its id and behaviour as text."""
    rows = _state_rows(state)
    t = time_of(state.stamp_ns, epoch_ns)
    entities = []
    for robot_id, (x, y, theta), carrying in rows:
        colour = circuit_colour(circuits.get(robot_id))
        cubes = [_cube(x, y, ROBOT_HEIGHT / 2, theta, (body.length, body.width, ROBOT_HEIGHT), colour)]
        if carrying:
            cubes.append(_cube(x, y, ROBOT_HEIGHT + 0.06, theta, (0.15, 0.15, 0.12), (1.0, 0.9, 0.2, 1.0)))
        arrow = {"pose": _pose(x, y, ROBOT_HEIGHT + 0.02, theta), "shaft_length": 0.25, "shaft_diameter": 0.05,
                 "head_length": 0.12, "head_diameter": 0.12, "color": _colour(TEXT_COLOUR)}
        label = robot_id + (f": {behaviours[robot_id]}" if robot_id in behaviours else "")
        entities.append(_entity(f"robot/{robot_id}", t, cubes=cubes, arrows=[arrow],
                                texts=[_text(x, y, ROBOT_HEIGHT + 0.5, label + (" (carrying)" if carrying else ""))]))
    deletions = [{"timestamp": t, "type": 0, "id": f"robot/{robot_id}"} for robot_id in gone]
    return {"deletions": deletions, "entities": entities}


def frame_transforms(state: wire.WorldState, epoch_ns: int) -> dict:
    """FrameTransforms: one FrameTransform world -> robot frame per robot of a WorldState (ground truth).

    One message per world state rather than one per robot: the recorder's cost is mostly per message.
    """
    t = time_of(state.stamp_ns, epoch_ns)
    return {"transforms": [{"timestamp": t, "parent_frame_id": WORLD_FRAME, "child_frame_id": robot_frame(robot_id),
                            "translation": _vector(x, y, 0.0), "rotation": _yaw(theta)}
                           for robot_id, (x, y, theta), _ in _state_rows(state)]}


def laser_scan(obs: wire.Observation, fov_deg: float, epoch_ns: int) -> dict:
    """LaserScan of an observation's ranges in the robot's frame, beams from -fov/2 to +fov/2."""
    half = math.radians(fov_deg) / 2.0
    ranges = np.round(obs.laser_ranges.astype(np.float64), 3).tolist()   # mm: short JSON, and honest float32
    return {"timestamp": time_of(obs.stamp_ns, epoch_ns), "frame_id": robot_frame(obs.robot_id),
            "pose": _pose(0.0, 0.0), "start_angle": -half, "end_angle": half, "ranges": ranges, "intensities": []}


def robot_status(status: wire.AgentStatus, scenario: Scenario | None, epoch_ns: int) -> dict:
    """The plottable values of an AgentStatus; `q` names the applicable actions when the scenario is known."""
    message = {"timestamp": time_of(status.stamp_ns, epoch_ns), "robot_id": status.robot_id,
               "controller": status.controller, "carrying": status.carrying, "target": status.target,
               "target_circuit": 0, "cumulative_reward": status.cumulative_reward,
               "avoidances": status.avoidances, "decisions": status.decisions, "q_values": list(status.q_values)}
    if scenario is not None:
        beacon = scenario.beacon(status.target)
        message["target_circuit"] = beacon.circuit if beacon is not None else 0
        actions = actions_of(scenario)
        if len(status.q_values) == 2 * len(actions):   # else another world's robot: the raw list only
            message["q"] = {
                state: {f"{a.role}{a.circuit}": status.q_values[row * len(actions) + a.index]
                        for a in actions if a.role == role}
                for row, (state, role) in enumerate((("empty", SOURCE), ("carrying", SINK)))}
    return message


def group_state(tracker: StateTracker, stamp_ns: int, recent: tuple[int, float] | None, epoch_ns: int) -> dict:
    """h:l, the high-value circuit and the weighted delivery rate, from analysis's own tracker of the events;
    over three circuits or more also each circuit's count (GROUP_STATE_K).

    `recent` is (stamp_ns, weighted deliveries) of the start of the recent window, None for since the start.
    """
    high_circuit = tracker.high_circuit()
    present = sorted(tracker.present)
    circuits = [tracker.last_circuit.get(robot_id) for robot_id in present]
    high = sum(1 for c in circuits if c == high_circuit)
    unassigned = sum(1 for c in circuits if c is None)
    first_ns = tracker.first_ns if tracker.first_ns is not None else stamp_ns
    since_start = _per_minute(tracker.weighted, stamp_ns - first_ns)
    start_ns, start_weighted = recent if recent is not None else (first_ns, 0.0)
    summary = tracker.summary
    message = {"timestamp": time_of(stamp_ns, epoch_ns), "state": tracker.state_key(), "high": high,
               "low": len(present) - high - unassigned, "unassigned": unassigned, "robots": len(present),
               "high_circuit": high_circuit, "performance_per_min": since_start,
               "recent_performance_per_min": _per_minute(tracker.weighted - start_weighted, stamp_ns - start_ns),
               "deliveries": {f"circuit{c}": float(n) for c, n in sorted(summary.deliveries.items())},
               "values": {f"circuit{i + 1}": float(v) for i, v in enumerate(tracker.values)}}
    if group_schema(tracker) == GROUP_STATE_K:
        order = value_order(tracker.values, len(tracker.values))
        message["order"] = order
        message["counts"] = [sum(1 for c in circuits if c == circuit) for circuit in order]
    return message


def group_schema(tracker: StateTracker) -> str:
    """The schema of the tracker's group state: GROUP_STATE_K once it knows of three circuits or more."""
    return GROUP_STATE_K if len(tracker.values) > 2 else GROUP_STATE


def _per_minute(weighted: float, span_ns: int) -> float:
    return weighted / (span_ns / NS_PER_S / 60.0) if span_ns > 0 else 0.0


def _state_rows(state: wire.WorldState) -> list[tuple[str, tuple[float, float, float], bool]]:
    if not len(state.robot_ids) == len(state.poses) == len(state.carrying):
        raise ValueError(f"WorldState at tick {state.tick}: {len(state.robot_ids)} robots, {len(state.poses)} "
                         f"poses, {len(state.carrying)} carrying flags")
    return list(zip(state.robot_ids, state.poses, state.carrying))


# ---------------------------------------------------------------- the stream of one run
@dataclass(frozen=True)
class FoxgloveMessage:
    topic: str
    schema: str          # schema name: a key of schema()
    log_time_ns: int     # epoch + simulated time of the message it came from
    message: dict


class FoxgloveChannels:
    """Turns one run's (key, payload) stream into Foxglove messages, keeping what they need of earlier ones.

    Cheap on the hot path: observations are decoded only when a laser scan is due, commands only when a scene
    is built. A payload that cannot be turned into Foxglove messages is counted in `rejected` and skipped.
    """

    def __init__(self, epoch_ns: int, laser_period_s: float = LASER_PERIOD_S, arena_period_s: float = ARENA_PERIOD_S):
        self.epoch_ns = epoch_ns
        self.laser_period_ns = int(laser_period_s * NS_PER_S)
        self.arena_period_ns = int(arena_period_s * NS_PER_S)
        self.scenario: Scenario | None = None
        self.values: tuple[float, ...] = ()
        self.tracker = StateTracker(0, None, RECENT_PERFORMANCE_S)
        self.rejected = 0
        self.last_error = ""
        self._stamp_ns = 0
        self._next_laser_ns: dict[str, int] = {}
        self._robot_of_key: dict[str, str] = {}
        self._next_arena_ns: int | None = None
        self._commands: dict[str, bytes] = {}   # latest command payload per key, decoded when a scene is built
        self._shown: set[str] = set()
        self._weighted_history: deque[tuple[int, float]] = deque()

    def feed(self, key: str, payload: bytes, peeked: tuple[type, int | None] | None = None) -> list[FoxgloveMessage]:
        """Foxglove messages due after this payload; `peeked` is wire.peek(payload) when the caller has it."""
        try:
            message_cls, stamp_ns = wire.peek(payload) if peeked is None else peeked
            if stamp_ns is not None:
                self._stamp_ns = stamp_ns
            handler = self._HANDLERS.get(message_cls)
            return handler(self, key, payload) if handler is not None else []
        except (wire.ProtocolError, ValueError, TypeError, KeyError, IndexError) as exc:
            self.rejected += 1
            self.last_error = f"{key}: {exc}"
            return []

    def _out(self, topic: str, schema_name: str, stamp_ns: int, message: dict) -> FoxgloveMessage:
        return FoxgloveMessage(topic, schema_name, self.epoch_ns + stamp_ns, message)

    def _arena(self, stamp_ns: int) -> list[FoxgloveMessage]:
        if self.scenario is None:
            return []
        self._next_arena_ns = stamp_ns + self.arena_period_ns
        return [self._out(ARENA_TOPIC, SCENE_UPDATE, stamp_ns,
                          arena_update(self.scenario, self.values, stamp_ns, self.epoch_ns))]

    def _on_config(self, key: str, payload: bytes) -> list[FoxgloveMessage]:
        config = wire.decode(payload, wire.WorldConfig)
        self.scenario, self.values = from_dict(config.scenario), tuple(config.values)
        if not self.tracker.values:   # a viewer that joined after the values event: the config has them
            self.tracker.values = self.values
        return self._arena(self._stamp_ns)

    def _on_values(self, key: str, payload: bytes) -> list[FoxgloveMessage]:
        event = wire.decode(payload, wire.ValuesEvent)
        self.tracker.handle(event)
        changed = tuple(event.values) != self.values
        self.values = tuple(event.values)
        return self._arena(event.stamp_ns) if changed else []   # the beacons' labels show the values

    def _on_event(self, key: str, payload: bytes) -> list[FoxgloveMessage]:
        self.tracker.handle(wire.decode(payload))
        return []

    def _on_command(self, key: str, payload: bytes) -> list[FoxgloveMessage]:
        self._commands[key] = payload
        return []

    def _on_status(self, key: str, payload: bytes) -> list[FoxgloveMessage]:
        status = wire.decode(payload, wire.AgentStatus)
        return [self._out(status_topic(status.robot_id), ROBOT_STATUS, status.stamp_ns,
                          robot_status(status, self.scenario, self.epoch_ns))]

    def _on_observation(self, key: str, payload: bytes) -> list[FoxgloveMessage]:
        if self.scenario is None:   # no laser geometry without the world's config
            return []
        robot_id = self._robot_of_key.get(key)
        if robot_id is None:   # <ns>/robot/<id>/obs: the id without decoding, so only due scans are decoded
            robot_id = self._robot_of_key[key] = key.rsplit("/", 2)[-2]
        if self._stamp_ns < self._next_laser_ns.get(robot_id, -1):
            return []
        obs = wire.decode(payload, wire.Observation)
        self._next_laser_ns[robot_id] = obs.stamp_ns + self.laser_period_ns
        return [self._out(laser_topic(obs.robot_id), LASER_SCAN, obs.stamp_ns,
                          laser_scan(obs, self.scenario.laser.fov_deg, self.epoch_ns))]

    def _on_state(self, key: str, payload: bytes) -> list[FoxgloveMessage]:
        state = wire.decode(payload, wire.WorldState)
        stamp = state.stamp_ns
        out = []
        if self._next_arena_ns is None or stamp >= self._next_arena_ns:
            out += self._arena(stamp)
        out.append(self._out(TF_TOPIC, FRAME_TRANSFORMS, stamp, frame_transforms(state, self.epoch_ns)))
        present = set(state.robot_ids)
        gone, self._shown = sorted(self._shown - present), present
        # The world state is who is in the run: a viewer that joined mid-run saw no join events.
        self.tracker.present = set(present)
        body = self.scenario.robot if self.scenario is not None else RobotBody()
        out.append(self._out(SCENE_TOPIC, SCENE_UPDATE, stamp, robots_update(
            state, dict(self.tracker.last_circuit), self._behaviours(present), gone, body, self.epoch_ns)))
        out.append(self._out(GROUP_TOPIC, group_schema(self.tracker), stamp,
                             group_state(self.tracker, stamp, self._recent_start(stamp), self.epoch_ns)))
        return out

    def _behaviours(self, robots: set[str]) -> dict[str, str]:
        behaviours = {}
        for key, payload in list(self._commands.items()):
            command = wire.decode(payload, wire.Command)
            if command.robot_id in robots:
                behaviours[command.robot_id] = command.behaviour
            else:
                del self._commands[key]   # a robot that left
        return behaviours

    def _recent_start(self, stamp_ns: int) -> tuple[int, float] | None:
        """(stamp, weighted deliveries) about RECENT_PERFORMANCE_S ago, from the history of world states."""
        history = self._weighted_history
        history.append((stamp_ns, self.tracker.weighted))
        window_ns = int(RECENT_PERFORMANCE_S * NS_PER_S)
        while len(history) > 1 and history[1][0] <= stamp_ns - window_ns:
            history.popleft()
        return history[0] if history[0][0] < stamp_ns else None

    _HANDLERS = {wire.WorldConfig: _on_config, wire.WorldState: _on_state, wire.Observation: _on_observation,
                 wire.Command: _on_command, wire.AgentStatus: _on_status, wire.ValuesEvent: _on_values,
                 wire.ArrivalEvent: _on_event, wire.JoinEvent: _on_event, wire.RemovalEvent: _on_event,
                 wire.RunEvent: _on_event}


def to_json_bytes(message: dict) -> bytes:
    """A message as the JSON a Foxglove channel carries: compact, with orjson (about 10x faster than json here)."""
    return orjson.dumps(message)
