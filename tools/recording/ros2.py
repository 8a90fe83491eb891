"""A recording as a ROS 2 bag (rosbag2's MCAP storage, metadata.yaml, ROS 2 message types), written with rosbags."""
from __future__ import annotations

import functools
import math
import shutil
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from tools.errors import InputError
from tools.recording import foxglove
from tools.recording.reader import NS_PER_S, RecordingError, RecordingInfo, open_recording, read_recording
from world import protocol as wire
from world.protocol.scenario import Scenario, from_dict

MSG_DIR = Path(__file__).with_name("ros2_msgs") / "vchain_msgs" / "msg"
STORE = Stores.ROS2_JAZZY   # the current long-term release's standard message definitions
WORLD_FRAME = foxglove.WORLD_FRAME
ARENA_TOPIC, ROBOTS_TOPIC, TF_TOPIC = "/arena_markers", "/robot_markers", "/tf"
VALUES_TOPIC, ARRIVALS_TOPIC, EVENTS_TOPIC = "/vchain/values", "/vchain/arrivals", "/vchain/robot_events"
MARKER_ARRAY = "visualization_msgs/msg/MarkerArray"
TEXT_HEIGHT = 0.25   # m: marker text has a size in the world, where Foxglove's has one in pixels
# The arena is sent once and again when the values change: latched, as a late subscriber of `ros2 bag play` needs it.
LATCHED = Qos(QosHistory.KEEP_LAST, 1, QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL, QosTime(0, 0),
              QosTime(0, 0), QosLiveliness.AUTOMATIC, QosTime(0, 0), False)


def scan_topic(robot_id: str) -> str:
    return f"/{robot_id}/scan"


def odom_topic(robot_id: str) -> str:
    return f"/{robot_id}/odom"


def cmd_topic(robot_id: str) -> str:
    return f"/{robot_id}/cmd_vel"


def status_topic(robot_id: str) -> str:
    return f"/{robot_id}/status"


# ---------------------------------------------------------------- the type store
@functools.cache
def typestore() -> Typestore:
    """The standard ROS 2 types with vchain_msgs registered from the .msg files this package ships."""
    store = get_typestore(STORE)
    types = {}
    for path in sorted(MSG_DIR.glob("*.msg")):
        types.update(get_types_from_msg(path.read_text(), f"vchain_msgs/msg/{path.stem}"))
    store.register(types)
    return store


_BASE_DEFAULTS = {"string": "", "bool": False, "float32": 0.0, "float64": 0.0}


def _default(node) -> object:
    """The zero value of one field of a type's definition (rosbags' fielddefs form)."""
    kind, detail = node
    if kind == 1:   # a base type
        return _BASE_DEFAULTS.get(detail[0], 0)
    if kind == 2:   # another message
        return make(detail)
    element, size = detail
    if element[0] == 1 and element[1][0] != "string":   # numbers: rosbags takes numpy arrays
        dtype = np.uint8 if element[1][0] in ("byte", "char", "octet") else np.dtype(element[1][0])
        return np.zeros(size if kind == 3 else 0, dtype)
    return [_default(element) for _ in range(size)] if kind == 3 else []


@functools.cache
def _defaults(typename: str) -> dict[str, object]:
    # shared zero values: a message is serialised at once and never changed, so they can be
    defaults = {name: _default(node) for name, node in typestore().fielddefs[typename][1]}
    if typename == "geometry_msgs/msg/Quaternion":
        defaults["w"] = 1.0   # the identity rotation, as ROS 2's own default
    return defaults


def make(typename: str, **fields):
    """A message of `typename` with the given fields and every other one at its default."""
    return typestore().types[typename](**{**_defaults(typename), **fields})


def header(log_time_ns: int, frame_id: str = WORLD_FRAME):
    sec, nanosec = divmod(log_time_ns, NS_PER_S)
    return make("std_msgs/msg/Header", stamp=make("builtin_interfaces/msg/Time", sec=sec, nanosec=nanosec),
                frame_id=frame_id)


