"""`vchain bench --checkpoints`: the same trial with and without checkpoints, which must write the same result."""
from __future__ import annotations

import json
import time

import pytest

from tests.processes import assert_one_line_error, vchain
from tools.experiments import checkpoint_bench as checkpoints


def test_a_pair_runs_in_turns_and_its_results_are_checked_to_be_the_same(monkeypatch):
    said: list[str] = []
    summary = checkpoints.measure(90.0, 2, seed=1, every_s=30.0, say=said.append)
    assert [line.split(":")[0] for line in said] == ["pair 1/2", "pair 2/2"]
    assert all("with checkpoints" in line and "without checkpoints" in line for line in said)
    assert summary["snapshots"] == 3 and len(summary["cost_pct_per_pair"]) == 2
    assert summary["wall_s_with"] > 0 and summary["wall_s_without"] > 0
    assert "a snapshot every 30 s: 3" in checkpoints.format_summary(summary)

    monkeypatch.setattr(checkpoints, "comparable_result", lambda trial_dir: trial_dir.name.encode())
    with pytest.raises(checkpoints.CheckpointBenchError):
        checkpoints.measure(30.0, 1, seed=1, every_s=10.0)


def test_trials_in_turns_swap_who_goes_first_and_each_is_timed_to_its_end():
    order: list[str] = []

    def steps(name: str, count: int, sleep_s: float = 0.0):
        for _ in range(count):
            order.append(name)
            time.sleep(sleep_s)
            yield
        order.append(f"{name} ends")
        return name

    times = checkpoints.run_in_turns({"a": steps("a", 3, sleep_s=0.05), "b": steps("b", 1)})
    assert order == ["a", "b", "b ends", "a", "a", "a ends"]
    assert set(times) == {"a", "b"} and all(wall >= 0 and cpu >= 0 for wall, cpu in times.values())
    # each trial is charged its own steps only: a's three sleeps, wall time that is not CPU time
    assert times["a"][0] >= 0.15 > times["b"][0] and times["a"][1] < 0.1


def test_the_command_prints_json_and_refuses_the_other_benches_options():
    result = vchain("bench", "--checkpoints", "--sim-seconds", "40", "--repeats", "1", "--json", check=True)
    assert json.loads(result.stdout)["measure"] == "checkpoint cost"
    assert_one_line_error(vchain("bench", "--checkpoints", "--engine"), "--engine is not for --checkpoints")


def test_an_instruction_count_is_read_from_callgrinds_log_and_the_fixed_cost_subtracted():
    log = "==61== Events    : Ir\n==61== Collected : 22693911250\n==61==\n==61== I   refs:      22,693,911,250\n"
    assert checkpoints.collected(log) == 22693911250
    assert checkpoints.estimated_cycles(checkpoints.events(log)) == 22693911250   # no cache simulation
    with pytest.raises(checkpoints.CheckpointBenchError):
        checkpoints.collected("==61== no count here\n")
    counts = {name: {"Ir": n} for name, n in {"warm-up": 9, "base": 1_000, "without": 101_000,
                                                 "with": 101_500}.items()}
    summary = checkpoints.instruction_summary(counts, 1800.0, 600.0)
    assert summary["trial_instructions"] == 100_000 and summary["cost_pct"] == 0.5 and summary["snapshots"] == 3
    assert "cost +0.500% of the trial's own 100,000" in checkpoints.format_instructions(summary)


def test_the_cache_simulation_weighs_misses_into_estimated_cycles():
    log = ("==7== Events    : Ir Dr Dw I1mr D1mr D1mw ILmr DLmr DLmw\n"
           "==7== Collected : 1000 300 100 10 20 5 1 2 1\n")
    ev = checkpoints.events(log)
    assert ev == {"Ir": 1000, "Dr": 300, "Dw": 100, "I1mr": 10, "D1mr": 20, "D1mw": 5, "ILmr": 1, "DLmr": 2,
                  "DLmw": 1}
    # 4 accesses went to memory, 31 were last-level hits, the other 1365 L1 hits
    assert checkpoints.estimated_cycles(ev) == 1365 + 5 * 31 + 35 * 4
    missing_more = dict(ev, DLmr=ev["DLmr"] + 100)   # the same instructions, 100 more data reads from memory
    counts = {"base": {k: 0 for k in ev}, "without": ev, "with": missing_more}
    summary = checkpoints.instruction_summary(counts, 1800.0, 600.0)
    assert summary["cost_pct"] == 0.0 and summary["cycles_cost_pct"] > 0.0


def test_instructions_is_only_for_checkpoints_and_takes_no_repeats():
    assert_one_line_error(vchain("bench", "--instructions"), "--instructions is for --checkpoints")
    assert_one_line_error(vchain("bench", "--checkpoints", "--instructions", "--repeats", "3"),
                          "--repeats is not for --instructions")
