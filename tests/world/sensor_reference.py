"""The straightforward sensor model the vectorised one in world/sensors.py replaced, kept as a test oracle:
every beam against every wall segment, the arena box by a slab test, robots by slab tests in angular windows,
and the beacon and blob sight lines each against every wall and robot."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from world.protocol.scenario import Scenario

_PARALLEL_EPS = 1e-12     # a ray this close to parallel to a segment or slab never crosses it
_WALL_TOLERANCE = 0.05    # m: a beacon's own wall must not hide it
_WINDOW_MARGIN = 1e-6     # beam-index slack so the angular cull never drops a grazing beam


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


def ray_hits(origins: np.ndarray, directions: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """Distance along each unit ray to its segment (inf when missed); all arguments broadcast.

    origins and directions end in (x, y), segments in (x1, y1, x2, y2).
    """
    ax, ay = segments[..., 0], segments[..., 1]
    ex, ey = segments[..., 2] - ax, segments[..., 3] - ay
    dx, dy = directions[..., 0], directions[..., 1]
    wx, wy = ax - origins[..., 0], ay - origins[..., 1]
    denom = dx * ey - dy * ex
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (wx * ey - wy * ex) / denom
        s = (wx * dy - wy * dx) / denom
    hit = (np.abs(denom) > _PARALLEL_EPS) & (t >= 0.0) & (s >= 0.0) & (s <= 1.0)
    return np.where(hit, t, np.inf)


def ray_box_hits(origins: np.ndarray, directions: np.ndarray, frames: np.ndarray, half_extents) -> np.ndarray:
    """Distance along each unit ray to the edges of its rectangle (inf when missed); all arguments broadcast.

    frames end in (centre x, centre y, cos heading, sin heading). A slab test in the rectangle's own frame:
    the entry distance, or the exit distance for a ray starting inside, is the nearest edge crossing.
    """
    cos, sin = frames[..., 2], frames[..., 3]
    rx, ry = origins[..., 0] - frames[..., 0], origins[..., 1] - frames[..., 1]
    dx, dy = directions[..., 0], directions[..., 1]
    near, far = None, None
    for offset, step, half in ((cos * rx + sin * ry, cos * dx + sin * dy, half_extents[0]),
                               (cos * ry - sin * rx, cos * dy - sin * dx, half_extents[1])):
        # a ray parallel to a slab gets a huge finite crossing: never within range, and no 0/0
        step = np.where(np.abs(step) < _PARALLEL_EPS, _PARALLEL_EPS, step)
        t1, t2 = (-half - offset) / step, (half - offset) / step
        lo, hi = np.minimum(t1, t2), np.maximum(t1, t2)
        near = lo if near is None else np.maximum(near, lo)
        far = hi if far is None else np.minimum(far, hi)
    t = np.where(near >= 0.0, near, far)
    return np.where((near <= far) & (far >= 0.0), t, np.inf)


def expand_windows(first: np.ndarray, counts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Flatten index windows [first, first + count) into (window index, element index) pairs."""
    owner = np.repeat(np.arange(len(counts)), counts)
    starts = np.cumsum(counts) - counts
    return owner, first[owner] + np.arange(counts.sum()) - starts[owner]