def _vector(x: float = 0.0, y: float = 0.0, z: float = 0.0):
    return make("geometry_msgs/msg/Vector3", x=x, y=y, z=z)


def _yaw(theta: float):
    return make("geometry_msgs/msg/Quaternion", z=math.sin(theta / 2.0), w=math.cos(theta / 2.0))


def _pose(x: float, y: float, z: float, theta: float):
    return make("geometry_msgs/msg/Pose", position=make("geometry_msgs/msg/Point", x=x, y=y, z=z),
                orientation=_yaw(theta))


def _colour(rgba, alpha: float | None = None):
    r, g, b, a = rgba
    return make("std_msgs/msg/ColorRGBA", r=r, g=g, b=b, a=a if alpha is None else alpha)


# ---------------------------------------------------------------- messages from protocol messages
def laser_scan(obs: wire.Observation, scenario: Scenario, log_time_ns: int):
    laser = scenario.laser
    half = math.radians(laser.fov_deg) / 2.0
    return make("sensor_msgs/msg/LaserScan", header=header(log_time_ns, obs.robot_id), angle_min=-half,
                angle_max=half, angle_increment=2.0 * half / max(1, laser.beams - 1),
                scan_time=1.0 / laser.rate_hz if laser.rate_hz > 0 else 0.0, range_max=laser.max_range,
                ranges=obs.laser_ranges)


def odometry(obs: wire.Observation, covariance: np.ndarray, log_time_ns: int):
    """The odometry pose as the robot reads it, in the world frame; it measures no velocity (twist zero)."""
    x, y, theta = obs.pose
    pose = make("geometry_msgs/msg/PoseWithCovariance", pose=_pose(x, y, 0.0, theta), covariance=covariance)
    return make("nav_msgs/msg/Odometry", header=header(log_time_ns), child_frame_id=obs.robot_id, pose=pose)


def pose_covariance(scenario: Scenario) -> np.ndarray:
    """The odometry's noise as a 6 x 6 covariance (x, y, z, roll, pitch, yaw): planar, so z and the tilts are exact."""
    noise = scenario.odometry
    return np.diag([noise.noise_std ** 2, noise.noise_std ** 2, 0.0, 0.0, 0.0,
                    noise.heading_noise_std ** 2]).ravel()


def twist(command: wire.Command):
    return make("geometry_msgs/msg/Twist", linear=_vector(command.linear), angular=_vector(z=command.angular))


def transforms(state: wire.WorldState, log_time_ns: int):
    stamp = header(log_time_ns)
    return make("tf2_msgs/msg/TFMessage", transforms=[
        make("geometry_msgs/msg/TransformStamped", header=stamp, child_frame_id=foxglove.robot_frame(rid),
             transform=make("geometry_msgs/msg/Transform", translation=_vector(x, y), rotation=_yaw(theta)))
        for rid, (x, y, theta) in zip(state.robot_ids, state.poses)])


def robot_status(status: wire.AgentStatus, log_time_ns: int):
    return make("vchain_msgs/msg/RobotStatus", header=header(log_time_ns), robot_id=status.robot_id,
                controller=status.controller, carrying=status.carrying, target=status.target,
                q_values=np.array(status.q_values, np.float64), cumulative_reward=status.cumulative_reward,
                avoidances=status.avoidances, decisions=status.decisions)


def arrival(event: wire.ArrivalEvent, log_time_ns: int):
    return make("vchain_msgs/msg/Arrival", header=header(log_time_ns), robot_id=event.robot_id, target=event.target,
                circuit=event.circuit, delivery=event.delivery, reward=event.reward)


def task_values(event: wire.ValuesEvent, log_time_ns: int):
    return make("vchain_msgs/msg/TaskValues", header=header(log_time_ns), values=np.array(event.values, np.float64))


def robot_event(event: wire.JoinEvent | wire.RemovalEvent, log_time_ns: int):
    if isinstance(event, wire.JoinEvent):
        x, y, theta = event.pose
        return make("vchain_msgs/msg/RobotEvent", header=header(log_time_ns), robot_id=event.robot_id, event="join",
                    x=x, y=y, theta=theta)
    return make("vchain_msgs/msg/RobotEvent", header=header(log_time_ns), robot_id=event.robot_id, event="removal",
                reason=event.reason)


