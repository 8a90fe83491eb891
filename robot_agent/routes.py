"""The way round the known map: shortest paths over the visibility graph of the inner walls' ends.

Target-location approach heads for the target when no inner wall is in the way, else for the next corner of the
shortest way round. The graph's nodes are the ends of the inner walls, moved a little past each end along the
wall; an edge is a straight line that crosses no wall grown by a body width at each end. The cost to go from
every node to a target, and the next node on the way, are computed once per map and target (`RouteMap`, shared
by every agent of a process). Each robot plans its way when its target changes and follows it (`Route`): it
heads for the furthest node of the plan in sight, and plans again when none of them is.

The rule is geometric, so it has every symmetry the map has: mirrored or turned half round, the map gives the
mirrored or turned way. (The rule it replaced went round the first wall, in the map's list, that the straight
line crossed; in the paper's map that sent most changes of circuit along circuit 2's corridor.)
"""
from __future__ import annotations

import heapq
import math

import numpy as np

WAYPOINT_MARGIN = 0.7        # m past the end of an inner wall, to get round it
BODY_CLEARANCE = 0.4         # m: a wall counts as this much longer at each end, so grazing its end is blocked
_VECTOR_WALLS = 32           # from this many walls on, line-of-sight tests run as numpy passes
_KEPT = 64                   # route maps kept per process

Point = tuple[float, float]


