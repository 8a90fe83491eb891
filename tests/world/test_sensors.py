"""Sensor geometry: the vectorised laser against pymunk's segment queries, and hand-checked beacon and blob cases."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pymunk
import pytest

from world.protocol.scenario import SINK, SOURCE, Arena, Beacon, Scenario
from world.sensors import SensorFrame, SensorModel

# An open arena with a beacon at mid-height of each end wall, so the geometry below is easy to work out.
NO_NOISE = Scenario(arena=Arena(), laser=replace(Scenario().laser, noise_std=0.0),
                    beacons=(Beacon(0, 1, SOURCE, 0.0, 6.0), Beacon(1, 1, SINK, 12.0, 6.0),
                             Beacon(2, 2, SOURCE, 0.0, 2.0), Beacon(3, 2, SINK, 12.0, 2.0)))
RNG = np.random.default_rng(0)
CENTRE, RIGHT, LEFT = 90, 0, 180   # beam indices of the default 181-beam laser


def scenario_with(**changes) -> Scenario:
    return replace(NO_NOISE, **changes)


def sense(poses, scenario: Scenario = NO_NOISE) -> SensorFrame:
    return SensorModel(scenario).sense(np.array(poses, dtype=float), np.random.default_rng(0))


# -- reference laser from pymunk -------------------------------------------------------------------

def pymunk_ranges(scenario: Scenario, poses: np.ndarray) -> np.ndarray:
    space = pymunk.Space()
    a = scenario.arena
    walls = [(0, 0, a.width, 0), (a.width, 0, a.width, a.height), (a.width, a.height, 0, a.height),
             (0, a.height, 0, 0), *a.walls]
    for x1, y1, x2, y2 in walls:
        space.add(pymunk.Segment(space.static_body, (x1, y1), (x2, y2), 0.0))
    for i, (x, y, theta) in enumerate(poses):
        body = pymunk.Body(body_type=pymunk.Body.STATIC)
        body.position, body.angle = (x, y), theta
        box = pymunk.Poly.create_box(body, (scenario.robot.length, scenario.robot.width), radius=0.0)
        box.filter = pymunk.ShapeFilter(group=i + 1)
        space.add(body, box)
    laser = scenario.laser
    angles = np.linspace(-math.radians(laser.fov_deg) / 2, math.radians(laser.fov_deg) / 2, laser.beams)
    ranges = np.full((len(poses), laser.beams), laser.max_range)
    for i, (x, y, theta) in enumerate(poses):
        own = pymunk.ShapeFilter(group=i + 1)
        for b, angle in enumerate(angles):
            end = (x + laser.max_range * math.cos(theta + angle), y + laser.max_range * math.sin(theta + angle))
            hit = space.segment_query_first((x, y), end, 0.0, own)
            if hit is not None:
                ranges[i, b] = hit.alpha * laser.max_range
    return ranges


def random_poses(scenario: Scenario, n: int, rng: np.random.Generator, gap: float = 0.01) -> np.ndarray:
    """n poses whose bodies overlap neither each other, the arena edge nor an inner wall."""
    radius = math.hypot(scenario.robot.length, scenario.robot.width) / 2
    a = scenario.arena
    poses: list[tuple[float, float, float]] = []
    while len(poses) < n:
        x, y = rng.uniform(radius, a.width - radius), rng.uniform(radius, a.height - radius)
        if any(math.hypot(x - px, y - py) < 2 * radius + gap for px, py, _ in poses):
            continue
        if any(point_segment_distance(x, y, w) < radius + gap for w in a.walls):
            continue
        poses.append((x, y, rng.uniform(-math.pi, math.pi)))
    return np.array(poses)


def point_segment_distance(x, y, segment) -> float:
    x1, y1, x2, y2 = segment
    ex, ey = x2 - x1, y2 - y1
    s = min(max(((x - x1) * ex + (y - y1) * ey) / (ex * ex + ey * ey), 0.0), 1.0)
    return math.hypot(x - x1 - s * ex, y - y1 - s * ey)


def assert_matches_pymunk(scenario: Scenario, poses: np.ndarray) -> None:
    ranges = SensorModel(scenario).sense(poses, RNG).laser_ranges
    reference = pymunk_ranges(scenario, poses)
    np.testing.assert_allclose(ranges, reference, atol=1e-4, rtol=0)
    walls_only = np.concatenate([SensorModel(scenario).sense(pose[None], RNG).laser_ranges for pose in poses])
    assert (reference < walls_only - 1e-3).any(), "no beam hit a robot: the comparison proves nothing"


INNER = scenario_with(arena=Arena(walls=((6.0, 1.0, 6.0, 3.5), (2.0, 6.5, 4.5, 7.0))))


@pytest.mark.parametrize("scenario", [NO_NOISE, INNER], ids=["open", "inner-walls"])
@pytest.mark.parametrize("seed", range(6))
def test_laser_matches_pymunk_segment_queries(scenario, seed):
    rng = np.random.default_rng(seed)
    assert_matches_pymunk(scenario, random_poses(scenario, int(rng.integers(2, 13)), rng))


def test_laser_matches_pymunk_in_a_crowd():
    rng = np.random.default_rng(42)
    assert_matches_pymunk(NO_NOISE, random_poses(NO_NOISE, 60, rng, gap=0.002))


@pytest.mark.parametrize("seed", range(3))
def test_laser_matches_pymunk_with_an_all_round_field(seed):
    # a 360 deg scan makes robots straddle the +-pi seam of the beam fan
    scenario = scenario_with(laser=replace(NO_NOISE.laser, beams=361, fov_deg=360.0, max_range=5.0))
    rng = np.random.default_rng(100 + seed)
    assert_matches_pymunk(scenario, random_poses(scenario, 10, rng))


# -- laser, known geometry -------------------------------------------------------------------------

@pytest.mark.filterwarnings("error")   # axis-aligned beams are parallel to two walls
def test_centre_robot_sees_the_walls():
    ranges = sense([(6.0, 4.0, 0.0)]).laser_ranges
    assert ranges.shape == (1, 181) and ranges.dtype == np.float32
    assert ranges[0, CENTRE] == pytest.approx(6.0, abs=1e-6)
    assert ranges[0, RIGHT] == pytest.approx(4.0, abs=1e-6)
    assert ranges[0, LEFT] == pytest.approx(4.0, abs=1e-6)


def test_every_beam_of_a_lone_robot_ends_on_the_arena_box():
    # own body never seen: each beam reaches the analytic distance to the arena edge
    x, y, theta = 5.0, 3.0, 0.7
    ranges = sense([(x, y, theta)]).laser_ranges[0]
    angles = theta + np.radians(np.linspace(-90, 90, 181))
    c, s = np.cos(angles), np.sin(angles)
    with np.errstate(divide="ignore"):
        tx = np.where(c > 0, (12.0 - x) / c, np.where(c < 0, -x / c, np.inf))
        ty = np.where(s > 0, (8.0 - y) / s, np.where(s < 0, -y / s, np.inf))
    np.testing.assert_allclose(ranges, np.minimum(np.minimum(tx, ty), 8.0), atol=1e-5)


def test_robot_in_front_end_on_shortens_the_centre_beam():
    ranges = sense([(6.0, 4.0, 0.0), (8.0, 4.0, 0.0)]).laser_ranges
    assert ranges[0, CENTRE] == pytest.approx(2.0 - NO_NOISE.robot.length / 2, abs=1e-6)
    assert ranges[1, CENTRE] == pytest.approx(4.0, abs=1e-6)   # the one ahead sees the wall, not its follower
    assert ranges[0, RIGHT] == pytest.approx(4.0, abs=1e-6)


def test_robot_in_front_broadside_shortens_the_centre_beam():
    ranges = sense([(6.0, 4.0, 0.0), (8.0, 4.0, math.pi / 2)]).laser_ranges
    assert ranges[0, CENTRE] == pytest.approx(2.0 - NO_NOISE.robot.width / 2, abs=1e-6)


def test_robot_behind_is_not_seen_by_the_forward_fan():
    alone = sense([(6.0, 4.0, 0.0)]).laser_ranges[0]
    followed = sense([(6.0, 4.0, 0.0), (5.0, 4.0, 0.0)]).laser_ranges[0]
    np.testing.assert_array_equal(alone, followed)


def test_beams_are_clipped_to_max_range():
    scenario = scenario_with(laser=replace(NO_NOISE.laser, max_range=3.0))
    ranges = sense([(6.0, 4.0, 0.0), (7.0, 4.0, math.pi / 2)], scenario).laser_ranges
    assert ranges.max() <= 3.0
    assert ranges[1, CENTRE] == pytest.approx(3.0) and ranges[1, RIGHT] == pytest.approx(3.0)
    assert ranges[0, RIGHT] == pytest.approx(3.0)


def test_noisy_ranges_stay_within_zero_and_max_range():
    scenario = scenario_with(laser=replace(NO_NOISE.laser, noise_std=0.5, max_range=3.0))
    poses = [(0.3, 0.3, math.pi), (6.0, 4.0, 0.0), (6.3, 4.0, 0.0)]
    ranges = SensorModel(scenario).sense(np.array(poses), np.random.default_rng(1)).laser_ranges
    assert ranges.min() >= 0.0 and ranges.max() <= 3.0
    assert ranges.min() == 0.0 and ranges.max() == 3.0   # the clipping really happened


def test_robot_segments_are_the_rectangle_edges():
    edges = SensorModel(NO_NOISE).robot_segments(np.array([(1.0, 2.0, math.pi / 2)]))
    assert edges.shape == (1, 4, 4)
    starts = {(round(x, 9), round(y, 9)) for x, y in edges[0, :, :2]}
    assert starts == {(1.19, 2.22), (0.81, 2.22), (0.81, 1.78), (1.19, 1.78)}
    np.testing.assert_allclose(edges[0, :, 2:], np.roll(edges[0, :, :2], -1, axis=0))


def test_empty_and_single_robot_worlds():
    empty = sense(np.zeros((0, 3)))
    assert empty.laser_ranges.shape == (0, 181) and empty.beacons == [] and empty.blobs == []
    lone = sense([(6.0, 4.0, 0.0)])
    assert lone.blobs == [[]]


# -- beacon finder ---------------------------------------------------------------------------------
# default beacons: 0 at (0, 6), 1 at (12, 6), 2 at (0, 2), 3 at (12, 2)

def test_beacon_in_range_and_sight_is_reported_with_its_bearing():
    beacons = sense([(11.0, 5.0, 0.0)]).beacons[0]
    assert len(beacons) == 2
    (id1, r1, b1), (id3, r3, b3) = beacons
    assert (id1, r1, b1) == pytest.approx((1.0, math.sqrt(2), math.pi / 4))
    assert (id3, r3, b3) == pytest.approx((-1.0, math.sqrt(10), math.atan2(-3.0, 1.0)))


def test_beacon_bearing_is_relative_to_heading():
    (beacon_id, _, bearing), = sense([(11.0, 5.8, math.pi / 2)]).beacons[0]
    assert beacon_id == 1.0
    assert bearing == pytest.approx(-math.atan2(1.0, 0.2))


def test_beacon_beyond_id_range_has_no_id():
    beacons = sense([(9.0, 6.0, 0.0)]).beacons[0]
    assert beacons == [pytest.approx((-1.0, 3.0, 0.0))]


def test_beacon_beyond_detect_range_is_not_reported():
    assert sense([(7.9, 6.0, 0.0)]).beacons == [[]]


def test_beacon_behind_is_not_reported():
    assert sense([(10.0, 6.0, math.pi)]).beacons == [[]]


def test_robot_between_blocks_the_beacon():
    frame = sense([(9.0, 6.0, 0.0), (10.5, 6.0, math.pi / 2)])
    assert frame.beacons[0] == []
    assert frame.beacons[1] == [pytest.approx((1.0, 1.5, -math.pi / 2))]


def test_inner_wall_blocks_the_beacon():
    scenario = scenario_with(arena=Arena(walls=((10.0, 5.0, 10.0, 7.0),)))
    assert sense([(9.0, 6.0, 0.0)], scenario).beacons == [[]]


# -- blob finder -----------------------------------------------------------------------------------

def blob_size(distance: float, scenario: Scenario = NO_NOISE) -> float:
    finder = scenario.blob_finder
    return 2 * math.atan(scenario.robot.width / 2 / distance) / math.radians(finder.fov_deg) * finder.image_width


def test_robot_ahead_within_thirty_degrees_is_seen():
    blobs = sense([(4.0, 4.0, 0.0), (7.0, 4.5, 2.0)]).blobs
    distance = math.hypot(3.0, 0.5)
    assert blobs[0] == [pytest.approx((math.atan2(0.5, 3.0), distance, blob_size(distance)))]
    assert blobs[1] == []   # robot 1 faces away from robot 0


def test_robot_at_forty_five_degrees_is_not_seen():
    assert sense([(4.0, 4.0, 0.0), (6.0, 6.0, 0.0)]).blobs == [[], []]


def test_robot_hidden_behind_a_third_robot_is_not_seen():
    blobs = sense([(4.0, 4.0, 0.0), (7.0, 4.0, 0.0), (5.5, 4.0, math.pi / 2)]).blobs
    assert [round(r, 6) for _, r, _ in blobs[0]] == [1.5]


def test_robot_behind_an_inner_wall_is_not_seen():
    scenario = scenario_with(arena=Arena(walls=((5.5, 3.0, 5.5, 5.0),)))
    assert sense([(4.0, 4.0, 0.0), (7.0, 4.0, math.pi)], scenario).blobs == [[], []]
    assert len(sense([(4.0, 4.0, 0.0), (7.0, 4.0, math.pi)]).blobs[1]) == 1


def test_blob_size_grows_as_range_shrinks():
    sizes = [sense([(2.0, 4.0, 0.0), (2.0 + d, 4.0, 0.0)]).blobs[0][0][2] for d in (6.0, 3.0, 1.5, 0.8)]
    assert sizes == sorted(sizes) and len(set(sizes)) == 4
    assert sizes[1] == pytest.approx(blob_size(3.0))


def test_blob_size_is_at_least_one_pixel():
    scenario = scenario_with(blob_finder=replace(NO_NOISE.blob_finder, image_width=10))
    (_, _, size), = sense([(2.0, 4.0, 0.0), (9.5, 4.0, 0.0)], scenario).blobs[0]
    assert size == 1.0


def test_blob_beyond_max_range_is_not_seen():
    scenario = scenario_with(blob_finder=replace(NO_NOISE.blob_finder, max_range=3.0))
    assert sense([(2.0, 4.0, 0.0), (5.5, 4.0, 0.0)], scenario).blobs[0] == []


# -- noise and determinism -------------------------------------------------------------------------

def test_same_seed_gives_identical_readings():
    model = SensorModel(Scenario())
    poses = random_poses(Scenario(), 8, np.random.default_rng(3))
    first = model.sense(poses, np.random.default_rng(7))
    second = model.sense(poses, np.random.default_rng(7))
    other = model.sense(poses, np.random.default_rng(8))
    np.testing.assert_array_equal(first.laser_ranges, second.laser_ranges)
    assert first.beacons == second.beacons and first.blobs == second.blobs
    assert not np.array_equal(first.laser_ranges, other.laser_ranges)


def test_noise_has_the_configured_spread():
    poses = np.array([(6.0, 4.0, 0.0)])
    clean = SensorModel(NO_NOISE).sense(poses, RNG).laser_ranges
    noisy = SensorModel(replace(NO_NOISE, laser=Scenario().laser)).sense(poses, np.random.default_rng(5)).laser_ranges
    residual = (noisy - clean)[clean < 7.9]
    assert 0.007 < residual.std() < 0.013


def test_the_noise_kernel_is_the_numpy_expressions_to_the_bit():
    """noisy_ranges replaced `noise *= std; ranges += noise; maximum; minimum into float32`: same bits, clipping
    at both ends included."""
    from world import sensor_kernels

    rng = np.random.default_rng(5)
    ranges = rng.uniform(-0.5, 9.0, (7, 181))
    noise = rng.standard_normal((7, 181))
    got = np.empty(ranges.shape, dtype=np.float32)
    sensor_kernels.noisy_ranges(ranges, noise, 0.3, 8.0, got)
    want = ranges + noise * 0.3
    np.maximum(want, 0.0, out=want)
    want = np.minimum(want, 8.0, out=np.empty(ranges.shape, dtype=np.float32))
    assert got.tobytes() == want.tobytes()
    assert got.min() == 0.0 and got.max() == np.float32(8.0)   # both clips were exercised
