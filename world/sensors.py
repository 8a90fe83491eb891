"""Every robot's laser, beacon-finder and colour-blob readings from ground-truth poses, vectorised with numpy.
Pure geometry, no I/O and no physics engine, so the world, tests and offline tools all get identical readings.

Written for few numpy calls per tick: at these sizes (a handful of robots, 181 beams) a call costs about a
microsecond, more than its arithmetic. So:
- everything static is computed once, including which inner walls close an axis-aligned rectangle (a block):
  a beam or a sight line meets such a block where it enters it, one slab test instead of four segment tests;
- positions and headings are complex numbers, so every change of frame is one product;
- the robot-to-robot (and robot-to-beacon) offsets, distances and bearings of a tick are computed once and shared
  by the laser and both finders;
- the sight lines of the beacon finder and of the blob finder are tested together, in one pass, against every
  block, wall and robot (the arena's own walls cannot cut a line between points inside it, so they are skipped
  whenever every robot is inside).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from world.protocol.scenario import Scenario

_WALL_TOLERANCE = 0.05    # m: a beacon's own wall must not hide it
_WINDOW_MARGIN = 1e-6     # beam-index slack so the angular cull never drops a grazing beam
_INF = math.inf
_REACH_KEPT = 1 << 20     # cells of a precomputed sight-line reach table (8 MB); beyond it, built per tick
CULL_MIN_ROBOTS = 48      # from this many robots on, only what is within sensor range is tested (same readings)
_WIDTH_CLASSES = (4, 8, 16, 32, 64, 128, 256, 512, 1024, 1 << 62)   # beam-window widths tested together
_CULL_MARGIN = 1e-3       # m of slack on every "provably out of range" test, far above any rounding


def _quiet():
    """Floating-point state for the sensor arithmetic: x / 0 and 0 / 0 are expected (rays parallel to an axis
    give inf, or nan that the comparisons reject) and must not warn."""
    return np.errstate(divide="ignore", invalid="ignore")


@dataclass
class SensorFrame:
    laser_ranges: np.ndarray                          # (N, beams) float32, metres
    beacons: list[list[tuple[float, float, float]]]   # per robot: (id or -1.0, range m, bearing rad)
    blobs: list[list[tuple[float, float, float]]]     # per robot: (bearing rad, range m, size px)


def wrap_angle(angle: np.ndarray) -> np.ndarray:
    """Angles wrapped to (-pi, pi]."""
    return np.pi - np.mod(np.pi - angle, 2.0 * np.pi)


def relative_bearing(frames: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """Bearing of each offset vector seen from its frame's heading, in (-pi, pi]."""
    cos, sin = frames[..., 2], frames[..., 3]
    ox, oy = offset[..., 0], offset[..., 1]
    return wrap_angle(np.arctan2(cos * oy - sin * ox, cos * ox + sin * oy))


def _block_hits(low: np.ndarray, high: np.ndarray, centre: np.ndarray, inverse: np.ndarray) -> np.ndarray:
    """(N, beams) range at which each beam (from `centre`, with 1 / direction `inverse`, (N, 2, beams)) meets the
    axis-aligned block low..high ((2, 1) corners), inf where it misses: a beam from outside meets it where it
    enters, from inside where it leaves."""
    t1, t2 = (low - centre) * inverse, (high - centre) * inverse
    near, far = np.fmin(t1, t2), np.fmax(t1, t2)
    near, far = np.maximum(near[:, 0], near[:, 1]), np.minimum(far[:, 0], far[:, 1])
    t = np.where(near >= 0.0, near, far)
    return np.where((near <= far) & (far >= 0.0), t, _INF)


def _cuts(low: np.ndarray, high: np.ndarray, origin: np.ndarray, step: np.ndarray, reach: np.ndarray) -> np.ndarray:
    """True where a sight line (origin + u step, both in the occluder's frame, x and y on the last axis) crosses
    the rectangle low..high before the line parameter `reach`; a line that starts inside meets it where it
    leaves, and a line along a wall's own line gets nan: no crossing."""
    t1 = (low - origin) / step
    t2 = (high - origin) / step
    lo, hi = np.fmin(t1, t2), np.fmax(t1, t2)
    near = np.maximum(lo[..., 0], lo[..., 1])
    far = np.minimum(hi[..., 0], hi[..., 1])
    return (near <= far) & (far >= 0.0) & (np.where(near >= 0.0, near, far) < reach)