class RouteMap:
    """The visibility graph of one map's inner walls; per target, each node's cost to go and next node."""

    def __init__(self, walls, width: float, height: float):
        grown, nodes = [], []
        for x1, y1, x2, y2 in walls:
            length = math.hypot(x2 - x1, y2 - y1) or 1.0
            ux, uy = (x2 - x1) / length, (y2 - y1) / length
            grown.append((x1 - ux * BODY_CLEARANCE, y1 - uy * BODY_CLEARANCE,
                          x2 + ux * BODY_CLEARANCE, y2 + uy * BODY_CLEARANCE))
            nodes += [(x1 - ux * WAYPOINT_MARGIN, y1 - uy * WAYPOINT_MARGIN),
                      (x2 + ux * WAYPOINT_MARGIN, y2 + uy * WAYPOINT_MARGIN)]
        # a node outside the arena (the end of a wall that meets the outer wall) can never be reached
        self.nodes: tuple[Point, ...] = tuple(dict.fromkeys(
            (float(x), float(y)) for x, y in nodes if 0 < x < width and 0 < y < height))
        self._walls = tuple((cx, cy, dx, dy, dx - cx, dy - cy) for cx, cy, dx, dy in grown)
        self._wall_arrays = np.array(self._walls, dtype=np.float64).reshape(-1, 6).T.copy()
        self._wall_columns = tuple(column[:, None] for column in self._wall_arrays)
        self._node_arrays = np.array(self.nodes, dtype=np.float64).reshape(-1, 2).T.copy()
        self._vector = len(self._walls) >= _VECTOR_WALLS
        self._edges: list[list[tuple[float, int]]] | None = None
        self._plans: dict[Point, tuple[np.ndarray, list[int]]] = {}   # target -> (cost to go, next node or -1)

    def clear(self, ax: float, ay: float, bx: float, by: float) -> bool:
        """True when the straight line a-b crosses no grown inner wall."""
        abx, aby = bx - ax, by - ay
        if self._vector:
            cx, cy, dx, dy, cdx, cdy = self._wall_arrays
            crossing = ((abx * (cy - ay) - aby * (cx - ax)) * (abx * (dy - ay) - aby * (dx - ax)) < 0) \
                & ((cdx * (ay - cy) - cdy * (ax - cx)) * (cdx * (by - cy) - cdy * (bx - cx)) < 0)
            return not crossing.any()
        for cx, cy, dx, dy, cdx, cdy in self._walls:
            if (abx * (cy - ay) - aby * (cx - ax)) * (abx * (dy - ay) - aby * (dx - ax)) < 0 \
                    and (cdx * (ay - cy) - cdy * (ax - cx)) * (cdx * (by - cy) - cdy * (bx - cx)) < 0:
                return False
        return True

    def clear_to(self, ax: float, ay: float, points: list[Point]) -> list[bool]:
        """clear(a, p) for each point p; with many walls in one numpy pass, as a call costs more than its work."""
        if not self._vector:
            return [self.clear(ax, ay, x, y) for x, y in points]
        return self._in_sight(ax, ay, np.array(points, dtype=np.float64).T).tolist()

    def _in_sight(self, ax: float, ay: float, points: np.ndarray | None = None) -> np.ndarray:
        """Which of the points (2 x n; default: the nodes) a sees: clear()'s test for every point and wall at
        once, the same float operations on the same numbers (walls down, points across)."""
        cx, cy, dx, dy, cdx, cdy = self._wall_columns
        nx, ny = self._node_arrays if points is None else points
        abx, aby = nx - ax, ny - ay
        cay, cax, day, dax = cy - ay, cx - ax, dy - ay, dx - ax
        crossing = (abx * cay - aby * cax) * (abx * day - aby * dax) < 0
        crossing &= (cdx * -cay - cdy * -cax) * (cdx * (ny - cy) - cdy * (nx - cx)) < 0
        return ~crossing.any(axis=0)

    def first_node(self, ax: float, ay: float, target: Point) -> tuple[int, float]:
        """The node in sight of a from which the way to the target is shortest, and that way's length:
        (-1, its length) when the target itself is in sight, (-1, inf) when there is no way."""
        tx, ty = target
        if self.clear(ax, ay, tx, ty):
            return -1, math.hypot(tx - ax, ty - ay)
        to_go = self.plan(target)[0]
        nx, ny = self._node_arrays
        total = np.hypot(nx - ax, ny - ay) + to_go
        # the cheapest node in sight: each node's cost is at least its own total, so test them cheapest first
        for index in np.argsort(total, kind="stable"):
            if not math.isfinite(total[index]):
                break
            x, y = self.nodes[index]
            if self.clear(ax, ay, x, y):
                return int(index), float(total[index])
        return -1, math.inf

    def path(self, pose, target: Point) -> list[Point]:
        """The corners of the shortest way from pose (x, y, ...) to the target, the target last."""
        node = self.first_node(pose[0], pose[1], target)[0]
        following = self.plan(target)[1]
        corners = []
        while node >= 0:
            corners.append(self.nodes[node])
            node = following[node]
        return corners + [target]

    def distance(self, pose, target: Point) -> float:
        """The length of the shortest way from pose to the target round the inner walls (inf if there is none)."""
        return self.first_node(pose[0], pose[1], target)[1]

    def plan(self, target: Point) -> tuple[np.ndarray, list[int]]:
        """Dijkstra from the target over the visibility graph: each node's cost to go and next node (-1: the
        target itself; inf and -1 where the target cannot be reached)."""
        found = self._plans.get(target)
        if found is not None:
            return found
        edges = self._graph()
        tx, ty = target
        cost, following = [math.inf] * len(self.nodes), [-1] * len(self.nodes)
        queue = [(math.hypot(x - tx, y - ty), i, -1) for i, (x, y) in enumerate(self.nodes) if self.clear(x, y, tx, ty)]
        heapq.heapify(queue)
        while queue:
            c, i, via = heapq.heappop(queue)
            if c >= cost[i]:
                continue
            cost[i], following[i] = c, via
            for length, j in edges[i]:
                if c + length < cost[j]:
                    heapq.heappush(queue, (c + length, j, i))
        found = self._plans[target] = (np.array(cost, dtype=np.float64), following)
        return found

    def _graph(self) -> list[list[tuple[float, int]]]:
        if self._edges is None:
            self._edges = [[] for _ in self.nodes]
            for i, (xi, yi) in enumerate(self.nodes):
                seen = self._in_sight(xi, yi)
                for j in np.flatnonzero(seen[i + 1:]) + i + 1:
                    xj, yj = self.nodes[j]
                    length = math.hypot(xj - xi, yj - yi)
                    self._edges[i].append((length, int(j)))
                    self._edges[int(j)].append((length, i))
        return self._edges