def _marker(stamp, ns: str, marker_id: int, kind: int, primitive: dict | None = None, **fields):
    """A Marker; from one of Foxglove's scene primitives (a cube, cylinder or text dict) when given."""
    if primitive is not None:
        position, orientation = primitive["pose"]["position"], primitive["pose"]["orientation"]
        fields.setdefault("pose", make("geometry_msgs/msg/Pose", position=make("geometry_msgs/msg/Point", **position),
                                       orientation=make("geometry_msgs/msg/Quaternion", **orientation)))
        fields.setdefault("scale", _vector(**primitive["size"]) if "size" in primitive
                          else _vector(z=TEXT_HEIGHT))
        fields.setdefault("color", make("std_msgs/msg/ColorRGBA", **primitive["color"]))
        fields.setdefault("text", primitive.get("text", ""))
    return make("visualization_msgs/msg/Marker", header=stamp, ns=ns, id=marker_id, type=kind, **fields)


_KINDS = (("cubes", 1), ("cylinders", 3), ("texts", 9))   # Marker.CUBE, CYLINDER, TEXT_VIEW_FACING


def arena_markers(scenario: Scenario, values: tuple[float, ...], log_time_ns: int):
    """The arena of Foxglove's /arena scene (walls, block, beacons with their labels) as markers, one namespace an
    entity, so that sending it again replaces it."""
    scene = foxglove.arena_update(scenario, values, 0, 0)
    stamp = header(log_time_ns)
    markers = []
    for entity in scene["entities"]:
        primitives = [(kind, p) for key, kind in _KINDS for p in entity[key]]
        markers += [_marker(stamp, entity["id"], i, kind, p) for i, (kind, p) in enumerate(primitives)]
    return make(MARKER_ARRAY, markers=markers)


# a robot's markers: its body, heading, label and, while it carries, a load on top
BODY, HEADING, LABEL, LOAD = range(4)
DELETE = 2   # Marker.DELETE


def robot_markers(state: wire.WorldState, circuits: dict[str, int], behaviours: dict[str, str], gone: list[str],
                  scenario: Scenario, log_time_ns: int):
    """Each robot of a world state coloured by the circuit of its last arrival (grey before one), with its heading,
    its id and behaviour, and its load while carrying; the markers of robots that left are deleted."""
    stamp = header(log_time_ns)
    body, height = scenario.robot, foxglove.ROBOT_HEIGHT
    markers = []
    for rid, (x, y, theta), carrying in zip(state.robot_ids, state.poses, state.carrying):
        ns = f"robot/{rid}"
        label = rid + (f": {behaviours[rid]}" if rid in behaviours else "")
        markers += [
            _marker(stamp, ns, BODY, 1, pose=_pose(x, y, height / 2, theta),
                    scale=_vector(body.length, body.width, height),
                    color=_colour(foxglove.circuit_colour(circuits.get(rid)))),
            _marker(stamp, ns, HEADING, 0, pose=_pose(x, y, height + 0.02, theta), scale=_vector(0.37, 0.05, 0.12),
                    color=_colour(foxglove.TEXT_COLOUR)),
            _marker(stamp, ns, LABEL, 9, pose=_pose(x, y, height + 0.5, 0.0), scale=_vector(z=TEXT_HEIGHT),
                    color=_colour(foxglove.TEXT_COLOUR), text=label)]
        if carrying:
            markers.append(_marker(stamp, ns, LOAD, 1, pose=_pose(x, y, height + 0.06, theta),
                                   scale=_vector(0.15, 0.15, 0.12), color=_colour((1.0, 0.9, 0.2, 1.0))))
        else:
            markers.append(_marker(stamp, ns, LOAD, 1, action=DELETE))
    for rid in gone:
        markers += [_marker(stamp, f"robot/{rid}", i, 1, action=DELETE) for i in (BODY, HEADING, LABEL, LOAD)]
    return make(MARKER_ARRAY, markers=markers)


