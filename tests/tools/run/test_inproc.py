"""The in-process run in steps: paused every few ticks, it publishes what the run in one go publishes."""
from __future__ import annotations

from tests.tools.run.checkpoint_runs import arguments
from tools.run.inproc import drain, inproc_steps, run_inproc

RUN = {"robots": 4, "controller": "vc", "seed": 3, "seconds": 30.0}   # 300 ticks


def test_a_run_in_steps_pauses_every_few_ticks_and_publishes_what_the_run_in_one_go_does():
    args, kw = arguments(RUN, None)
    whole: list[tuple[str, bytes]] = []
    run_inproc(*args, sink=lambda key, payload: whole.append((key, payload)), **kw)

    stepped: list[tuple[str, bytes]] = []
    published_at_pauses: list[int] = []
    steps = inproc_steps(*args, sink=lambda key, payload: stepped.append((key, payload)), ticks_a_step=50, **kw)
    while True:
        try:
            next(steps)
        except StopIteration as end:
            result = end.value
            break
        published_at_pauses.append(len(stepped))
    assert stepped == whole
    assert len(published_at_pauses) == 300 // 50   # at ticks 0, 50, ... 250; the run ends at 300
    assert published_at_pauses == sorted(set(published_at_pauses))   # each step published more
    assert result.loop.world.tick == 300


def test_drain_runs_a_generator_to_its_end_and_returns_what_it_returns():
    def steps():
        yield
        yield
        return "done"

    assert drain(steps()) == "done"