class Lane:
    """A circuit's lane: the straight line from its source to its sink, and how near it a robot is on it."""

    def __init__(self, a: Point, b: Point, radius: float):
        self.ends, self.radius = (a, b), radius

    def near(self, pose) -> bool:
        (ax, ay), (bx, by) = self.ends
        dx, dy = bx - ax, by - ay
        t = ((pose[0] - ax) * dx + (pose[1] - ay) * dy) / ((dx * dx + dy * dy) or 1.0)
        t = min(1.0, max(0.0, t))
        return math.hypot(pose[0] - ax - t * dx, pose[1] - ay - t * dy) <= self.radius


def lane_radius(routes: RouteMap, a: Point, b: Point) -> float:
    """How far from its lane a robot still counts as on it: the clearance from the lane's middle to the nearest
    inner wall (so anywhere in a corridor around the lane); without inner walls, everywhere."""
    mx, my = (a[0] + b[0]) / 2, (a[1] + b[1]) / 2
    clearance = math.inf
    for cx, cy, _, _, ex, ey in routes._walls:
        t = min(1.0, max(0.0, ((mx - cx) * ex + (my - cy) * ey) / ((ex * ex + ey * ey) or 1.0)))
        clearance = min(clearance, math.hypot(mx - cx - t * ex, my - cy - t * ey))
    return clearance


class Route:
    """One robot's way to its current target: planned when the target changes, then followed.

    With the target's lane given (the "circuit" route), a robot that is not on that lane when the target is set
    first heads for the lane's nearer end and from where it meets the lane goes along it: a change of circuit drives
    the corridor of the circuit it goes to, so what a robot senses on the way (the avoidances it is punished for)
    is that circuit's, as a robot serving it would. Without a lane it takes the shortest way round (the "shortest"
    route)."""

    def __init__(self, routes: RouteMap):
        self.routes = routes
        self.target: Point | None = None
        self.corners: list[Point] = []   # the plan's corners still ahead, the target last
        self._lane_target: Point | None = None
        self._entry: Point | None = None     # the lane end headed for until the robot is on the lane

    def snapshot(self) -> dict:
        """What decides the way on from here (the route map's plans are a cache, rebuilt from the map)."""
        return {"target": self.target, "corners": list(self.corners), "lane_target": self._lane_target,
                "entry": self._entry}

    def restore(self, snapshot: dict) -> None:
        self.target, self.corners = snapshot["target"], list(snapshot["corners"])
        self._lane_target, self._entry = snapshot["lane_target"], snapshot["entry"]

    def waypoint(self, pose, target: Point, lane: Lane | None = None) -> Point:
        """Where target-location approach heads (see the class docstring)."""
        if lane is not None:
            if target != self._lane_target:
                self._lane_target = target
                self._entry = None if lane.near(pose) else \
                    min(lane.ends, key=lambda end: (self.routes.distance(pose, end), lane.ends.index(end)))
            elif self._entry is not None and lane.near(pose):
                self._entry = None
            if self._entry is not None:
                return self._follow(pose, self._entry)
        return self._follow(pose, target)

    def _follow(self, pose, target: Point) -> Point:
        """The target when it is in sight, else the furthest corner of the plan in sight (a new plan when the
        target changed or no corner is in sight)."""
        routes = self.routes
        if target != self.target:
            self.target, self.corners = target, routes.path(pose, target)
        corners = self.corners   # the target last
        # the target, the corner headed for and the one after it: all a tick needs, in one question
        seen = routes.clear_to(pose[0], pose[1], [target] + corners[:2])
        if seen[0]:
            return target
        if len(corners) > 2 and seen[2]:   # the next corner is in sight already: cut this one
            del corners[0]
        elif not seen[1]:
            corners[:] = routes.path(pose, target)
        return corners[0]


_MAPS: dict[tuple, RouteMap] = {}


def route_map(walls, width: float, height: float) -> RouteMap:
    """The RouteMap of a map, shared by every agent of one process that knows the same map."""
    key = (tuple(tuple(float(v) for v in wall) for wall in walls), float(width), float(height))
    found = _MAPS.get(key)
    if found is None:
        if len(_MAPS) >= _KEPT:
            _MAPS.clear()
        found = _MAPS[key] = RouteMap(*key)
    return found