# ---------------------------------------------------------------- the stream of one run
@dataclass
class Converter:
    """Turns one run's raw (topic, log time, payload) stream into (bag topic, type name, message), keeping what the
    messages need of earlier ones: the arena, each robot's last scan, command and arrival."""
    scenario: Scenario = field(default_factory=Scenario)   # the paper's until the world's config is read
    values: tuple[float, ...] = ()
    rejected: int = 0
    _scans: dict[str, bytes] = field(default_factory=dict)
    _behaviours: dict[str, str] = field(default_factory=dict)
    _circuits: dict[str, int] = field(default_factory=dict)
    _shown: set[str] = field(default_factory=set)
    _covariance: np.ndarray | None = None

    def feed(self, payload: bytes, log_time_ns: int) -> list[tuple[str, str, object]]:
        try:
            message_cls, _ = wire.peek(payload)
            handler = self._HANDLERS.get(message_cls)
            return [] if handler is None else handler(self, wire.decode(payload, message_cls), log_time_ns)
        except (wire.ProtocolError, ValueError, TypeError, KeyError, IndexError):
            self.rejected += 1
            return []

    def _on_config(self, config: wire.WorldConfig, t: int):
        self.scenario, self.values, self._covariance = from_dict(config.scenario), tuple(config.values), None
        return [(ARENA_TOPIC, MARKER_ARRAY, arena_markers(self.scenario, self.values, t))]

    def _on_values(self, event: wire.ValuesEvent, t: int):
        out = [(VALUES_TOPIC, "vchain_msgs/msg/TaskValues", task_values(event, t))]
        if tuple(event.values) != self.values:   # the beacons' labels show the values
            self.values = tuple(event.values)
            out.append((ARENA_TOPIC, MARKER_ARRAY, arena_markers(self.scenario, self.values, t)))
        return out

    def _on_observation(self, obs: wire.Observation, t: int):
        if self._covariance is None:
            self._covariance = pose_covariance(self.scenario)
        out = [(odom_topic(obs.robot_id), "nav_msgs/msg/Odometry", odometry(obs, self._covariance, t))]
        scan = obs.laser_ranges.tobytes()
        if self._scans.get(obs.robot_id) != scan:   # between its 5 Hz scans a robot is sent its last one again
            self._scans[obs.robot_id] = scan
            out.append((scan_topic(obs.robot_id), "sensor_msgs/msg/LaserScan", laser_scan(obs, self.scenario, t)))
        return out

    def _on_command(self, command: wire.Command, t: int):
        self._behaviours[command.robot_id] = command.behaviour
        return [(cmd_topic(command.robot_id), "geometry_msgs/msg/Twist", twist(command))]

    def _on_status(self, status: wire.AgentStatus, t: int):
        return [(status_topic(status.robot_id), "vchain_msgs/msg/RobotStatus", robot_status(status, t))]

    def _on_arrival(self, event: wire.ArrivalEvent, t: int):
        self._circuits[event.robot_id] = event.circuit
        return [(ARRIVALS_TOPIC, "vchain_msgs/msg/Arrival", arrival(event, t))]

    def _on_robot_event(self, event, t: int):
        if isinstance(event, wire.RemovalEvent):
            for table in (self._circuits, self._behaviours, self._scans):
                table.pop(event.robot_id, None)
        return [(EVENTS_TOPIC, "vchain_msgs/msg/RobotEvent", robot_event(event, t))]

    def _on_state(self, state: wire.WorldState, t: int):
        present = set(state.robot_ids)
        gone, self._shown = sorted(self._shown - present, key=wire.robot_index), present
        robots = robot_markers(state, self._circuits, self._behaviours, gone, self.scenario, t)
        return [(TF_TOPIC, "tf2_msgs/msg/TFMessage", transforms(state, t)), (ROBOTS_TOPIC, MARKER_ARRAY, robots)]

    _HANDLERS = {wire.WorldConfig: _on_config, wire.ValuesEvent: _on_values, wire.Observation: _on_observation,
                 wire.Command: _on_command, wire.AgentStatus: _on_status, wire.ArrivalEvent: _on_arrival,
                 wire.JoinEvent: _on_robot_event, wire.RemovalEvent: _on_robot_event, wire.WorldState: _on_state}


