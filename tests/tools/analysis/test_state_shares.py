"""shares_by_window: the time in one state, window by window, counted by hand."""
from __future__ import annotations

import pytest

from tools.analysis.states import shares_by_window
from world import protocol as wire


def arrival(t: float, robot: str, circuit: int) -> wire.ArrivalEvent:
    return wire.ArrivalEvent(int(t * 1e9), robot, circuit, circuit, False, 1.0)


def test_each_window_counts_its_own_time_in_the_state():
    events = [wire.ValuesEvent(0, (17.0, 14.0)), wire.JoinEvent(0, "a", (1.0, 1.0, 0.0)),
              wire.JoinEvent(0, "b", (1.0, 1.0, 0.0)),
              arrival(5.0, "a", 1), arrival(10.0, "b", 2),    # 1:1 from 10 s
              arrival(25.0, "b", 1),                          # 2:0 from 25 s
              arrival(35.0, "a", 2), arrival(40.0, "a", 1)]   # 1:1 from 35 s, 2:0 again from 40 s
    # windows of 20 s: [0, 20) has targets for both only from 10 s, all of it 1:1; [20, 40): 1:1 for 5 s and
    # 35-40 s, 2:0 25-35 s; [40, 60): the events end at 40 s, so no time is counted
    assert shares_by_window(events, "1:1", 20.0, 3) == [pytest.approx(100.0), pytest.approx(50.0), None]
    assert shares_by_window(events, "2:0", 20.0, 2) == [pytest.approx(0.0), pytest.approx(50.0)]