class SensorModel:
    """The scenario's sensors, with everything that does not depend on the poses computed once."""

    def __init__(self, scenario: Scenario):
        self.scenario = scenario
        arena, laser = scenario.arena, scenario.laser
        w, h = arena.width, arena.height
        boundary = [(0.0, 0.0, w, 0.0), (w, 0.0, w, h), (w, h, 0.0, h), (0.0, h, 0.0, 0.0)]
        self.wall_segments = np.array(boundary + [tuple(s) for s in arena.walls], dtype=np.float64)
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
        self.arena_frame = np.array([w / 2.0, h / 2.0, 1.0, 0.0])
        self.arena_half_extents = (w / 2.0, h / 2.0)
        self.inner_wall_segments = self.wall_segments[4:]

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
        return np.column_stack([poses[:, 0], poses[:, 1], np.cos(poses[:, 2]), np.sin(poses[:, 2])])

    def sense(self, poses: np.ndarray, rng: np.random.Generator, laser: bool = True) -> SensorFrame:
        """Readings of every robot from the (N, 3) true poses x, y, theta; rng draws the laser noise.

        With laser=False only the colour blobs are computed (laser and beacons are None): the laser and the
        beacon finder it drives run slower than the camera.
        """
        poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
        frames = self.robot_frames(poses)
        return SensorFrame(
            laser_ranges=self.laser_ranges(frames, rng) if laser else None,
            beacons=self.beacon_readings(frames) if laser else None,
            blobs=self.blob_readings(frames),
        )

    # -- laser ------------------------------------------------------------------------------------

    def beam_world_directions(self, frames: np.ndarray) -> np.ndarray:
        """(N, beams, 2) unit vectors of every beam in the world frame."""
        c, s = frames[:, 2:3], frames[:, 3:4]
        bx, by = self.beam_directions[:, 0], self.beam_directions[:, 1]
        return np.stack([c * bx - s * by, s * bx + c * by], axis=-1)

    def laser_ranges(self, frames: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        laser = self.scenario.laser
        centres = frames[:, None, :2]
        directions = self.beam_world_directions(frames)
        # the boundary walls form one box, so a single slab test replaces four segment tests
        ranges = ray_box_hits(centres, directions, self.arena_frame, self.arena_half_extents)
        if len(self.inner_wall_segments):
            inner = ray_hits(centres[..., None, :], directions[:, :, None, :], self.inner_wall_segments)
            ranges = np.minimum(ranges, inner.min(axis=-1))
        ranges = np.minimum(ranges, laser.max_range)
        self._add_robot_hits(ranges, frames, directions)
        if laser.noise_std > 0.0:
            ranges = np.clip(ranges + rng.normal(0.0, laser.noise_std, ranges.shape), 0.0, laser.max_range)
        return ranges.astype(np.float32)

    def _add_robot_hits(self, ranges: np.ndarray, frames: np.ndarray, directions: np.ndarray) -> None:
        """Lower ranges (in place) where beams hit other robots.

        A robot only subtends a few degrees, so only the beams inside its circumcircle's angular window
        are tested against it; this keeps the cost near O(N^2 + hits) instead of O(N^2 * beams).
        """
        viewer, target, beam = self._beam_candidates(frames)
        # np.take on flat indices is several times faster than 2-D fancy indexing and ufunc.at
        flat = viewer * ranges.shape[1] + beam
        t = ray_box_hits(np.take(frames[:, :2], viewer, axis=0), np.take(directions.reshape(-1, 2), flat, axis=0),
                         np.take(frames, target, axis=0), self.body_half_extents)
        np.minimum.at(ranges.reshape(-1), flat, t)

    def _beam_candidates(self, frames: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(viewer, target, beam) triples whose beam may hit the target's rectangle within max_range."""
        viewer, target = self._pairs(frames[:, :2], self.scenario.laser.max_range + self.body_radius)
        offset = frames[target, :2] - frames[viewer, :2]
        distance = np.hypot(offset[:, 0], offset[:, 1])
        bearing = relative_bearing(frames[viewer], offset)
        inside = distance <= self.body_radius
        half_width = np.arcsin(np.minimum(self.body_radius / np.maximum(distance, 1e-12), 1.0))
        beams, first = len(self.beam_angles), self.beam_angles[0]
        step = (self.beam_angles[-1] - first) / (beams - 1) if beams > 1 else 1.0
        centre = bearing[:, None] + self.window_shifts
        lo = np.ceil((centre - half_width[:, None] - first) / step - _WINDOW_MARGIN)
        hi = np.floor((centre + half_width[:, None] - first) / step + _WINDOW_MARGIN)
        lo = np.where(inside[:, None], 0, np.maximum(lo, 0)).astype(np.int64)
        # when inside, one window (the unshifted one) covers every beam and the others none
        whole = np.where(self.window_shifts == 0.0, beams - 1, -1)
        hi = np.where(inside[:, None], whole, np.minimum(hi, beams - 1)).astype(np.int64)
        window, beam = expand_windows(lo.ravel(), np.maximum(hi - lo + 1, 0).ravel())
        pair = window // len(self.window_shifts)
        return np.take(viewer, pair), np.take(target, pair), beam

    @staticmethod
    def _pairs(centres: np.ndarray, max_distance: float) -> tuple[np.ndarray, np.ndarray]:
        """Ordered (i, j), i != j, with centres closer than max_distance."""
        offset = centres[None, :, :] - centres[:, None, :]
        near = np.hypot(offset[..., 0], offset[..., 1]) < max_distance
        np.fill_diagonal(near, False)
        return np.nonzero(near)

    # -- line of sight ----------------------------------------------------------------------------

    def sight_blocked(self, starts, ends, ignore_a, ignore_b, frames, wall_tolerance=0.0) -> np.ndarray:
        """(M,) True where the segment start -> end crosses a wall or a robot other than ignore_a / ignore_b."""
        offset = ends - starts
        length = np.hypot(offset[:, 0], offset[:, 1])
        directions = offset / np.maximum(length, 1e-12)[:, None]
        wall_t = ray_hits(starts[:, None, :], directions[:, None, :], self.wall_segments).min(axis=-1, initial=np.inf)
        blocked = wall_t < length - wall_tolerance
        sight, robot = self._occluder_candidates(starts, directions, length, frames[:, :2], ignore_a, ignore_b)
        t = ray_box_hits(starts[sight], directions[sight], frames[robot], self.body_half_extents)
        blocked[sight[t < length[sight]]] = True
        return blocked

    def _occluder_candidates(self, starts, directions, length, centres, ignore_a, ignore_b):
        """(sight line, robot) pairs where the robot's circumcircle may touch the sight line.

        A capsule test (distance across the line, extent along it) is looser than the exact
        circle-segment test but needs no square roots; the slab test sorts out the extras.
        """
        rx = centres[None, :, 0] - starts[:, None, 0]
        ry = centres[None, :, 1] - starts[:, None, 1]
        dx, dy = directions[:, None, 0], directions[:, None, 1]
        radius = self.body_radius + 1e-9
        along = rx * dx + ry * dy
        near = np.abs(rx * dy - ry * dx) <= radius
        near &= (along >= -radius) & (along <= length[:, None] + radius)
        robots = np.arange(len(centres))
        near &= (robots != ignore_a[:, None]) & (robots != ignore_b[:, None])
        return np.nonzero(near)

    # -- beacon finder ----------------------------------------------------------------------------

    def beacon_readings(self, frames: np.ndarray) -> list[list[tuple[float, float, float]]]:
        finder = self.scenario.beacon_finder
        n, k = len(frames), len(self.beacon_positions)
        robot, beacon = np.divmod(np.arange(n * k), k)
        centres = frames[:, :2]
        offset = self.beacon_positions[beacon] - centres[robot]
        distance = np.hypot(offset[:, 0], offset[:, 1])
        bearing = relative_bearing(frames[robot], offset)
        seen = (distance < finder.detect_range) & (np.abs(bearing) <= math.radians(finder.fov_deg) / 2.0)
        robot, beacon, distance, bearing = robot[seen], beacon[seen], distance[seen], bearing[seen]
        blocked = self.sight_blocked(centres[robot], self.beacon_positions[beacon], robot, robot,
                                     frames, _WALL_TOLERANCE)
        ids = np.where(distance <= finder.id_range, self.beacon_ids[beacon], -1.0)
        keep = ~blocked
        return self._per_robot(n, robot[keep], ids[keep], distance[keep], bearing[keep])

    # -- colour blobs -----------------------------------------------------------------------------

    def blob_readings(self, frames: np.ndarray) -> list[list[tuple[float, float, float]]]:
        finder, body = self.scenario.blob_finder, self.scenario.robot
        fov = math.radians(finder.fov_deg)
        centres = frames[:, :2]
        viewer, target = self._pairs(centres, finder.max_range)
        offset = centres[target] - centres[viewer]
        distance = np.hypot(offset[:, 0], offset[:, 1])
        bearing = relative_bearing(frames[viewer], offset)
        seen = np.abs(bearing) <= fov / 2.0
        viewer, target, distance, bearing = viewer[seen], target[seen], distance[seen], bearing[seen]
        blocked = self.sight_blocked(centres[viewer], centres[target], viewer, target, frames)
        angular_width = 2.0 * np.arctan2(body.width / 2.0, distance)
        size = np.maximum(angular_width / fov * finder.image_width, 1.0)
        keep = ~blocked
        return self._per_robot(len(frames), viewer[keep], bearing[keep], distance[keep], size[keep])

    @staticmethod
    def _per_robot(n: int, owner: np.ndarray, *columns: np.ndarray) -> list[list[tuple[float, ...]]]:
        readings: list[list[tuple[float, ...]]] = [[] for _ in range(n)]
        for i, *values in zip(owner.tolist(), *(c.tolist() for c in columns)):
            readings[i].append(tuple(values))
        return readings
