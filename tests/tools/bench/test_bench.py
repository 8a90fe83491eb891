"""`vchain bench` once at a tiny size (real world, agent, floor and recorder processes over Zenoh), its arena for
many robots, and the arithmetic of its records. No speed is asserted: only that the records are well formed."""
from __future__ import annotations

import itertools
import json
import math

import pytest

from tests.processes import vchain
from tools.bench import scaling as bench
from tools.bench import zenoh_floor
from world.protocol.scenario import Scenario, load
from world.sensors import axis_rectangles
from world.sim import World
from world import protocol as wire

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.mark.integration
def test_a_tiny_benchmark_gives_one_well_formed_record_per_configuration(tmp_path):
    png = tmp_path / "scaling.png"
    result = vchain("bench", "--json", "--robots", "2", "--sim-seconds", "3", "--repeats", "2", "--png", str(png),
                    timeout=180.0)
    assert result.returncode == 0, result.stderr[-3000:]
    records = [json.loads(line) for line in result.stdout.splitlines()]
    by_config = {(r["measure"], r["transport"]): r for r in records}
    assert len(records) == len(by_config) == 4
    assert set(by_config) == {("lockstep", "inproc"), ("lockstep", "zenoh"), ("lockstep", "zenoh-floor"),
                              ("recorder", "zenoh-floor")}
    assert all(r["robots"] == 2 for r in records)
    for transport in ("inproc", "zenoh", "zenoh-floor"):
        r = by_config[("lockstep", transport)]
        assert r["ticks"] == 30 and r["scenario"] == "paper"
        assert r["wall_seconds"] > 0 and r["ticks_per_s"] > 0
        assert r["realtime_factor"] == pytest.approx(r["ticks_per_s"] * 0.1, rel=0.01)
    zenoh, floor = by_config[("lockstep", "zenoh")], by_config[("lockstep", "zenoh-floor")]
    assert zenoh["rejected"] == 0
    assert zenoh["floor_fraction"] == pytest.approx(zenoh["ticks_per_s"] / floor["ticks_per_s"], abs=0.002)
    assert "floor_fraction" not in by_config[("lockstep", "inproc")]
    for r in (zenoh, floor):
        assert len(r["runs_ticks_per_s"]) == 2 and min(r["runs_ticks_per_s"]) == r["ticks_per_s"]
        assert 10 < r["agent_peak_rss_mb"] < 1000
        assert 0 < sum(r["agent_rss_split_mb"].values()) <= r["agent_peak_rss_mb"] + 0.1
    assert floor["obs_bytes"] > 181 * 4     # a real observation: at least the float32 laser ranges
    recorder = by_config[("recorder", "zenoh-floor")]
    assert recorder["expected_messages"] == 2 * 2 * 30 + 1   # an observation and a command a robot a tick; the end
    assert recorder["messages"] == recorder["expected_messages"]
    assert recorder["lost"] == 0 and recorder["unexpected"] == 0
    assert recorder["messages_per_s"] > 0 and recorder["drain_seconds"] >= 0 and recorder["fraction_of_unrecorded"] > 0
    assert png.read_bytes().startswith(PNG_MAGIC)
    assert "bench: in-process, 2 robots" in result.stderr and "bench: bare Zenoh floor" in result.stderr
    assert "(2 of 2)" in result.stderr


@pytest.mark.parametrize("robots", [24, 48, 100, 500])
def test_the_bench_arena_places_every_robot_at_its_own_start_pose_clear_of_walls(robots):
    scenario = bench.bench_scenario(robots)
    poses = scenario.start_poses
    assert len(poses) >= robots and scenario.name.startswith("bench-")
    radius = math.hypot(scenario.robot.length, scenario.robot.width) / 2
    blocks, loose_walls = axis_rectangles(scenario.arena.walls)
    assert len(blocks) >= math.ceil(robots / 12) and not loose_walls   # one solid block per tile
    for p in poses:
        assert radius < p.x < scenario.arena.width - radius and radius < p.y < scenario.arena.height - radius
        assert not any(x1 <= p.x <= x2 and y1 <= p.y <= y2 for x1, y1, x2, y2 in blocks)
        assert all(_distance_to_segment(p.x, p.y, *wall) > radius for wall in scenario.arena.walls)
    assert min(math.dist((a.x, a.y), (b.x, b.y)) for a, b in itertools.combinations(poses[:robots], 2)) >= 0.7
    world = World(scenario, 0)
    joins = [world.add_robot(wire.robot_id_of(i)) for i in range(robots)]
    assert [j.pose for j in joins] == [(p.x, p.y, p.theta) for p in poses[:robots]]
    assert {b.x for b in scenario.beacons} == {0.0, scenario.arena.width}


