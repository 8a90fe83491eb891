"""The way round the known map: shortest, always in sight, the same for equal maps, and as symmetric as the map."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from robot_agent.routes import Route, RouteMap, route_map
from world.protocol.scenario import Scenario

PAPER = Scenario()
W, H = PAPER.arena.width, PAPER.arena.height
TARGETS = [(b.x, b.y) for b in PAPER.beacons]


def paper_routes() -> RouteMap:
    return route_map(PAPER.arena.walls, W, H)


def free_spot(x: float, y: float) -> bool:
    """Outside the paper's block (1.5..10.5 x 1.7..6.3) by a robot's half width, inside the arena."""
    inside_block = 1.3 < x < 10.7 and 1.5 < y < 6.5
    # on the line of a wall's side, a mirror image is on it or a rounding error off it: a knife edge
    on_a_wall_line = min(abs(y - 6.3), abs(y - 1.7), abs(x - 1.5), abs(x - 10.5)) < 1e-6
    return 0.25 < x < W - 0.25 and 0.25 < y < H - 0.25 and not inside_block and not on_a_wall_line


spots = st.tuples(st.floats(0.0, W), st.floats(0.0, H)).filter(lambda p: free_spot(*p))


@settings(max_examples=300, deadline=None)
@given(spot=spots, target=st.sampled_from(TARGETS))
def test_the_way_is_as_long_mirrored_and_turned_half_round(spot, target):
    routes = paper_routes()
    length = routes.distance(spot, target)
    assert math.isfinite(length)
    for image in (lambda x, y: (x, H - y), lambda x, y: (W - x, H - y), lambda x, y: (W - x, y)):
        assert routes.distance(image(*spot), image(*target)) == pytest.approx(length, abs=1e-9)


@settings(max_examples=300, deadline=None)
@given(spot=spots, target=st.sampled_from(TARGETS))
def test_the_waypoint_is_in_sight_and_on_the_shortest_way(spot, target):
    routes = paper_routes()
    way = Route(routes).waypoint(spot, target)
    assert routes.clear(spot[0], spot[1], way[0], way[1])
    rest = 0.0 if way == target else routes.distance(way, target)
    assert math.dist(spot, way) + rest == pytest.approx(routes.distance(spot, target), abs=1e-9)


def test_a_change_of_circuit_goes_round_the_nearer_end_of_the_block():
    routes = paper_routes()
    source2, sink1 = TARGETS[2], TARGETS[1]
    # from the top corridor's west half to circuit 2's source (bottom left): round the west end
    assert Route(routes).waypoint((3.0, 7.15), source2)[0] < 2.0
    # ... and from its east half to circuit 2's sink: round the east end
    assert Route(routes).waypoint((9.0, 7.15), TARGETS[3])[0] > 10.0
    # the rule this replaced sent a robot at source 2 bound for sink 1 straight at the block's far corner
    way = Route(routes).waypoint((0.8, 0.9), sink1)
    assert routes.clear(0.8, 0.9, *way)
    assert routes.distance((0.8, 0.9), sink1) < 17.0


def test_a_straight_line_in_sight_is_taken_as_it_is():
    routes = paper_routes()
    assert Route(routes).waypoint((2.0, 7.0), TARGETS[1]) == TARGETS[1]
    assert routes.distance((2.0, 7.0), TARGETS[1]) == pytest.approx(math.dist((2.0, 7.0), TARGETS[1]))


def test_equal_maps_share_one_route_map():
    walls = tuple(tuple(float(v) for v in wall) for wall in PAPER.arena.walls)
    again = [[list(wall) for wall in walls] for _ in range(5)]
    assert all(route_map(w, W, H) is route_map(walls, W, H) for w in again)
    assert route_map(walls, W + 1, H) is not route_map(walls, W, H)


def test_a_target_that_cannot_be_reached_is_headed_for_directly():
    box = ((4.0, 4.0, 6.0, 4.0), (6.0, 4.0, 6.0, 6.0), (6.0, 6.0, 4.0, 6.0), (4.0, 6.0, 4.0, 4.0))
    routes = RouteMap(box, 20.0, 20.0)
    way = Route(routes).waypoint((1.0, 1.0), (5.0, 5.0))   # inside the closed box: no way in
    assert way == (5.0, 5.0) and routes.distance((1.0, 1.0), (5.0, 5.0)) == math.inf


def test_nodes_outside_the_arena_are_left_out():
    routes = RouteMap(((0.0, 4.0, 6.0, 4.0),), 12.0, 8.0)   # a wall from the west wall inward
    assert routes.nodes == ((6.7, 4.0),)
    assert Route(routes).waypoint((1.0, 2.0), (1.0, 6.0)) == (6.7, 4.0)


def test_many_walls_give_the_same_way_as_a_few_tested_one_by_one():
    from tools.bench.scaling import bench_scenario

    scenario = bench_scenario(500)
    vector = RouteMap(scenario.arena.walls, scenario.arena.width, scenario.arena.height)
    loop = RouteMap(scenario.arena.walls, scenario.arena.width, scenario.arena.height)
    assert vector._vector
    loop._vector = False
    rng = np.random.default_rng(3)
    detours = 0
    for p in scenario.start_poses[::7]:
        for b in scenario.beacons:
            spot = (p.x + rng.normal(0, 0.3), p.y + rng.normal(0, 0.3))
            assert vector.first_node(*spot, (b.x, b.y)) == loop.first_node(*spot, (b.x, b.y))
            assert vector.path(spot, (b.x, b.y)) == loop.path(spot, (b.x, b.y))
            detours += vector.first_node(*spot, (b.x, b.y))[0] >= 0
    assert detours > 0, "no wall was ever in the way: the comparison proves little"


def test_a_robot_follows_its_plan_cutting_corners_and_plans_again_when_the_plan_is_out_of_sight():
    routes = paper_routes()
    route = Route(routes)
    source2 = TARGETS[2]
    first = route.waypoint((9.0, 7.15), source2)      # top corridor, bound for circuit 2's source: the west end
    assert first[0] < 2.0 and route.corners[-1] == source2
    assert route.waypoint((5.0, 7.1), source2) == first   # on the way: the same corner
    # past the block's west end the next corner, or the target, comes in sight and is taken
    assert route.waypoint((0.7, 5.0), source2) == source2
    # a new target is a new plan
    sink2 = TARGETS[3]
    assert route.waypoint((5.0, 7.1), sink2)[0] > 10.0
    # pushed where the plan's corners are out of sight (the bottom corridor, east of its west end): plan again
    way = route.waypoint((3.0, 0.9), TARGETS[1])
    assert routes.clear(3.0, 0.9, *way)


def test_a_plan_is_what_the_shortest_way_says():
    routes = paper_routes()
    for spot in ((3.0, 7.15), (11.0, 4.0), (6.0, 0.85), (0.7, 3.0)):
        for target in TARGETS:
            corners = routes.path(spot, target)
            length = sum(math.dist(a, b) for a, b in zip([spot] + corners, corners))
            assert length == pytest.approx(routes.distance(spot, target), abs=1e-9)


# ---------------------------------------------------------------- the "circuit" route: by the target's lane
def paper_lanes():
    from robot_agent.routes import Lane, lane_radius

    routes = paper_routes()
    return {c: Lane(TARGETS[2 * c - 2], TARGETS[2 * c - 1], lane_radius(routes, TARGETS[2 * c - 2],
                                                                          TARGETS[2 * c - 1])) for c in (1, 2)}


def test_a_lane_reaches_from_its_line_to_the_nearest_inner_wall():
    lanes = paper_lanes()
    assert lanes[1].radius == pytest.approx(7.15 - 6.3) and lanes[2].radius == pytest.approx(1.7 - 0.85)
    assert lanes[1].near((6.0, 6.5)) and not lanes[1].near((6.0, 0.85)) and not lanes[1].near((0.7, 4.0))


def test_a_change_of_circuit_drives_the_corridor_of_the_circuit_it_goes_to():
    routes, lanes = paper_routes(), paper_lanes()
    route = Route(routes)
    # at sink 1 (east, top), bound for source 2 (west, bottom): down the east end first, then west along the bottom
    first = route.waypoint((11.3, 7.1), TARGETS[2], lanes[2])
    assert first[0] > 10.0
    assert route.waypoint((11.4, 1.5), TARGETS[2], lanes[2])[1] < 2.0   # on lane 2: straight for the source
    # the shortest way would have gone west along the top corridor
    assert Route(routes).waypoint((11.3, 7.1), TARGETS[2])[0] < 2.0
    # own legs are as before: on the lane already
    assert Route(routes).waypoint((1.0, 7.1), TARGETS[1], lanes[1]) == TARGETS[1]


@settings(max_examples=200, deadline=None)
@given(spot=spots, target=st.sampled_from(range(4)))
def test_the_circuit_route_mirrored_is_the_mirrored_route(spot, target):
    lanes = paper_lanes()
    lane_of = {0: 1, 1: 1, 2: 2, 3: 2}
    there = Route(paper_routes()).waypoint(spot, TARGETS[target], lanes[lane_of[target]])
    mirror = {0: 2, 1: 3, 2: 0, 3: 1}[target]   # y -> 8 - y swaps the circuits
    image = Route(paper_routes()).waypoint((spot[0], H - spot[1]), TARGETS[mirror], lanes[lane_of[mirror]])
    assert image == pytest.approx((there[0], H - there[1]), abs=1e-9)