@dataclass
class ExportResult:
    bag: Path
    read: int                                   # messages of the run read from the recording
    counts: dict[str, int]                      # messages written per bag topic
    rejected: int                               # payloads that could not be converted (skipped)

    @property
    def written(self) -> int:
        return sum(self.counts.values())


def export_ros2(recording: Path, bag: Path, progress: Callable[[int, int], None] | None = None) -> ExportResult:
    """Write the run of a vchain recording as a rosbag2 bag in the new directory `bag`.

    Per robot: `/<id>/scan` (sensor_msgs/LaserScan, its frame, each new scan of its 5 Hz laser), `/<id>/odom`
    (nav_msgs/Odometry, its noisy odometry pose in the world frame, every observation), `/<id>/cmd_vel`
    (geometry_msgs/Twist, every command) and `/<id>/status` (vchain_msgs/RobotStatus, at each decision). For the run:
    `/tf` (tf2_msgs/TFMessage, world -> <id> from the true poses of each world state), `/arena_markers` and
    `/robot_markers` (visualization_msgs/MarkerArray: walls, block, beacons by circuit; the robots by the circuit of
    their last arrival), and `/vchain/values`, `/vchain/arrivals`, `/vchain/robot_events` (vchain_msgs, defined in
    ros2_msgs/vchain_msgs/msg). Every stamp, in the headers and in the bag, is the message's log time in the recording.

    `progress(done, total)` is told how many of the file's messages have been read. Raises InputError for what is not a
    vchain recording or a `bag` that exists; a bag left unfinished by an error is removed.
    """
    info = check_export(recording, bag)
    bag = Path(bag)
    try:
        return _write(recording, bag, info.namespace, _counter(progress, info.messages))
    except BaseException:
        shutil.rmtree(bag, ignore_errors=True)   # ours: it did not exist before
        raise


def check_export(recording: Path, bag: Path) -> RecordingInfo:
    """What the recording holds, when it is a vchain recording and `bag` a directory that can be made; else an
    InputError."""
    bag = Path(bag)
    if bag.exists():
        raise InputError(f"{bag} exists: the bag is a new directory")
    if not bag.parent.is_dir():
        raise InputError(f"cannot make {bag}: {bag.parent} is not a directory")
    try:
        return open_recording(recording)
    except RecordingError as exc:
        raise InputError(str(exc)) from None


def _counter(progress, total: int) -> Callable[[int], None]:
    """progress(done, total) every thousand messages and at the end."""
    def count(done: int, last: bool = False) -> None:
        if progress is not None and (last or done % 1000 == 0):
            progress(done, total)
    return count


def _write(recording: Path, bag: Path, namespace: str, count) -> ExportResult:
    store, converter = typestore(), Converter()
    prefix = wire.Keys(namespace).ns + "/"
    connections: dict[str, object] = {}
    result = ExportResult(bag, 0, {}, 0)
    writer = Writer(bag, version=Writer.VERSION_LATEST, storage_plugin=StoragePlugin.MCAP)
    writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)   # zstd chunks, as `ros2 bag -s mcap`'s
    scanned = 0
    with writer:
        for topic, log_time_ns, payload in read_recording(recording):
            scanned += 1
            count(scanned)
            if not topic.startswith(prefix):   # the recording's own Foxglove channels
                continue
            result.read += 1
            for bag_topic, typename, message in converter.feed(payload, log_time_ns):
                connection = connections.get(bag_topic)
                if connection is None:
                    qos = [LATCHED] if bag_topic == ARENA_TOPIC else []
                    connection = connections[bag_topic] = writer.add_connection(
                        bag_topic, typename, typestore=store, offered_qos_profiles=qos)
                writer.write(connection, log_time_ns, store.serialize_cdr(message, typename))
                result.counts[bag_topic] = result.counts.get(bag_topic, 0) + 1
    result.rejected = converter.rejected
    count(scanned, last=True)
    return result
