"""Every robot's laser, beacon-finder and colour-blob readings from ground-truth poses.
Pure geometry, no I/O and no physics engine, so the world, tests and offline tools all get identical readings.

The per-tick geometry shared by all sensors (offsets, distances and bearings between robots and beacons) is
computed with numpy, a few calls for all robots at once. The loops over beams and sight lines are compiled
(world/sensor_kernels.py), because at these sizes (a handful of robots, 181 beams) a numpy call costs more
than its arithmetic. Everything static is computed once, including which inner walls close an axis-aligned
rectangle (a block): a beam or a sight line meets such a block where it enters it, one slab test instead of four
segment tests. The arena's own walls cannot cut a line between points inside it, so the sight lines skip them
whenever every robot is inside. From CULL_MIN_ROBOTS robots on, blocks out of laser range and occluders whose
bounding box misses a sight line's are skipped: the same readings, found faster.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from world.protocol.scenario import Scenario

_WALL_TOLERANCE = 0.05    # m: a beacon's own wall must not hide it
CULL_MIN_ROBOTS = 48      # from this many robots on, only what is within sensor range is tested (same readings)
_FLOAT64 = np.dtype(np.float64)
_CULL_MARGIN = 1e-3       # m of slack on every "provably out of range" test, far above any rounding


@dataclass
class SensorFrame:
    laser_ranges: np.ndarray                          # (N, beams) float32, metres
    beacons: list[list[tuple[float, float, float]]]   # per robot: (id or -1.0, range m, bearing rad)
    blobs: list[list[tuple[float, float, float]]]     # per robot: (bearing rad, range m, size px)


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


def compile_kernels() -> None:
    """Compile every variant of the sensor kernels into numba's cache (world/__pycache__), so that the first
    tick of a run does not wait for the compiler; `make install` does this once."""
    poses = np.array([[2.0, 0.8, 0.1], [3.0, 0.9, 3.0], [-1.0, 0.9, 1.0]])
    for cull in (False, True):
        model = SensorModel(Scenario())
        model.cull_min_robots = 0 if cull else 10 ** 9
        model.sense(poses, np.random.default_rng(0))
        model.sense(poses, np.random.default_rng(0), laser=False)


class _Geometry:
    """One tick's poses as the sensors use them, and what robots and beacons look like from each robot."""

    __slots__ = ("n", "xy", "cs", "position", "heading", "unheading", "offset", "distance", "bearing", "overlap",
                 "inside")

    def __init__(self, model: "SensorModel", poses: np.ndarray):
        n = self.n = len(poses)
        layout = model._layout(n)
        # the model's scratch for this robot count: nothing of a tick's geometry outlives its sense()
        self.xy, self.cs, self.unheading = layout.xy, layout.cs, layout.unheading
        self.offset, self.distance, self.bearing = layout.offset, layout.distance, layout.bearing
        self.position, self.heading = layout.position, layout.heading
        nearest, self.inside = model._kernels.pair_geometry(poses, model.beacon_positions, model._extent, self.xy,
                                                            self.cs, self.unheading, self.offset, layout.local,
                                                            self.distance)
        np.arctan2(layout.local[1], layout.local[0], out=self.bearing)   # in [-pi, pi]; -pi is reported as pi
        # a centre inside another robot's circumcircle happens only when bodies overlap (never in the physics)
        self.overlap = n > 1 and nearest <= model.body_radius


class _Occluders:
    """Everything static that can cut a sight line, as rectangles in their own frames (walls have zero width)."""

    def __init__(self, centre: np.ndarray, unaxis: np.ndarray, half: np.ndarray):
        half = half.reshape(-1, 2)
        # per occluder: centre x, y, the turn into its frame (re, im), half extents x, y
        self.frames = np.ascontiguousarray(np.column_stack([centre.real, centre.imag, unaxis.real, unaxis.imag,
                                                            half]))
        # their axis-aligned bounding boxes (x_min, y_min, x_max, y_max), for culling
        axis = unaxis.conjugate()
        ex = np.abs(half[:, 0] * axis.real) + np.abs(half[:, 1] * axis.imag)
        ey = np.abs(half[:, 0] * axis.imag) + np.abs(half[:, 1] * axis.real)
        self.boxes = np.ascontiguousarray(np.column_stack([centre.real - ex, centre.imag - ey, centre.real + ex,
                                                           centre.imag + ey]))