def axis_rectangles(segments) -> tuple[list[tuple[float, float, float, float]], list[tuple[float, ...]]]:
    """Split wall segments into axis-aligned rectangles that four of them close exactly, as
    (x_min, y_min, x_max, y_max), and the segments left over."""
    segments = [tuple(float(v) for v in s) for s in segments]
    ends = [tuple(sorted(((x1, y1), (x2, y2)))) for x1, y1, x2, y2 in segments]
    used: set[int] = set()
    rectangles = []

    def find(end, taken):
        return next((k for k, e in enumerate(ends) if k not in used and k not in taken and e == end), None)

    for i, ((x0, y0), (x1, y1)) in enumerate(ends):
        if i in used or y0 != y1 or x0 == x1:
            continue
        for j, ((u0, v0), (u1, v1)) in enumerate(ends):
            if j in used or j == i or v0 != v1 or v0 == y0 or (u0, u1) != (x0, x1):
                continue
            low, high = min(y0, v0), max(y0, v0)
            left = find(((x0, low), (x0, high)), (i, j))
            right = find(((x1, low), (x1, high)), (i, j, left))
            if left is not None and right is not None:
                used.update((i, j, left, right))
                rectangles.append((x0, low, x1, high))
                break
    return rectangles, [s for k, s in enumerate(segments) if k not in used]


class _Geometry:
    """One tick's poses as the sensors use them, and what robots and beacons look like from each robot."""

    __slots__ = ("n", "xy", "cs", "position", "heading", "unheading", "offset", "polar", "distance", "bearing",
                 "overlap", "inside")

    def __init__(self, model: "SensorModel", poses: np.ndarray):
        n = self.n = len(poses)
        self.xy = np.ascontiguousarray(poses[:, :2])            # (N, 2) centres
        cs = self.cs = np.empty((n, 2))                          # (N, 2) cos, sin of the headings
        np.cos(poses[:, 2], out=cs[:, 0])
        np.sin(poses[:, 2], out=cs[:, 1])
        self.position = self.xy.view(np.complex128).reshape(n)  # the same numbers as complex x + iy
        self.heading = cs.view(np.complex128).reshape(n)
        self.unheading = self.heading.conjugate()                # turns world offsets into a robot's frame
        layout = model._layout(n)
        # [robot, other]: other robots first, then the beacons; offset is other minus robot in the world frame
        offset = self.offset = np.concatenate([self.position, model._beacon_position]) - self.position[:, None]
        local = offset * self.unheading[:, None]                  # the same offsets in the robot's own frame
        polar = self.polar = np.empty((2, n, layout.columns))   # distance and bearing, gathered together
        self.distance, self.bearing = polar[0], polar[1]
        np.hypot(offset.real, offset.imag, out=self.distance)
        self.distance += layout.self_inf                             # a robot never sees itself
        np.arctan2(local.imag, local.real, out=self.bearing)      # in [-pi, pi]; -pi is reported as pi
        # a centre inside another robot's circumcircle happens only when bodies overlap (never in the physics)
        self.overlap = n > 1 and float(np.minimum.reduce(self.distance[:, :n], axis=None)) <= model.body_radius
        # every centre strictly inside the arena box (the physics keeps them there)
        width, height = model._width, model._height
        self.inside = all(0.0 < x < width and 0.0 < y < height for x, y in self.xy.tolist())


class _Occluders:
    """Everything that can cut a sight line, as rectangles in their own frames: static ones first, robots last."""

    def __init__(self, centre: np.ndarray, unaxis: np.ndarray, half: np.ndarray, n: int, columns: int,
                 body_half: tuple[float, float]):
        static = self.static = len(centre)
        self.n, self.columns = n, columns
        # buffers whose robot part each tick overwrites
        self.centres = np.concatenate([centre, np.zeros(n, dtype=np.complex128)])
        self.turns = np.concatenate([unaxis, np.ones(n, dtype=np.complex128)])
        self.high = np.concatenate([half.reshape(-1, 2), np.tile(body_half, (n, 1))])
        self.low = -self.high
        # the static occluders' axis-aligned bounding boxes (x_min, y_min, x_max, y_max), for culling
        axis = unaxis.conjugate()
        hx, hy = half.reshape(-1, 2)[:, 0], half.reshape(-1, 2)[:, 1]
        ex = np.abs(hx * axis.real) + np.abs(hy * axis.imag)
        ey = np.abs(hx * axis.imag) + np.abs(hy * axis.real)
        self.boxes = np.stack([centre.real - ex, centre.imag - ey, centre.real + ex, centre.imag + ey])
        # per (robot, other) sight line: the line parameter before which a crossing counts; -inf (never) for
        # the robot itself and, for a line to another robot, that robot. Kept whole only while it is small:
        # at 500 robots it would be (N, N + beacons, static + N), over a gigabyte.
        self.reach = None
        if n * columns * (static + n) <= _REACH_KEPT:
            reach = np.ones((n, columns, static + n))
            robots = np.arange(n)
            reach[robots, :, static + robots] = -_INF
            reach[robots[:, None], robots[None, :], static + robots[None, :]] = -_INF
            self.reach = reach.reshape(n * columns, static + n)

    def reach_of(self, pair: np.ndarray) -> np.ndarray:
        """(lines, occluders) reach of the sight lines `pair` (flat indices into the geometry), a new array."""
        if self.reach is not None:
            return self.reach[pair]
        reach = np.ones((len(pair), self.static + self.n))
        rows = np.arange(len(pair))
        viewer, other = np.divmod(pair, self.columns)
        reach[rows, self.static + viewer] = -_INF
        robot = other < self.n
        reach[rows[robot], self.static + other[robot]] = -_INF
        return reach


