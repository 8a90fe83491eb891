"""Behaviour helpers: the laser's front clearance."""
from __future__ import annotations


def test_front_clearance_is_the_smallest_front_range_and_is_kept_only_for_read_only_scans():
    import numpy as np

    from robot_agent.behaviours import Laser

    laser = Laser(181, 180.0, 30.0)
    rng = np.random.default_rng(3)
    for dtype in (np.float32, np.float64):
        scan = rng.uniform(0.1, 8.0, 181).astype(dtype)
        assert laser.front_clearance(scan) == float(scan[laser.front].min())
        scan[laser.front[0]] = 0.05   # a writable scan may change: never answered from the cache
        assert laser.front_clearance(scan) == float(dtype(0.05))
        frozen = scan.copy()
        frozen.flags.writeable = False
        assert laser.front_clearance(frozen) == float(dtype(0.05))
        assert laser._last_scan is frozen
    sparse = Laser(181, 180.0, 30.0)
    sparse._front = sparse.front   # a fan that is not one run of beams
    scan = rng.uniform(0.1, 8.0, 181).astype(np.float32)
    assert sparse.front_clearance(scan) == laser.front_clearance(scan)