class _Layout:
    """Constants that depend only on the number of robots, built once per robot count."""

    def __init__(self, model: "SensorModel", n: int):
        k = len(model.beacon_positions)
        columns = n + k
        self.columns = columns
        # what each column of the geometry needs to be seen: robots by the camera, beacons by the beacon finder
        self.blob_range = np.concatenate([np.full(n, model._blob_max_range), np.full(k, -1.0)])
        self.both_range = np.concatenate([np.full(n, model._blob_max_range), np.full(k, model._beacon_detect)])
        self.half_fov = np.concatenate([np.full(n, model._blob_fov / 2.0), np.full(k, model._beacon_half_fov)])
        self.tolerance = np.concatenate([np.zeros(n), np.full(k, _WALL_TOLERANCE)])
        # scratch, overwritten by every sense(): the pose geometry (centres, cos and sin of the headings, their
        # conjugates; per robot and column the world offset, its robot-frame x and y, distance and bearing), the
        # laser's ranges and noise, what the finders see
        self.xy, self.cs, self.unheading = np.empty((n, 2)), np.empty((n, 2)), np.empty(n, dtype=np.complex128)
        self.position = self.xy.view(np.complex128).reshape(n)   # the same numbers as complex x + iy
        self.heading = self.cs.view(np.complex128).reshape(n)
        self.offset = np.empty((n, columns), dtype=np.complex128)
        self.local = np.empty((2, n, columns))
        self.distance, self.bearing = np.empty((n, columns)), np.empty((n, columns))
        self.ranges, self.noise = np.empty((n, model._beams)), np.empty((n, model._beams))
        self.seen_index = np.empty(n * columns, dtype=np.int64)
        self.seen_range, self.seen_bearing = np.empty(n * columns), np.empty(n * columns)