def _distance_to_segment(x, y, x1, y1, x2, y2) -> float:
    dx, dy = x2 - x1, y2 - y1
    t = max(0.0, min(1.0, ((x - x1) * dx + (y - y1) * dy) / (dx * dx + dy * dy)))
    return math.hypot(x - x1 - t * dx, y - y1 - t * dy)


def test_up_to_twelve_robots_use_the_papers_world():
    assert bench.bench_scenario(12) == Scenario() and bench.bench_scenario(1) == Scenario()


def test_the_bench_arena_reaches_the_world_process_unchanged_as_toml(tmp_path):
    scenario = bench.bench_scenario(48)
    path = tmp_path / "bench.toml"
    path.write_text(bench.scenario_toml(scenario))
    assert load(path) == scenario


def test_larger_runs_simulate_the_same_robot_seconds_but_never_under_the_minimum():
    assert bench.sim_seconds_for(6, 300) == 300 and bench.sim_seconds_for(2, 300) == 300
    assert bench.sim_seconds_for(60, 300) == pytest.approx(30)
    assert bench.sim_seconds_for(500, 10) == bench.MIN_SIM_SECONDS


def test_floor_fractions_pair_each_zenoh_figure_with_the_floor_of_its_own_robot_count():
    records = [{"measure": "lockstep", "transport": t, "robots": n, "ticks_per_s": rate}
               for t, n, rate in [("inproc", 6, 3000.0), ("zenoh", 6, 600.0), ("zenoh-floor", 6, 1200.0),
                                  ("zenoh", 12, 300.0), ("zenoh-floor", 24, 400.0)]]
    bench.add_floor_fractions(records)
    assert [r.get("floor_fraction") for r in records] == [None, 0.5, None, None, None]


def test_the_median_run_is_the_middle_one_and_carries_every_run_and_the_spread():
    runs = [{"ticks_per_s": rate, "wall_seconds": 3000 / rate} for rate in (1500.0, 1200.0, 1350.0)]
    middle = bench.median_run(runs)
    assert middle["ticks_per_s"] == 1350.0 and middle["wall_seconds"] == 3000 / 1350.0
    assert middle["runs_ticks_per_s"] == [1500.0, 1200.0, 1350.0] and middle["spread"] == round(150 / 1350, 3)
    assert bench.median_run(runs[:2])["ticks_per_s"] == 1200.0   # even count: the lower middle
    assert bench.median_run(runs[:1])["spread"] == 0.0
    assert "runs_ticks_per_s" not in runs[0]   # the runs themselves are left alone


def test_the_recorder_record_counts_every_missing_message_as_lost():
    floor = {"robots": 1, "ticks": 10, "wall_seconds": 0.5, "started": 100.0, "finished": 100.5}
    expected = {"ns/robot/r0/obs": 10, "ns/robot/r0/cmd": 10, "ns/world/event/run": 1}
    recorded = {"ns/robot/r0/obs": 10, "ns/robot/r0/cmd": 8}
    record = bench.recorder_record(floor, expected, recorded, recorder_exit=101.25, free_floor={"ticks_per_s": 40.0})
    assert record["lost"] == 3 and record["unexpected"] == 0 and record["messages"] == 18
    assert record["messages_per_s"] == 36 and record["drain_seconds"] == 0.75
    assert record["ticks_per_s"] == 20.0 and record["fraction_of_unrecorded"] == 0.5


def test_the_memory_reader_reads_proc_status_and_gives_nothing_for_a_gone_process(tmp_path):
    status = bench.memory_status_kb(bench.Path("/proc/self/status"))
    assert set(status) == {"VmHWM", "VmRSS", "RssAnon", "RssFile", "RssShmem"}
    assert status["VmHWM"] >= status["VmRSS"] == status["RssAnon"] + status["RssFile"] + status["RssShmem"] > 1000
    assert bench.memory_status_kb(tmp_path / "no-such-status") == {}


def test_the_floor_agent_keeps_the_real_agents_lease():
    from robot_agent.node import AGENT_LEASE_MS

    assert zenoh_floor.AGENT_LEASE_MS == AGENT_LEASE_MS


@pytest.mark.parametrize("args, word", [(["--robots", "0"], "--robots"), (["--zenoh-robots", "6,x"], "--zenoh-robots"),
                                        (["--sim-seconds", "-1"], "--sim-seconds"), (["--repeats", "0"], "--repeats"),
                                        (["--png", "/no/such/dir/x.png"], "--png")])
def test_bad_bench_options_get_one_line_and_status_2(args, word, capsys):
    from tools.cli import main

    try:
        status = main(["bench", *args])
    except SystemExit as exc:   # argparse's own errors leave through Parser.exit
        status = exc.code
    out, err = capsys.readouterr()
    assert status == 2
    assert len(err.strip().splitlines()) == 1 and word in err and out == ""
