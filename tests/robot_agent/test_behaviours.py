"""Behaviour helpers: the waypoint routes around inner walls are computed once per map."""
from __future__ import annotations


def test_equal_maps_of_many_agents_share_one_route_computation(monkeypatch):
    from robot_agent import behaviours

    calls = []
    compute = behaviours._compute_routes
    monkeypatch.setattr(behaviours, "_compute_routes", lambda walls: calls.append(1) or compute(walls))
    monkeypatch.setattr(behaviours, "_ROUTES", {})
    monkeypatch.setattr(behaviours, "_ROUTES_BY_VALUE", {})
    maps = [tuple(tuple(float(v) for v in wall) for wall in ((1.5, 6.3, 10.5, 6.3), (10.5, 6.3, 10.5, 1.7)))
            for _ in range(100)]
    routes = [behaviours._routes(walls) for walls in maps for _ in range(3)]
    assert len(calls) == 1 and all(r is routes[0] for r in routes)
    assert behaviours._routes([list(wall) for wall in maps[0]]) == routes[0]   # unhashable: computed, not kept
    assert len(calls) == 2