class SensorModel:
    """The scenario's sensors, with everything that does not depend on the poses computed once.

    One instance serves one thread: it keeps per-robot-count scratch buffers between calls.
    """

    def __init__(self, scenario: Scenario):
        # imported here, not at the top, so that processes that import this module without sensing (an agent's
        # command line parser) never load numba
        from world import sensor_kernels
        self._kernels = sensor_kernels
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
        # the largest body's circumradius: what the robot hits' windows and the culling must allow for
        self.body_radius = max([math.hypot(half_l, half_w)] + [math.hypot(k.length / 2.0, k.width / 2.0)
                                                              for k in scenario.robot_kinds])
        self._bodies: dict = {}   # robot count (one kind) or robot ids: half extents (N, 2), blob half widths
        self.cull_min_robots = CULL_MIN_ROBOTS   # tests set it to 0 or to a huge number to compare both ways
        self._precompute(scenario)

    def _precompute(self, scenario: Scenario) -> None:
        laser, arena = scenario.laser, scenario.arena
        beams = self._beams = len(self.beam_angles)
        self._max_range = float(laser.max_range)
        self._noise_std = float(laser.noise_std)
        self._extent = np.array([arena.width, arena.height])
        step = float((self.beam_angles[-1] - self.beam_angles[0]) / (beams - 1)) if beams > 1 else 1.0
        # the robot hits' angular windows: (max_range + radius, radius, beams per radian, first beam's index)
        self._window = np.array([self._max_range + self.body_radius, self.body_radius, 1.0 / step,
                                 float(self.beam_angles[0]) / step])
        # inner walls: closed axis-aligned rectangles (blocks), and loose segments
        rectangles, loose_segments = axis_rectangles(self.inner_wall_segments)
        blocks = np.array(rectangles, dtype=np.float64).reshape(-1, 4)
        self._blocks = blocks                                          # x_min, y_min, x_max, y_max
        loose = np.array(loose_segments, dtype=np.float64).reshape(-1, 4)
        self._loose = np.ascontiguousarray(np.column_stack([loose[:, :2], loose[:, 2:] - loose[:, :2]]))
        # sight-line occluders: blocks and loose walls (walls as rectangles of zero width), and the arena walls
        self._inner_occluders = _Occluders(*self._occluders(blocks, loose))
        self._all_occluders = _Occluders(*self._occluders(blocks, np.concatenate([loose, self.wall_segments[:4]])))
        bf, cam = scenario.beacon_finder, scenario.blob_finder
        # beacons in the closed arena box: a line from inside to one meets the arena walls only at its end
        self._beacons_in_box = bool(((self.beacon_positions >= 0.0) & (self.beacon_positions <= self._extent)).all())
        self._beacon_detect = float(bf.detect_range)
        self._beacon_id_range = float(bf.id_range)
        self._beacon_half_fov = math.radians(bf.fov_deg) / 2.0
        self._blob_fov = math.radians(cam.fov_deg)
        self._blob_max_range = float(cam.max_range)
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

    def body_halves(self, n: int, robot_ids: list[str] | None = None) -> tuple[np.ndarray, list[float]]:
        """Each robot's body half extents (N, 2) and half width (its blob's), by its kind; robot_ids None: the
        default body for all."""
        ids = tuple(robot_ids) if robot_ids is not None and self.scenario.robot_kinds else None
        key: int | tuple[str, ...] = n if ids is None else ids
        bodies = self._bodies.get(key)
        if bodies is None:
            of = [self.scenario.robot] * n if ids is None else [self.scenario.body(r) for r in ids]
            halves = np.array([(b.length / 2.0, b.width / 2.0) for b in of], dtype=np.float64).reshape(n, 2)
            bodies = self._bodies[key] = (halves, [b.width / 2.0 for b in of])
        return bodies

    def sense(self, poses: np.ndarray, rng: np.random.Generator, laser: bool = True,
              robot_ids: list[str] | None = None) -> SensorFrame:
        """Readings of every robot from the (N, 3) true poses x, y, theta; rng draws the laser noise; robot_ids
        (in the poses' order) give each body its kind's size.

        With laser=False only the colour blobs are computed (laser and beacons are None): the laser and the
        beacon finder it drives run slower than the camera.
        """
        if not (poses.__class__ is np.ndarray and poses.dtype is _FLOAT64 and poses.shape[-1:] == (3,)
                and poses.strides == (24, 8)):
            poses = np.ascontiguousarray(poses, dtype=np.float64).reshape(-1, 3)   # (the world's always are)
        geometry = _Geometry(self, poses)
        halves, half_widths = self.body_halves(geometry.n, robot_ids)
        ranges = self._laser(geometry, rng, halves) if laser else None
        beacons, blobs = self._sightings(geometry, laser, halves, half_widths)
        return SensorFrame(laser_ranges=ranges, beacons=beacons, blobs=blobs)   # type: ignore[arg-type]  # None: no laser

    # -- laser ------------------------------------------------------------------------------------

    def _laser(self, g: _Geometry, rng: np.random.Generator, halves: np.ndarray) -> np.ndarray:
        n = g.n
        layout = self._layout(n)
        ranges = layout.ranges
        cull_reach = (self._max_range + _CULL_MARGIN) ** 2 if n >= self.cull_min_robots else -1.0
        self._kernels.wall_ranges(g.xy, g.cs, self.beam_directions, self._extent, g.inside, self._blocks,
                                  self._loose, cull_reach, self._max_range, ranges)
        if n > 1:
            self._kernels.robot_hits(g.heading, g.offset, g.distance, g.bearing, g.overlap, self._window,
                                     self.window_shifts, self.beam_directions, halves, ranges)
        scan = np.empty(ranges.shape, dtype=np.float32)
        if self._noise_std > 0.0:   # what rng.normal(0.0, std, shape) draws, bit for bit, without allocating
            noise = rng.standard_normal(out=layout.noise)
            # added and clipped to [0, max_range] in the kernel: four ufunc calls cost more than the arithmetic
            self._kernels.noisy_ranges(ranges, noise, self._noise_std, self._max_range, scan)
            return scan
        return np.minimum(ranges, self._max_range, out=scan)

    # -- beacon finder and colour blobs -------------------------------------------------------------

    def _sightings(self, g: _Geometry, with_beacons: bool, halves: np.ndarray, half_widths: list[float]):
        """(beacons or None, blobs) per robot. Every sight line of both finders is checked in one pass."""
        n = g.n
        beacons: list[list] | None = [[] for _ in range(n)] if with_beacons else None
        blobs: list[list] = [[] for _ in range(n)]
        if n == 0:
            return beacons, blobs
        layout = self._layout(n)
        # the arena's own walls cannot cut a line between points inside it
        inside = g.inside and (self._beacons_in_box or not with_beacons)
        occluders = self._inner_occluders if inside else self._all_occluders
        cull = (_CULL_MARGIN, self.body_radius) if n >= self.cull_min_robots else None
        count = self._kernels.visible_lines(
            g.distance, g.bearing, layout.both_range if with_beacons else layout.blob_range, layout.half_fov,
            layout.tolerance, with_beacons, g.position, g.unheading, g.offset, occluders.frames, occluders.boxes,
            halves, cull, layout.seen_index, layout.seen_range, layout.seen_bearing)
        if not count:
            return beacons, blobs
        columns, ids, id_range = layout.columns, self.beacon_ids, self._beacon_id_range
        atan2, scale, pi = math.atan2, self._image_width / self._blob_fov, math.pi
        for index, r, b in zip(layout.seen_index[:count].tolist(), layout.seen_range[:count].tolist(),
                               layout.seen_bearing[:count].tolist()):
            if b == -pi:
                b = pi
            i, other = divmod(index, columns)
            other -= n
            if other < 0:     # another robot: (bearing, range, size in pixels)
                blobs[i].append((b, r, max(2.0 * atan2(half_widths[other + n], r) * scale, 1.0)))
            else:             # a beacon: (id or -1, range, bearing)
                beacons[i].append((float(ids[other]) if r <= id_range else -1.0, r, b))   # type: ignore[index]
        return beacons, blobs