class _Layout:
    """Constants that depend only on the number of robots, built once per robot count."""

    def __init__(self, model: "SensorModel", n: int):
        k = len(model._beacon_position)
        columns = n + k
        self.columns = columns
        self.self_inf = np.zeros((n, columns))
        self.self_inf[:, :n][np.eye(n, dtype=bool)] = _INF
        # what each column of the geometry needs to be seen: robots by the camera, beacons by the beacon finder
        self.blob_range = np.concatenate([np.full(n, model._blob_max_range), np.full(k, -1.0)])
        self.both_range = np.concatenate([np.full(n, model._blob_max_range), np.full(k, model._beacon_detect)])
        self.half_fov = np.concatenate([np.full(n, model._blob_fov / 2.0), np.full(k, model._beacon_half_fov)])
        self.tolerance = np.concatenate([np.zeros(n), np.full(k, _WALL_TOLERANCE)])
        body = model.body_half_extents
        self.occluders_inside = _Occluders(*model._inner_occluders, n, columns, body)
        self.occluders_all = _Occluders(*model._all_occluders, n, columns, body)


class SensorModel:
    """The scenario's sensors, with everything that does not depend on the poses computed once.

    One instance serves one thread: it keeps per-robot-count scratch buffers between calls.
    """

    def __init__(self, scenario: Scenario):
        self.scenario = scenario
        arena, laser = scenario.arena, scenario.laser
        w, h = arena.width, arena.height
        boundary = [(0.0, 0.0, w, 0.0), (w, 0.0, w, h), (w, h, 0.0, h), (0.0, h, 0.0, 0.0)]
        self.wall_segments = np.array(boundary + [tuple(s) for s in arena.walls], dtype=np.float64)
        self.inner_wall_segments = self.wall_segments[4:]
        self.beam_angles = self._beam_angles(laser.beams, math.radians(laser.fov_deg))
        # a robot's window (under 180 deg wide) can straddle the +-pi seam only in a field wider than 180 deg
        self.window_shifts = np.array([-2.0 * np.pi, 0.0, 2.0 * np.pi] if laser.fov_deg > 180.0 else [0.0])
        self.beam_directions = np.stack([np.cos(self.beam_angles), np.sin(self.beam_angles)], axis=-1)
        self.beacon_positions = np.array([(b.x, b.y) for b in scenario.beacons], dtype=np.float64).reshape(-1, 2)
        self.beacon_ids = np.array([float(b.id) for b in scenario.beacons])
        half_l, half_w = scenario.robot.length / 2.0, scenario.robot.width / 2.0
        # counter-clockwise corners; edge k runs corner k -> k+1: left side, rear, right side, front
        self.body_corners = np.array([(half_l, half_w), (-half_l, half_w), (-half_l, -half_w), (half_l, -half_w)])
        self.body_half_extents = (half_l, half_w)
        self.body_radius = math.hypot(half_l, half_w)
        self.cull_min_robots = CULL_MIN_ROBOTS   # tests set it to 0 or to a huge number to compare both ways
        self._precompute(scenario)

    def _precompute(self, scenario: Scenario) -> None:
        laser, arena = scenario.laser, scenario.arena
        beams = self._beams = len(self.beam_angles)
        self._max_range = float(laser.max_range)
        self._noise_std = float(laser.noise_std)
        self._extent = np.array([arena.width, arena.height])
        self._width, self._height = float(arena.width), float(arena.height)
        ux, uy = self.beam_directions[:, 0], self.beam_directions[:, 1]
        self._ux, self._uy = ux.copy(), uy.copy()
        self._beam_complex = ux + 1j * uy
        step = float((self.beam_angles[-1] - self.beam_angles[0]) / (beams - 1)) if beams > 1 else 1.0
        self._beams_per_radian = 1.0 / step
        self._first_beam = float(self.beam_angles[0]) / step
        self._window_whole = np.where(self.window_shifts == 0.0, beams - 1, -1)
        self._arange = np.arange(beams + 1)
        self._body_low = -np.array(self.body_half_extents)
        self._body_high = np.array(self.body_half_extents)
        # inner walls: closed axis-aligned rectangles (blocks), and loose segments
        rectangles, loose = axis_rectangles(self.inner_wall_segments)
        blocks = np.array(rectangles, dtype=np.float64).reshape(-1, 4)
        self._blocks = [(b[:2].reshape(2, 1), b[2:].reshape(2, 1)) for b in blocks]   # (low, high) corners
        loose = np.array(loose, dtype=np.float64).reshape(-1, 4)
        self._loose = len(loose)
        self._loose_ax, self._loose_ay = loose[:, 0].copy(), loose[:, 1].copy()
        self._loose_ex, self._loose_ey = loose[:, 2] - loose[:, 0], loose[:, 3] - loose[:, 1]
        # sight-line occluders: blocks and loose walls (walls as rectangles of zero width), and the arena walls
        self._inner_occluders = self._occluders(blocks, loose)
        self._all_occluders = self._occluders(blocks, np.concatenate([loose, self.wall_segments[:4]]))
        bf, cam = scenario.beacon_finder, scenario.blob_finder
        self._beacon_position = self.beacon_positions[:, 0] + 1j * self.beacon_positions[:, 1]
        # beacons in the closed arena box: a line from inside to one meets the arena walls only at its end
        self._beacons_in_box = bool(((self.beacon_positions >= 0.0) & (self.beacon_positions <= self._extent)).all())
        self._beacon_detect = float(bf.detect_range)
        self._beacon_id_range = float(bf.id_range)
        self._beacon_half_fov = math.radians(bf.fov_deg) / 2.0
        self._blob_fov = math.radians(cam.fov_deg)
        self._blob_max_range = float(cam.max_range)
        self._blob_half_width = scenario.robot.width / 2.0
        self._image_width = cam.image_width
        self._layouts: dict[int, _Layout] = {}

    @staticmethod
    def _occluders(blocks: np.ndarray, walls: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(centres, turns into their frames, half extents) of blocks and of walls of non-zero length."""
        ax, ay = walls[:, 0], walls[:, 1]
        ex, ey = walls[:, 2] - ax, walls[:, 3] - ay
        length = np.hypot(ex, ey)
        real = length > 0.0
        centre = np.concatenate([(blocks[:, 0] + blocks[:, 2]) / 2.0 + 1j * (blocks[:, 1] + blocks[:, 3]) / 2.0,
                                 ((ax + ex / 2.0) + 1j * (ay + ey / 2.0))[real]])
        unaxis = np.concatenate([np.ones(len(blocks), dtype=np.complex128),
                                 ((ex - 1j * ey) / np.where(real, length, 1.0))[real]])
        half = np.concatenate([np.stack([(blocks[:, 2] - blocks[:, 0]) / 2.0, (blocks[:, 3] - blocks[:, 1]) / 2.0],
                                        axis=1),
                               np.stack([length / 2.0, np.zeros_like(length)], axis=1)[real]])
        return centre, unaxis, half

    def _layout(self, n: int) -> _Layout:
        layout = self._layouts.get(n)
        if layout is None:
            layout = self._layouts[n] = _Layout(self, n)
        return layout

    @staticmethod
    def _beam_angles(beams: int, fov: float) -> np.ndarray:
        if beams == 1:
            return np.zeros(1)
        return np.linspace(-fov / 2.0, fov / 2.0, beams)

    def robot_segments(self, poses: np.ndarray) -> np.ndarray:
        """(N, 4, 4): the four edges x1, y1, x2, y2 of each robot rectangle."""
        poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
        c, s = np.cos(poses[:, 2])[:, None], np.sin(poses[:, 2])[:, None]
        lx, ly = self.body_corners[:, 0], self.body_corners[:, 1]
        corners = np.stack([poses[:, :1] + c * lx - s * ly, poses[:, 1:2] + s * lx + c * ly], axis=-1)
        return np.concatenate([corners, np.roll(corners, -1, axis=1)], axis=-1)

    @staticmethod
    def robot_frames(poses: np.ndarray) -> np.ndarray:
        """(N, 4): centre x, centre y, cos heading, sin heading of each robot rectangle."""
        frames = np.empty((len(poses), 4))
        frames[:, :2] = poses[:, :2]
        np.cos(poses[:, 2], out=frames[:, 2])
        np.sin(poses[:, 2], out=frames[:, 3])
        return frames

    def sense(self, poses: np.ndarray, rng: np.random.Generator, laser: bool = True) -> SensorFrame:
        """Readings of every robot from the (N, 3) true poses x, y, theta; rng draws the laser noise.

        With laser=False only the colour blobs are computed (laser and beacons are None): the laser and the
        beacon finder it drives run slower than the camera.
        """
        poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
        with _quiet():   # rays parallel to an axis divide by zero: inf, or nan that the tests drop
            geometry = _Geometry(self, poses)
            ranges = self._laser(geometry, rng) if laser else None
            beacons, blobs = self._sightings(geometry, laser)
        return SensorFrame(laser_ranges=ranges, beacons=beacons, blobs=blobs)

    @staticmethod
    def _poses_of(frames: np.ndarray) -> np.ndarray:
        return np.column_stack([frames[:, 0], frames[:, 1], np.arctan2(frames[:, 3], frames[:, 2])])

    def laser_ranges(self, frames: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """The laser alone, from (N, 4) robot_frames."""
        with _quiet():
            return self._laser(_Geometry(self, self._poses_of(frames)), rng)

    def beacon_readings(self, frames: np.ndarray) -> list[list[tuple[float, float, float]]]:
        with _quiet():
            return self._sightings(_Geometry(self, self._poses_of(frames)), True)[0]

    def blob_readings(self, frames: np.ndarray) -> list[list[tuple[float, float, float]]]:
        with _quiet():
            return self._sightings(_Geometry(self, self._poses_of(frames)), False)[1]

    # -- laser ------------------------------------------------------------------------------------

    def beam_world_directions(self, frames: np.ndarray) -> np.ndarray:
        """(N, beams, 2) unit vectors of every beam in the world frame."""
        c, s = frames[:, 2:3], frames[:, 3:4]
        bx, by = self._ux, self._uy
        return np.stack([c * bx - s * by, s * bx + c * by], axis=-1)

    def _laser(self, g: _Geometry, rng: np.random.Generator) -> np.ndarray:
        ranges = self._wall_ranges(g) if g.n else np.empty((0, self._beams))
        if g.n >= self.cull_min_robots:
            self._add_robot_hits_culled(ranges, g)
        elif g.n > 1:
            self._add_robot_hits(ranges, g)
        if self._noise_std > 0.0:
            ranges += rng.normal(0.0, self._noise_std, ranges.shape)
            np.maximum(ranges, 0.0, out=ranges)     # np.clip(ranges, 0, max_range), then float32, in two calls
        return np.minimum(ranges, self._max_range, out=np.empty(ranges.shape, dtype=np.float32))

    def _wall_ranges(self, g: _Geometry) -> np.ndarray:
        """(N, beams) distance to the nearest wall, at most max_range."""
        n, beams = g.n, self._beams
        # every beam in the world frame, one complex product; [:, 0] is dx, [:, 1] dy
        product = g.heading[:, None] * self._beam_complex
        direction = np.empty((n, 2, beams))                                   # (N, 2, beams)
        direction[:, 0], direction[:, 1] = product.real, product.imag
        centre = g.xy[:, :, None]
        inverse = 1.0 / direction
        if g.inside:
            # From inside the arena box a beam leaves through the wall it runs toward: per axis the positive of
            # the two crossings (a beam parallel to an axis gets +inf there; fmax drops a 0 * inf).
            exits = np.fmax((self._extent[:, None] - centre) * inverse, -centre * inverse)
            ranges = np.fmin(exits[:, 0], exits[:, 1])
        else:
            ranges = self._box_entry_or_exit(centre, direction)
        if n >= self.cull_min_robots:
            self._add_block_ranges_culled(ranges, g, centre, inverse)
        else:
            for low, high in self._blocks:
                np.fmin(ranges, _block_hits(low, high, centre, inverse), out=ranges)
        if self._loose:
            # ray o + t d against wall a + u e, w = a - o: t = (w x e) / (d x e), u = (w x d) / (d x e)
            dx, dy = direction[:, 0:1], direction[:, 1:2]                               # (N, 1, beams)
            wx, wy = self._loose_ax - centre[:, 0], self._loose_ay - centre[:, 1]        # (N, walls)
            ex, ey = self._loose_ex[:, None], self._loose_ey[:, None]
            inverse = 1.0 / (dx * ey - dy * ex)                                        # (N, walls, beams)
            t = (wx * self._loose_ey - wy * self._loose_ex)[:, :, None] * inverse
            u = (wx[:, :, None] * dy - wy[:, :, None] * dx) * inverse
            hit = (t >= 0.0) & (u >= 0.0) & (u <= 1.0)     # parallel: u is inf or nan and fails
            np.fmin(ranges, np.minimum.reduce(np.where(hit, t, _INF), axis=1), out=ranges)
        np.minimum(ranges, self._max_range, out=ranges)
        return ranges

    def _add_block_ranges_culled(self, ranges: np.ndarray, g: _Geometry, centre: np.ndarray,
                                 inverse: np.ndarray) -> None:
        """The blocks' slab test of _wall_ranges, each block only for the robots within laser range of it: a
        beam meets a block no nearer than the block's box is, and anything beyond max_range is cut to it."""
        reach = (self._max_range + _CULL_MARGIN) ** 2
        x, y = g.xy[:, 0], g.xy[:, 1]
        for low, high in self._blocks:
            dx = np.maximum(np.maximum(low[0, 0] - x, x - high[0, 0]), 0.0)
            dy = np.maximum(np.maximum(low[1, 0] - y, y - high[1, 0]), 0.0)
            rows = (dx * dx + dy * dy <= reach).nonzero()[0]
            if not len(rows):
                continue
            ranges[rows] = np.fmin(ranges[rows], _block_hits(low, high, centre[rows], inverse[rows]))

    def _box_entry_or_exit(self, centre: np.ndarray, direction: np.ndarray) -> np.ndarray:
        """The general slab test against the arena box, for centres on or outside its edge."""
        step = np.where(np.abs(direction) < 1e-12, 1e-12, direction)
        t1, t2 = -centre / step, (self._extent[:, None] - centre) / step
        lo, hi = np.minimum(t1, t2), np.maximum(t1, t2)
        near, far = np.maximum(lo[:, 0], lo[:, 1]), np.minimum(hi[:, 0], hi[:, 1])
        return np.where((near <= far) & (far >= 0.0), np.where(near >= 0.0, near, far), _INF)

    def _add_robot_hits(self, ranges: np.ndarray, g: _Geometry) -> None:
        """Lower ranges (in place) where beams hit other robots.

        A robot only subtends a few degrees, so only the beams inside its circumcircle's angular window are
        tested against it: every (viewer, target) window is padded to the widest one (repeating its last beam)
        so that the slab tests of all of them run as one (pairs, width) array.
        """
        n, shifts = g.n, len(self.window_shifts)
        distance = g.distance[:, :n]
        near = distance < self._max_range + self.body_radius
        lo, hi = self._beam_windows(distance, g.bearing[:, :n], g.overlap)
        if shifts > 1:
            near = near[..., None]
        flat = ((hi >= lo) & near).ravel().nonzero()[0]
        if not len(flat):
            return
        pair = flat // shifts if shifts > 1 else flat
        # each beam and the viewer's centre in the target's frame: a complex product each, [viewer, target]
        turn = (g.heading[:, None] * g.unheading).ravel()[pair]
        origin = (g.offset[:, :n] * g.unheading).ravel()[pair]          # minus the viewer in the target's frame
        self._beam_hits(ranges, g, pair, lo.ravel()[flat].astype(np.int64), hi.ravel()[flat].astype(np.int64),
                        turn, origin)

    def _beam_windows(self, distance: np.ndarray, bearing: np.ndarray, inside: bool) -> tuple[np.ndarray, ...]:
        """First and last beam (as floats; lo > hi: none) of the angular window of each target's circumcircle at
        `distance` and `bearing` from its viewer; with a field over 180 deg, one window per shift on a last axis."""
        beams, shifts, radius = self._beams, len(self.window_shifts), self.body_radius
        # (without overlap every other centre is outside the circumcircle, so radius / distance < 1)
        half = np.arcsin(np.minimum(radius / distance, 1.0) if inside else radius / distance)
        half = half * self._beams_per_radian + _WINDOW_MARGIN
        centre = bearing * self._beams_per_radian - self._first_beam
        if shifts > 1:
            centre = centre[..., None] + self.window_shifts * self._beams_per_radian
            half = half[..., None]
        lo = np.maximum(np.ceil(centre - half), 0.0)
        hi = np.minimum(np.floor(centre + half), beams - 1)
        if inside:
            # when inside, one window (the unshifted one) covers every beam and the others none
            within = distance <= radius if shifts == 1 else (distance <= radius)[..., None]
            lo = np.where(within, 0.0, lo)
            hi = np.where(within, self._window_whole if shifts > 1 else beams - 1, hi)
        return lo, hi

    def _add_robot_hits_culled(self, ranges: np.ndarray, g: _Geometry) -> None:
        """_add_robot_hits for many robots: the window arithmetic only for the pairs within laser range, and the
        slab tests in groups of similar window width instead of all padded to the widest."""
        n, beams, shifts = g.n, self._beams, len(self.window_shifts)
        near = (g.distance[:, :n] < self._max_range + self.body_radius).ravel().nonzero()[0]  # viewer * n + target
        if not len(near):
            return
        lo, hi = self._beam_windows(g.distance[:, :n].ravel()[near], g.bearing[:, :n].ravel()[near], g.overlap)
        flat = (hi >= lo).ravel().nonzero()[0]
        if not len(flat):
            return
        pair = near[flat // shifts] if shifts > 1 else near[flat]
        lo = lo.ravel()[flat].astype(np.int64)
        hi = hi.ravel()[flat].astype(np.int64)
        viewer, target = np.divmod(pair, n)
        unheading = g.unheading[target]
        turn = g.heading[viewer] * unheading
        origin = g.offset[viewer, target] * unheading
        width = hi - lo + 1
        below = 0
        for bound in _WIDTH_CLASSES:
            group = ((width > below) & (width <= bound)).nonzero()[0]
            below = bound
            if len(group):
                self._beam_hits(ranges, g, pair[group], lo[group], hi[group], turn[group], origin[group])
            if below >= beams:
                break

    def _beam_hits(self, ranges: np.ndarray, g: _Geometry, pair: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                   turn: np.ndarray, origin: np.ndarray) -> None:
        """Lower ranges where the beams lo..hi of each (viewer, target) `pair` (viewer * N + target) hit the
        target, all padded to the widest window (repeating its last beam); turn and origin are the viewer's
        heading and minus its centre in the target's frame."""
        n, beams, inside = g.n, self._beams, g.overlap
        width = int(np.maximum.reduce(hi - lo)) + 1
        beam = np.minimum(lo[:, None] + self._arange[:width], hi[:, None])   # (pairs, width)
        count = len(pair)
        direction = (turn[:, None] * self._beam_complex[beam]).view(np.float64).reshape(count, width, 2)
        origin = origin.view(np.float64).reshape(count, 1, 2)
        t1 = (self._body_low + origin) / direction
        t2 = (self._body_high + origin) / direction
        lo_t, hi_t = np.fmin(t1, t2), np.fmax(t1, t2)
        near_t = np.maximum(lo_t[..., 0], lo_t[..., 1])
        far_t = np.minimum(hi_t[..., 0], hi_t[..., 1])
        if inside:   # a beam from inside a rectangle meets it where it leaves
            near_t = np.where(near_t >= 0.0, near_t, far_t)
        t = np.where((near_t <= far_t) & (far_t >= 0.0), near_t, _INF)
        viewer = pair // n
        np.minimum.at(ranges.reshape(-1), (viewer[:, None] * beams + beam).ravel(), t.ravel())

    # -- beacon finder and colour blobs -------------------------------------------------------------

    def _sightings(self, g: _Geometry, with_beacons: bool):
        """(beacons or None, blobs) per robot. Every sight line of both finders is checked in one pass."""
        n = g.n
        beacons = [[] for _ in range(n)] if with_beacons else None
        blobs = [[] for _ in range(n)]
        if n == 0:
            return beacons, blobs
        layout = self._layout(n)
        reach = layout.both_range if with_beacons else layout.blob_range
        flat = ((g.distance < reach) & (np.abs(g.bearing) <= layout.half_fov)).ravel().nonzero()[0]
        if not len(flat):
            return beacons, blobs
        polar = g.polar.reshape(2, -1)[:, flat]
        distance = polar[0]                                   # also the length of each sight line
        blocked = self._sight_blocked(g, flat, distance, with_beacons)
        columns, ids, id_range = layout.columns, self.beacon_ids, self._beacon_id_range
        atan2, half_width, scale, pi = math.atan2, self._blob_half_width, self._image_width / self._blob_fov, math.pi
        distances, bearings = polar.tolist()
        for index, r, b, cut in zip(flat.tolist(), distances, bearings, blocked.tolist()):
            if cut:
                continue
            if b == -pi:
                b = pi
            i, other = divmod(index, columns)
            other -= n
            if other < 0:     # another robot: (bearing, range, size in pixels)
                blobs[i].append((b, r, max(2.0 * atan2(half_width, r) * scale, 1.0)))
            else:             # a beacon: (id or -1, range, bearing)
                beacons[i].append((float(ids[other]) if r <= id_range else -1.0, r, b))
        return beacons, blobs

    def _sight_blocked(self, g: _Geometry, pair: np.ndarray, length: np.ndarray, with_beacons: bool) -> np.ndarray:
        """(M,) True where the sight line of each `pair` (a flat index into the geometry: from a robot to
        another robot, or to a beacon) is cut by a block or a wall (for a beacon: more than the tolerance before
        it), or by the rectangle of a robot other than the two it joins.

        One slab test of every line against every occluder, in the occluder's own frame, in the line's
        parameter: 0 at the start, 1 at the end.
        """
        layout = self._layout(g.n)
        inside = g.inside and (self._beacons_in_box or not with_beacons)
        occluders = layout.occluders_inside if inside else layout.occluders_all
        if g.n >= self.cull_min_robots:
            return self._sight_blocked_culled(g, occluders, pair, length, with_beacons)
        turns = occluders.turns
        turns[occluders.static:] = g.unheading
        centres = occluders.centres
        centres[occluders.static:] = g.position
        origin = (g.position[pair // layout.columns][:, None] - centres) * turns      # (lines, occluders) complex
        step = g.offset.ravel()[pair][:, None] * turns
        m, count = origin.shape
        origin = origin.view(np.float64).reshape(m, count, 2)
        step = step.view(np.float64).reshape(m, count, 2)
        # where each line's crossing must come to count: 1 (its end), before a beacon by the tolerance,
        # and -inf for the two robots it joins
        reach = occluders.reach_of(pair)
        if with_beacons:
            reach[:, :occluders.static] = ((length - layout.tolerance[pair % layout.columns]) / length)[:, None]
        return np.logical_or.reduce(_cuts(occluders.low, occluders.high, origin, step, reach), axis=1)

    def _sight_blocked_culled(self, g: _Geometry, occluders: _Occluders, pair: np.ndarray, length: np.ndarray,
                              with_beacons: bool) -> np.ndarray:
        """_sight_blocked for many robots: the same slab test, element for element, but only of the (line,
        occluder) pairs whose bounding boxes meet. A line can cross a rectangle before its end only where its
        box meets the rectangle's, so every pair left out is one the full test finds uncut."""
        layout = self._layout(g.n)
        n, columns, static = g.n, layout.columns, occluders.static
        m = len(pair)
        viewer, other = np.divmod(pair, columns)
        start = g.position[viewer]
        step_world = g.offset.ravel()[pair]
        end = start + step_world
        margin = _CULL_MARGIN
        x0, x1 = np.minimum(start.real, end.real) - margin, np.maximum(start.real, end.real) + margin
        y0, y1 = np.minimum(start.imag, end.imag) - margin, np.maximum(start.imag, end.imag) + margin
        # static occluders: every line against every box
        bx0, by0, bx1, by1 = occluders.boxes
        line_s, occ_s = ((x0[:, None] <= bx1) & (x1[:, None] >= bx0) & (y0[:, None] <= by1)
                         & (y1[:, None] >= by0)).nonzero()
        # robots: only those near the viewer can meet a line from it (within the longest line plus a body)
        longest = float(np.maximum.reduce(length)) + self.body_radius + margin
        near_rows, near_cols = (g.distance[:, :n] <= longest).nonzero()   # the diagonal is inf: never itself
        counts = np.bincount(near_rows, minlength=n)
        first = np.concatenate([[0], np.cumsum(counts)[:-1]])
        per_line = counts[viewer]
        line_r = np.repeat(np.arange(m), per_line)
        line_start = np.cumsum(per_line) - per_line
        occ_r = near_cols[np.repeat(first[viewer], per_line) + np.arange(len(line_r)) - np.repeat(line_start, per_line)]
        px, py, r = g.xy[occ_r, 0], g.xy[occ_r, 1], self.body_radius
        keep = ((x0[line_r] <= px + r) & (x1[line_r] >= px - r) & (y0[line_r] <= py + r) & (y1[line_r] >= py - r)
                & (occ_r != other[line_r]))     # the robot a line goes to never cuts it
        line_r, occ_r = line_r[keep], occ_r[keep] + static
        lines = np.concatenate([line_s, line_r])
        occ = np.concatenate([occ_s, occ_r])
        blocked = np.zeros(m, dtype=bool)
        if not len(lines):
            return blocked
        turns = occluders.turns
        turns[static:] = g.unheading
        centres = occluders.centres
        centres[static:] = g.position
        turn = turns[occ]
        origin = ((start[lines] - centres[occ]) * turn).view(np.float64).reshape(-1, 2)
        step = (step_world[lines] * turn).view(np.float64).reshape(-1, 2)
        reach = np.ones(len(lines))
        if with_beacons:
            static_reach = (length - layout.tolerance[other]) / length
            reach[:len(line_s)] = static_reach[line_s]
        blocked[lines[_cuts(occluders.low[occ], occluders.high[occ], origin, step, reach)]] = True
        return blocked
