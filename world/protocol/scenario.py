"""The typed scenario: arena, beacons, robots, sensors, referee and learning parameters, loaded from TOML.

Defaults are the paper's (Dahl, Mataric, Sukhatme) and the 2002-era Stage sensor models.
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import asdict, dataclass, field, fields, is_dataclass, replace
from pathlib import Path
from typing import Any, get_args, get_origin, get_type_hints

from world.protocol.keys import valid_robot_id

SOURCE, SINK = "source", "sink"


class ScenarioError(ValueError):
    """A scenario file or mapping that does not describe a valid world; the message names the field."""


@dataclass(frozen=True)
class Beacon:
    id: int
    circuit: int          # 1-based; circuit 1 is the paper's high-value circuit
    role: str             # "source" or "sink"
    x: float
    y: float


@dataclass(frozen=True)
class Pose:
    x: float
    y: float
    theta: float = 0.0


@dataclass(frozen=True)
class Arena:
    width: float = 12.0
    height: float = 8.0
    walls: tuple[tuple[float, float, float, float], ...] = ()   # inner walls, x1 y1 x2 y2 [m]


@dataclass(frozen=True)
class Layout:
    """A parametrised arena. With kind "block" the arena's walls, its beacons and its start poses follow from
    these numbers (whichever of them the scenario does not list itself): a solid block in the middle, one
    corridor per circuit between the block and the outer wall (circuit 1 along the top), the corridors joined at
    both ends, sources on the west wall and sinks on the east wall. With beacons "corners" each circuit's pair sits
    at the middle of its corridor; with "ends" the two circuits' pairs sit beside each other at the middle of the
    end walls, beacon_spacing apart, so that a change of circuit is as long as a leg of the circuit it goes to
    (this needs navigation.route "circuit", which keeps each circuit to its corridor). With kind "none" (the
    default) the walls, beacons and start poses are as listed."""
    kind: str = "none"
    corridor_width: float = 1.7   # m, from the outer wall to the block
    end_width: float = 1.5        # m, from the block's ends to the end walls, where the corridors meet
    beacons: str = "corners"      # "corners" or "ends"
    beacon_spacing: float = 2.0   # m between circuit 1's and circuit 2's beacon on one end wall ("ends")


@dataclass(frozen=True)
class RobotBody:
    length: float = 0.44
    width: float = 0.38
    max_speed: float = 0.5                      # m/s
    max_turn_rate: float = math.radians(90.0)   # rad/s
    mass: float = 20.0


@dataclass(frozen=True)
class RobotKind:
    """A kind of robot body and the robot ids of that kind. The body fields a scenario leaves out are those of its
    [robot] table (from_dict fills them in). The world alone knows a robot's kind: Scenario.to_dict, what every
    robot is told of the world, leaves the kinds out."""
    name: str
    ids: tuple[str, ...]
    length: float = RobotBody.length
    width: float = RobotBody.width
    max_speed: float = RobotBody.max_speed
    max_turn_rate: float = RobotBody.max_turn_rate
    mass: float = RobotBody.mass

    @property
    def body(self) -> RobotBody:
        return RobotBody(self.length, self.width, self.max_speed, self.max_turn_rate, self.mass)


@dataclass(frozen=True)
class Laser:
    beams: int = 181
    fov_deg: float = 180.0
    max_range: float = 8.0
    noise_std: float = 0.01      # m, Gaussian per beam
    rate_hz: float = 5.0         # the SICK of the paper's era; the beacon finder reads its scans


@dataclass(frozen=True)
class BeaconFinder:
    detect_range: float = 4.0    # a beacon is seen up to here, if in line of sight
    id_range: float = 1.5        # its id is read up to here; beyond, id -1
    fov_deg: float = 180.0


@dataclass(frozen=True)
class BlobFinder:
    fov_deg: float = 60.0
    max_range: float = 8.0
    image_width: int = 160       # pixels, for the apparent size of a blob (10 Hz: every control tick)


@dataclass(frozen=True)
class Odometry:
    noise_std: float = 0.01      # m, Gaussian on x and y each tick (no drift)
    heading_noise_std: float = 0.005


@dataclass(frozen=True)
class Referee:
    arrival_radius: float = 0.8                  # m from robot centre to beacon
    circuit_values: tuple[float, ...] = (17.0, 14.0)   # r1, r2
    performance_weights: tuple[float, float] = (10.0, 1.0)   # high-value, low-value circuit


@dataclass(frozen=True)
class Learning:
    alpha: float = 0.1
    gamma: float = 0.95
    epsilon: float = 0.1
    q_init: float = 0.1          # Q starts uniform in [-q_init, q_init]
    punishment: float = 3.0      # p, per avoidance of another robot


@dataclass(frozen=True)
class Avoidance:
    """The paper's avoidance of another robot (a minimum laser proximity together with a visible colour
    marking), which is punished, and the obstacle-avoidance behaviour, which is how robots get by."""
    laser_proximity: float = 1.0         # m: something this close ahead ...
    marking_range: float = 8.0           # ... while a colour marking is seen this close: an avoidance
    rearm_seconds: float = 0.5           # the condition must clear this long before the next one counts
    front_half_angle_deg: float = 30.0   # what "ahead" means, for both
    avoid_distance: float = 0.6          # m: obstacle avoidance steers away below this


@dataclass(frozen=True)
class Navigation:
    """How target-location approach finds its way round the known map (robot_agent/routes.py). "shortest": the
    shortest way round the inner walls; "circuit": to a target of another circuit by that circuit's lane (its
    corridor), so that a change of circuit senses the avoidances of the circuit it goes to; "pickup": as "circuit"
    to a source, and to a sink by the lane of the source the robot loaded at, so that a change of circuit at the
    sink decision keeps to the loaded robot's corridor and crosses over at the end, and no two circuits' legs make
    a one-way loop through both corridors."""
    route: str = "shortest"


ROUTES = ("shortest", "circuit", "pickup")
LANE_ROUTES = ("circuit", "pickup")   # the routes that drive by a circuit's lane (its corridor)


@dataclass(frozen=True)
class Clock:
    dt: float = 0.1                  # control period [s]
    physics_substeps: int = 2
    state_period: float = 0.5        # ground-truth world state for recordings [s]


@dataclass(frozen=True)
class Scenario:
    name: str = "paper"
    # Each circuit runs along a 1.7 m corridor on either side of a solid block; the corridors meet at both
    # 1.7 m rather than 1.8: with 1.8 the Eq. 3 margin s(2,3) - s(1,4) was only about 0.2 (docs/calibration.md).
    # ends, so robots can cross between circuits but every way runs through a corridor. Robots on one
    # circuit must get past each other there, so interference grows with their number.
    arena: Arena = field(default_factory=lambda: Arena(walls=(
        (1.5, 6.3, 10.5, 6.3), (10.5, 6.3, 10.5, 1.7), (10.5, 1.7, 1.5, 1.7), (1.5, 1.7, 1.5, 6.3))))
    beacons: tuple[Beacon, ...] = (
        Beacon(0, 1, SOURCE, 0.0, 7.15), Beacon(1, 1, SINK, 12.0, 7.15),
        Beacon(2, 2, SOURCE, 0.0, 0.85), Beacon(3, 2, SINK, 12.0, 0.85),
    )
    # The first six at the ends, between the circuits, so no robot starts nearer to one circuit.
    start_poses: tuple[Pose, ...] = (
        Pose(0.75, 2.6, math.pi / 2), Pose(11.25, 2.6, math.pi / 2), Pose(0.75, 4.0, math.pi / 2),
        Pose(11.25, 4.0, math.pi / 2), Pose(0.75, 5.4, math.pi / 2), Pose(11.25, 5.4, math.pi / 2),
        Pose(4.0, 7.15, 0.0), Pose(4.0, 0.85, 0.0), Pose(6.0, 7.15, 0.0), Pose(6.0, 0.85, 0.0),
        Pose(8.0, 7.15, 0.0), Pose(8.0, 0.85, 0.0),
    )
    layout: Layout = field(default_factory=Layout)
    robot: RobotBody = field(default_factory=RobotBody)
    robot_kinds: tuple[RobotKind, ...] = ()   # robots not named in one have the body of `robot`
    laser: Laser = field(default_factory=Laser)
    beacon_finder: BeaconFinder = field(default_factory=BeaconFinder)
    blob_finder: BlobFinder = field(default_factory=BlobFinder)
    odometry: Odometry = field(default_factory=Odometry)
    referee: Referee = field(default_factory=Referee)
    learning: Learning = field(default_factory=Learning)
    avoidance: Avoidance = field(default_factory=Avoidance)
    navigation: Navigation = field(default_factory=Navigation)
    clock: Clock = field(default_factory=Clock)

    @property
    def circuits(self) -> int:
        return max(b.circuit for b in self.beacons)

    def beacon(self, beacon_id: int) -> Beacon | None:
        for b in self.beacons:
            if b.id == beacon_id:
                return b
        return None

    def targets(self, circuit: int, role: str) -> list[Beacon]:
        return [b for b in self.beacons if b.circuit == circuit and b.role == role]

    def lane(self, circuit: int) -> tuple[tuple[float, float], tuple[float, float]]:
        """The line a circuit's robots drive along: from its first source to its first sink, or with the block
        layout's beacons at the ends the middle of its corridor between the block's ends (so that a robot coming
        from the other circuit's beacon heads for the corridor's mouth, not along the end wall past this
        circuit's beacon)."""
        if self.layout.kind == "block" and self.layout.beacons == "ends" and circuit in (1, 2):
            w, e = self.layout.corridor_width, self.layout.end_width
            y = self.arena.height - w / 2 if circuit == 1 else w / 2
            return (e, y), (self.arena.width - e, y)
        source, sink = self.targets(circuit, SOURCE)[0], self.targets(circuit, SINK)[0]
        return (source.x, source.y), (sink.x, sink.y)

    def kind_of(self, robot_id: str) -> RobotKind | None:
        """The kind that names robot_id, or None for a robot of the default body."""
        return next((k for k in self.robot_kinds if robot_id in k.ids), None)

    def body(self, robot_id: str) -> RobotBody:
        """The body the world simulates for robot_id: its kind's, or the default `robot`."""
        kind = self.kind_of(robot_id)
        return self.robot if kind is None else kind.body

    def check_robots(self, robot_ids: list[str]) -> None:
        """Raise ScenarioError if a kind names a robot that is not one of a run's robot_ids."""
        for i, kind in enumerate(self.robot_kinds):
            for robot_id in kind.ids:
                if robot_id not in robot_ids:
                    raise ScenarioError(f"robot_kinds[{i}].ids: {robot_id} is not one of the run's {len(robot_ids)} "
                                        f"robots ({', '.join(robot_ids[:3])}{', ...' if len(robot_ids) > 3 else ''})")

    def to_dict(self) -> dict:
        """The scenario as the world tells it to every robot and recorder: without the robot kinds, so that a
        robot learns its own body only through its own motion."""
        table = asdict(self)
        del table["robot_kinds"]
        return table

    def with_values(self, values: tuple[float, ...]) -> "Scenario":
        return replace(self, referee=replace(self.referee, circuit_values=tuple(values)))


def _convert(value: Any, hint: Any, where: str) -> Any:
    origin = get_origin(hint)
    if is_dataclass(hint):
        if not isinstance(value, dict):
            raise ScenarioError(f"{where}: expected a table")
        return _build(hint, value, where)
    if origin is tuple:
        args = get_args(hint)
        if not isinstance(value, (list, tuple)):
            raise ScenarioError(f"{where}: expected a list")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(v, args[0], f"{where}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ScenarioError(f"{where}: expected {len(args)} items, got {len(value)}")
        return tuple(_convert(v, a, f"{where}[{i}]") for i, (v, a) in enumerate(zip(value, args)))
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ScenarioError(f"{where}: expected a number, got {value!r}")
        return float(value)
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(f"{where}: expected an integer, got {value!r}")
        return value
    if hint is str:
        if not isinstance(value, str):
            raise ScenarioError(f"{where}: expected a string, got {value!r}")
        return value
    raise ScenarioError(f"{where}: unsupported type {hint}")


def _build(cls: Any, table: dict, where: str):
    hints = get_type_hints(cls)
    names = {f.name for f in fields(cls)}
    unknown = set(table) - names
    if unknown:
        raise ScenarioError(f"{where}: unknown field {sorted(unknown)[0]!r}")
    kwargs = {k: _convert(v, hints[k], f"{where}.{k}" if where else k) for k, v in table.items()}
    try:
        return cls(**kwargs)
    except TypeError as exc:
        raise ScenarioError(f"{where or 'scenario'}: {exc}") from None


def validate(scenario: Scenario) -> Scenario:
    if not scenario.beacons:
        raise ScenarioError("beacons: need at least one source and one sink")
    ids = [b.id for b in scenario.beacons]
    if len(set(ids)) != len(ids):
        raise ScenarioError("beacons: ids must be unique")
    for i, b in enumerate(scenario.beacons):
        if b.role not in (SOURCE, SINK):
            raise ScenarioError(f"beacons[{i}].role: must be 'source' or 'sink', got {b.role!r}")
        if b.circuit < 1:
            raise ScenarioError(f"beacons[{i}].circuit: must be 1 or more")
        if not (0 <= b.x <= scenario.arena.width and 0 <= b.y <= scenario.arena.height):
            raise ScenarioError(f"beacons[{i}]: ({b.x}, {b.y}) lies outside the arena")
    for c in range(1, scenario.circuits + 1):
        if not scenario.targets(c, SOURCE) or not scenario.targets(c, SINK):
            raise ScenarioError(f"beacons: circuit {c} needs a source and a sink")
    if len(scenario.referee.circuit_values) != scenario.circuits:
        raise ScenarioError(f"referee.circuit_values: need one value per circuit ({scenario.circuits})")
    if not scenario.start_poses:
        raise ScenarioError("start_poses: need at least one")
    positive = [("arena.width", scenario.arena.width), ("arena.height", scenario.arena.height),
                ("clock.dt", scenario.clock.dt), ("laser.max_range", scenario.laser.max_range),
                ("robot.max_speed", scenario.robot.max_speed), ("laser.beams", scenario.laser.beams),
                ("clock.physics_substeps", scenario.clock.physics_substeps)]
    for name, value in positive:
        if value <= 0:
            raise ScenarioError(f"{name}: must be positive, got {value}")
    ticks_per_scan = 1 / (scenario.laser.rate_hz * scenario.clock.dt) if scenario.laser.rate_hz > 0 else 0
    if ticks_per_scan < 1 or abs(ticks_per_scan - round(ticks_per_scan)) > 1e-6:
        raise ScenarioError(f"laser.rate_hz: must divide the control rate {1 / scenario.clock.dt:g} Hz, "
                            f"got {scenario.laser.rate_hz:g}")
    if scenario.navigation.route not in ROUTES:
        raise ScenarioError(f"navigation.route: must be one of {', '.join(ROUTES)}, got {scenario.navigation.route!r}")
    if not 0 <= scenario.learning.epsilon <= 1:
        raise ScenarioError("learning.epsilon: must be in [0, 1]")
    _validate_kinds(scenario.robot_kinds)
    return scenario


_KIND_POSITIVE = ("length", "width", "max_speed", "max_turn_rate", "mass")


def _validate_kinds(kinds: tuple[RobotKind, ...]) -> None:
    names: set[str] = set()
    owner: dict[str, str] = {}
    for i, kind in enumerate(kinds):
        where = f"robot_kinds[{i}]"
        if not kind.name or kind.name in names:
            raise ScenarioError(f"{where}.name: must be a unique, non-empty name, got {kind.name!r}")
        names.add(kind.name)
        if not kind.ids:
            raise ScenarioError(f"{where}.ids: name at least one robot")
        for robot_id in kind.ids:
            if not valid_robot_id(robot_id):
                raise ScenarioError(f"{where}.ids: {robot_id!r} is not a robot id (r0, r1, ...)")
            if robot_id in owner:
                raise ScenarioError(f"{where}.ids: {robot_id} is already of kind {owner[robot_id]!r}")
            owner[robot_id] = kind.name
        for name in _KIND_POSITIVE:
            if getattr(kind, name) <= 0:
                raise ScenarioError(f"{where}.{name}: must be positive, got {getattr(kind, name)}")


def _kinds_with_defaults(table: dict) -> dict:
    """The table with every robot kind's missing body fields taken from its [robot] table."""
    kinds, robot = table.get("robot_kinds"), table.get("robot", {})
    if not isinstance(kinds, list) or not isinstance(robot, dict):
        return table   # _build names the wrong type
    body = {k: v for k, v in robot.items() if k in _KIND_POSITIVE}
    return {**table, "robot_kinds": [{**body, **k} if isinstance(k, dict) else k for k in kinds]}


LAYOUTS = ("none", "block")
BEACON_PLACES = ("corners", "ends")
_LAID_OUT = ("arena.walls", "beacons", "start_poses")   # what a layout generates


def block_layout(width: float, height: float, layout: Layout) -> dict:
    """The walls, beacons and start poses of the "block" layout in an arena of width x height."""
    w, e = layout.corridor_width, layout.end_width
    x0, x1, y0, y1 = e, width - e, w, height - w
    walls = ((x0, y1, x1, y1), (x1, y1, x1, y0), (x1, y0, x0, y0), (x0, y0, x0, y1))
    top, bottom = height - w / 2, w / 2   # the corridors' middles
    high, low = (height / 2 + layout.beacon_spacing / 2, height / 2 - layout.beacon_spacing / 2) \
        if layout.beacons == "ends" else (top, bottom)   # circuit 1's beacons, circuit 2's
    beacons = (Beacon(0, 1, SOURCE, 0.0, high), Beacon(1, 1, SINK, width, high),
               Beacon(2, 2, SOURCE, 0.0, low), Beacon(3, 2, SINK, width, low))
    # six in the ends, between the corridors, so that no robot starts nearer to one circuit; then in the corridors
    ends = [Pose(x, height / 2 + dy, math.pi / 2) for dy in (-1.4, 0.0, 1.4) for x in (e / 2, width - e / 2)]
    corridors = [Pose(x * width / 12.0, y, 0.0) for x in (4.0, 6.0, 8.0) for y in (top, bottom)]
    return {"arena.walls": walls, "beacons": beacons, "start_poses": tuple(ends + corridors)}


def _apply_layout(scenario: Scenario, table: dict) -> Scenario:
    layout = scenario.layout
    if layout.kind not in LAYOUTS:
        raise ScenarioError(f"layout.kind: must be one of {', '.join(LAYOUTS)}, got {layout.kind!r}")
    if layout.kind == "none":
        return scenario
    a = scenario.arena
    if not (0 < layout.corridor_width < a.height / 2 and 0 < layout.end_width < a.width / 2):
        raise ScenarioError(f"layout: corridor_width must be in (0, {a.height / 2:g}) and end_width in "
                            f"(0, {a.width / 2:g}), got {layout.corridor_width:g} and {layout.end_width:g}")
    if layout.beacons not in BEACON_PLACES:
        raise ScenarioError(f"layout.beacons: must be one of {', '.join(BEACON_PLACES)}, got {layout.beacons!r}")
    if layout.beacons == "ends":
        if not 0 < layout.beacon_spacing < a.height - 2 * layout.corridor_width:
            raise ScenarioError(f"layout.beacon_spacing: must be in (0, {a.height - 2 * layout.corridor_width:g}) "
                                f"(the block's end), got {layout.beacon_spacing:g}")
        if scenario.navigation.route not in LANE_ROUTES:
            raise ScenarioError('layout.beacons = "ends" needs navigation.route "circuit" or "pickup": by the shortest '
                                'route a leg could take either corridor, and the circuits would share them')
    made = block_layout(a.width, a.height, layout)
    given = {"arena.walls": "walls" in table.get("arena", {}), "beacons": "beacons" in table,
             "start_poses": "start_poses" in table}
    current = {"arena.walls": a.walls, "beacons": scenario.beacons, "start_poses": scenario.start_poses}
    for name in _LAID_OUT:
        if given[name] and current[name] != made[name]:
            raise ScenarioError(f"{name}: listed, and not what layout {layout.kind!r} makes; give one or the other")
    return replace(scenario, arena=replace(a, walls=made["arena.walls"]), beacons=made["beacons"],
                   start_poses=made["start_poses"])


def from_dict(table: dict) -> Scenario:
    return validate(_apply_layout(_build(Scenario, _kinds_with_defaults(table), ""), table))


PACKAGED = Path(__file__).resolve().parent.parent / "scenarios"   # world/scenarios/NAME.toml


def packaged_names() -> list[str]:
    return sorted(p.stem for p in PACKAGED.glob("*.toml"))


def scenario_path(name: str | Path) -> Path:
    """A scenario file's path: the path itself, or for a bare name such as "paper" the packaged
    world/scenarios/NAME.toml (when no file of that name is here)."""
    path = Path(name)
    if path.exists() or path.suffix == ".toml" or len(path.parts) > 1:   # "block-1.85" is a name
        return path
    packaged = PACKAGED / f"{path.name}.toml"
    return packaged if packaged.is_file() else path


def load(path: str | Path | None = None) -> Scenario:
    """The scenario in a TOML file (or a packaged one by name: see scenario_path), or the paper's when path is
    None; fields not given keep the defaults."""
    if path is None:
        return Scenario()
    path = scenario_path(path)
    try:
        table = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ScenarioError(f"{path}: no such scenario file or packaged scenario (packaged: "
                            f"{', '.join(packaged_names())})") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"{path}: cannot read: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML: {exc}") from None
    try:
        return from_dict(table)
    except ScenarioError as exc:
        raise ScenarioError(f"{path}: {exc}") from None
