"""The typed scenario: the paper's defaults, dict round trip, TOML loading and field-naming errors."""
from __future__ import annotations

import math
from dataclasses import replace

import pytest

from world.protocol.scenario import SINK, SOURCE, Scenario, ScenarioError, from_dict, load

PAPER = Scenario()


def paper_beacons() -> list[dict]:
    return [dict(id=b.id, circuit=b.circuit, role=b.role, x=b.x, y=b.y) for b in PAPER.beacons]


def error_of(table: dict) -> str:
    with pytest.raises(ScenarioError) as info:
        from_dict(table)
    return str(info.value)


def load_error(tmp_path, text: str) -> str:
    path = tmp_path / "scenario.toml"
    path.write_text(text)
    with pytest.raises(ScenarioError) as info:
        load(path)
    return str(info.value)


# ---------------------------------------------------------------- defaults
def test_default_arena_is_12_by_8_m():
    assert (PAPER.arena.width, PAPER.arena.height) == (12.0, 8.0)


def test_default_rewards_and_punishment_are_the_papers():
    assert PAPER.referee.circuit_values == (17.0, 14.0)
    assert PAPER.learning.punishment == 3.0


def test_default_learning_parameters_are_the_papers():
    learning = PAPER.learning
    assert (learning.alpha, learning.gamma, learning.epsilon, learning.q_init) == (0.1, 0.95, 0.1, 0.1)


def test_default_laser_is_181_beams_over_180_deg_to_8_m():
    assert (PAPER.laser.beams, PAPER.laser.fov_deg, PAPER.laser.max_range) == (181, 180.0, 8.0)


def test_default_robot_body_and_speeds():
    robot = PAPER.robot
    assert (robot.length, robot.width, robot.max_speed) == (0.44, 0.38, 0.5)
    assert robot.max_turn_rate == pytest.approx(math.pi / 2)


def test_default_world_has_two_circuits_each_with_source_and_sink_inside_the_arena():
    assert PAPER.circuits == 2
    for circuit in (1, 2):
        assert len(PAPER.targets(circuit, SOURCE)) == 1 and len(PAPER.targets(circuit, SINK)) == 1
    for b in PAPER.beacons:
        assert 0 <= b.x <= PAPER.arena.width and 0 <= b.y <= PAPER.arena.height
    assert len({b.id for b in PAPER.beacons}) == len(PAPER.beacons)


def test_default_has_start_poses_for_six_robots():
    assert len(PAPER.start_poses) >= 6


def test_beacon_lookup_by_id():
    assert PAPER.beacon(PAPER.beacons[2].id) == PAPER.beacons[2]
    assert PAPER.beacon(999) is None


def test_with_values_replaces_circuit_values_only():
    changed = PAPER.with_values((14.0, 17.0))
    assert changed.referee.circuit_values == (14.0, 17.0)
    assert changed.learning == PAPER.learning and PAPER.referee.circuit_values == (17.0, 14.0)


def test_load_without_path_is_the_papers():
    assert load() == PAPER


# ---------------------------------------------------------------- round trip
def test_to_dict_from_dict_round_trip_equals():
    assert from_dict(PAPER.to_dict()) == PAPER


def test_round_trip_of_a_modified_scenario_equals():
    scenario = from_dict({"name": "walls", "arena": {"walls": [[6.0, 3.0, 6.0, 5.0]]},
                          "referee": {"circuit_values": [10, 20]}})
    assert from_dict(scenario.to_dict()) == scenario
    assert scenario.arena.walls == ((6.0, 3.0, 6.0, 5.0),)


def test_from_empty_dict_is_the_papers():
    assert from_dict({}) == PAPER


# ---------------------------------------------------------------- TOML
def test_load_toml_overrides_some_fields_and_keeps_the_rest(tmp_path):
    path = tmp_path / "small.toml"
    path.write_text('name = "small"\n[arena]\nwidth = 14\n[learning]\nepsilon = 0.2\n'
                    '[referee]\ncircuit_values = [20.0, 5.0]\n')
    scenario = load(path)
    assert scenario.name == "small"
    assert scenario.arena.width == 14.0 and isinstance(scenario.arena.width, float)
    assert scenario.arena.height == 8.0
    assert scenario.learning.epsilon == 0.2 and scenario.learning.alpha == 0.1
    assert scenario.referee.circuit_values == (20.0, 5.0)
    assert scenario.laser == PAPER.laser and scenario.robot == PAPER.robot and scenario.beacons == PAPER.beacons


def test_load_toml_beacon_tables(tmp_path):
    path = tmp_path / "beacons.toml"
    path.write_text("".join(f'[[beacons]]\nid = {i}\ncircuit = 1\nrole = "{role}"\nx = {x}\ny = 4.0\n'
                            for i, (role, x) in enumerate([("source", 1.0), ("sink", 11.0)]))
                    + "[referee]\ncircuit_values = [17.0]\n")
    scenario = load(path)
    assert scenario.circuits == 1
    assert [(b.id, b.role, b.x) for b in scenario.beacons] == [(0, SOURCE, 1.0), (1, SINK, 11.0)]


# ---------------------------------------------------------------- errors
def test_unknown_top_level_field_is_named():
    assert "colour" in error_of({"colour": "red"})


def test_unknown_nested_field_is_named():
    message = error_of({"arena": {"depth": 3.0}})
    assert "arena" in message and "depth" in message


@pytest.mark.parametrize("table,field", [
    ({"arena": {"width": "wide"}}, "arena.width"),
    ({"laser": {"beams": 181.5}}, "laser.beams"),
    ({"laser": {"beams": True}}, "laser.beams"),
    ({"learning": {"alpha": True}}, "learning.alpha"),
    ({"name": 3}, "name"),
    ({"arena": 12}, "arena"),
    ({"referee": {"circuit_values": 17.0}}, "referee.circuit_values"),
    ({"referee": {"performance_weights": [10.0]}}, "referee.performance_weights"),
    ({"learning": {"gamma": math.nan}}, "learning.gamma"),
])
def test_wrong_type_names_the_field(table, field):
    assert field in error_of(table)


def test_duplicate_beacon_ids_are_refused():
    beacons = paper_beacons()
    beacons[3]["id"] = beacons[0]["id"]
    assert "beacons" in error_of({"beacons": beacons})


@pytest.mark.parametrize("x,y", [(-0.1, 4.0), (12.5, 4.0), (6.0, -1.0), (6.0, 8.01)])
def test_beacon_outside_the_arena_is_refused(x, y):
    beacons = paper_beacons()
    beacons[1].update(x=x, y=y)
    assert "beacons[1]" in error_of({"beacons": beacons})


def test_beacon_outside_a_smaller_arena_is_refused():
    assert "beacons" in error_of({"arena": {"width": 10.0}})


def test_circuit_without_sink_is_refused():
    beacons = [b for b in paper_beacons() if not (b["circuit"] == 2 and b["role"] == SINK)]
    message = error_of({"beacons": beacons})
    assert "beacons" in message and "circuit 2" in message


def test_bad_beacon_role_is_refused():
    beacons = paper_beacons()
    beacons[0]["role"] = "depot"
    assert "beacons[0].role" in error_of({"beacons": beacons})


def test_beacon_missing_a_coordinate_is_refused():
    beacons = paper_beacons()
    del beacons[0]["y"]
    assert "beacons[0]" in error_of({"beacons": beacons})


@pytest.mark.parametrize("values", [[17.0], [17.0, 14.0, 1.0], []])
def test_wrong_number_of_circuit_values_is_refused(values):
    assert "circuit_values" in error_of({"referee": {"circuit_values": values}})


def test_empty_beacon_list_is_a_scenario_error():
    with pytest.raises(ScenarioError, match="beacons"):
        from_dict({"beacons": []})


def test_epsilon_outside_unit_interval_is_refused():
    assert "learning.epsilon" in error_of({"learning": {"epsilon": 1.5}})


def test_non_positive_clock_period_is_refused():
    assert "clock.dt" in error_of({"clock": {"dt": 0.0}})


def test_empty_start_poses_are_refused():
    assert "start_poses" in error_of({"start_poses": []})


def test_bad_toml_is_a_scenario_error(tmp_path):
    assert "TOML" in load_error(tmp_path, "[arena\nwidth = = 3\n")


def test_toml_error_names_the_file_and_the_field(tmp_path):
    message = load_error(tmp_path, "[arena]\nwidth = \"wide\"\n")
    assert "scenario.toml" in message and "arena.width" in message


def test_missing_file_is_a_scenario_error(tmp_path):
    with pytest.raises(ScenarioError, match="no such"):
        load(tmp_path / "absent.toml")


def test_directory_instead_of_file_is_a_scenario_error(tmp_path):
    with pytest.raises(ScenarioError):
        load(tmp_path)


def test_the_shipped_paper_scenario_file_is_the_default():
    from pathlib import Path

    import world

    assert load(Path(world.__file__).parent / "scenarios" / "paper.toml") == Scenario()


# ---------------------------------------------------------------- the parametrised block layout
def test_the_block_layout_with_its_defaults_is_the_papers_world():
    laid_out = from_dict({"layout": {"kind": "block"}})
    assert (laid_out.arena, laid_out.beacons, laid_out.start_poses) == (PAPER.arena, PAPER.beacons,
                                                                        PAPER.start_poses)


def test_a_wider_corridor_moves_the_block_and_centres_the_beacons_in_it():
    s = from_dict({"layout": {"kind": "block", "corridor_width": 2.2, "end_width": 2.0}})
    xs = {v for wall in s.arena.walls for v in (wall[0], wall[2])}
    ys = {v for wall in s.arena.walls for v in (wall[1], wall[3])}
    assert xs == {2.0, 10.0} and ys == {2.2, 8.0 - 2.2}
    assert sorted(b.y for b in s.beacons) == [1.1, 1.1, 8.0 - 1.1, 8.0 - 1.1]
    assert [p.x for p in s.start_poses[:6]] == [1.0, 11.0] * 3   # in the ends, between the corridors


def test_a_laid_out_scenario_survives_its_own_round_trip_as_agents_receive_it():
    s = from_dict({"layout": {"kind": "block", "corridor_width": 1.9}})
    assert from_dict(s.to_dict()) == s


def test_walls_listed_beside_a_layout_that_makes_others_are_refused():
    table = {"layout": {"kind": "block", "corridor_width": 2.0},
             "arena": {"walls": [list(w) for w in PAPER.arena.walls]}}
    assert "arena.walls" in error_of(table)


@pytest.mark.parametrize("layout, field", [({"kind": "maze"}, "layout.kind"),
                                           ({"kind": "block", "corridor_width": 4.5}, "corridor_width"),
                                           ({"kind": "block", "end_width": 0.0}, "end_width")])
def test_a_bad_layout_names_its_field(layout, field):
    assert field in error_of({"layout": layout})


def test_beacons_at_the_ends_sit_beside_each_other_and_each_circuit_keeps_its_corridor_as_its_lane():
    s = from_dict({"layout": {"kind": "block", "beacons": "ends", "beacon_spacing": 1.5},
                   "navigation": {"route": "circuit"}})
    assert [(b.circuit, b.role, b.x, b.y) for b in s.beacons] == [
        (1, "source", 0.0, 4.75), (1, "sink", 12.0, 4.75), (2, "source", 0.0, 3.25), (2, "sink", 12.0, 3.25)]
    assert s.lane(1) == ((1.5, 8.0 - 0.85), (10.5, 8.0 - 0.85)) and s.lane(2) == ((1.5, 0.85), (10.5, 0.85))
    assert from_dict(s.to_dict()) == s


def test_in_the_corners_a_circuits_lane_is_the_line_from_its_source_to_its_sink():
    for s in (PAPER, from_dict({"layout": {"kind": "block", "corridor_width": 1.9}})):
        for circuit in (1, 2):
            source, sink = s.targets(circuit, "source")[0], s.targets(circuit, "sink")[0]
            assert s.lane(circuit) == ((source.x, source.y), (sink.x, sink.y))


@pytest.mark.parametrize("table, field", [
    ({"layout": {"kind": "block", "beacons": "middle"}}, "layout.beacons"),
    ({"layout": {"kind": "block", "beacons": "ends", "beacon_spacing": 5.0}, "navigation": {"route": "circuit"}},
     "layout.beacon_spacing"),
    ({"layout": {"kind": "block", "beacons": "ends"}}, "navigation.route")])
def test_beacons_at_the_ends_refuse_a_spacing_beyond_the_block_or_the_shortest_route(table, field):
    assert field in error_of(table)


def test_a_packaged_scenario_loads_by_its_name_and_a_missing_one_lists_them(tmp_path, monkeypatch):
    from world.protocol.scenario import packaged_names, scenario_path

    assert "paper" in packaged_names() and load("paper") == PAPER
    assert scenario_path("paper").name == "paper.toml"
    monkeypatch.chdir(tmp_path)
    (tmp_path / "paper").write_text('name = "local"\n')   # a file of that name here comes first
    assert scenario_path("paper") == tmp_path.joinpath("paper").relative_to(tmp_path)
    with pytest.raises(ScenarioError, match="packaged: .*paper"):
        load("no-such-world")


def test_the_sweeps_chosen_world_loads_by_its_dotted_name():
    """block-1.85: a name with a dot is still a name (its "suffix" .85 is not a file type); the corridors and the
    avoidance distance are the sweep's, everything else the paper's."""
    world = load("block-1.85")
    assert (world.layout.kind, world.layout.corridor_width, world.layout.end_width) == ("block", 1.85, 1.5)
    assert world.avoidance.laser_proximity == 1.2
    assert world.learning == PAPER.learning and world.referee == PAPER.referee and world.beacons != PAPER.beacons


# ---------------------------------------------------------------- robot kinds
def kinds(*tables: dict, robot: dict | None = None) -> dict:
    return {"robot_kinds": list(tables), **({"robot": robot} if robot else {})}


def test_a_kind_gives_its_robots_its_body_and_the_others_keep_the_default():
    scenario = from_dict(kinds({"name": "slow", "ids": ["r3", "r4"], "max_speed": 0.2, "length": 0.6}))
    assert scenario.body("r3").max_speed == 0.2 and scenario.body("r4").length == 0.6
    assert scenario.body("r0") == PAPER.robot and scenario.kind_of("r0") is None
    assert scenario.kind_of("r4").name == "slow"


def test_a_kinds_missing_fields_come_from_the_robot_table_not_the_papers():
    scenario = from_dict(kinds({"name": "slow", "ids": ["r1"], "max_speed": 0.2}, robot={"width": 0.5}))
    assert (scenario.body("r1").width, scenario.body("r1").max_speed) == (0.5, 0.2)


def test_the_packaged_heterogeneous_scenario_is_the_paper_with_three_fast_and_three_slow_robots():
    scenario = load("heterogeneous")
    assert [(k.name, k.ids) for k in scenario.robot_kinds] == [("fast", ("r0", "r1", "r2")),
                                                                ("slow", ("r3", "r4", "r5"))]
    assert scenario.body("r0").max_speed == 2 * scenario.body("r3").max_speed
    assert replace(scenario, robot_kinds=(), name="paper") == PAPER


def test_robots_are_not_told_the_kinds():
    scenario = load("heterogeneous")
    assert "robot_kinds" not in scenario.to_dict()
    assert from_dict(scenario.to_dict()).robot_kinds == () and from_dict(scenario.to_dict()).body("r3") == PAPER.robot


@pytest.mark.parametrize("table, message", [
    (kinds({"ids": ["r0"]}), "robot_kinds[0]: RobotKind.__init__() missing 1 required positional argument: 'name'"),
    (kinds({"name": "x", "ids": ["r0"], "speed": 1.0}), "robot_kinds[0]: unknown field 'speed'"),
    (kinds({"name": "x", "ids": ["r0"], "max_speed": "fast"}), "robot_kinds[0].max_speed: expected a number"),
    (kinds({"name": "x", "ids": ["r0"], "max_speed": 0.0}), "robot_kinds[0].max_speed: must be positive"),
    (kinds({"name": "x", "ids": ["r0"], "width": -0.1}), "robot_kinds[0].width: must be positive"),
    (kinds({"name": "x", "ids": ["robot7"]}), "robot_kinds[0].ids: 'robot7' is not a robot id"),
    (kinds({"name": "x", "ids": []}), "robot_kinds[0].ids: name at least one robot"),
    (kinds({"name": "x", "ids": ["r0"]}, {"name": "x", "ids": ["r1"]}), "robot_kinds[1].name: must be a unique"),
    (kinds({"name": "a", "ids": ["r0", "r1"]}, {"name": "b", "ids": ["r1"]}),
     "robot_kinds[1].ids: r1 is already of kind 'a'"),
    ({"robot_kinds": {"name": "x"}}, "robot_kinds: expected a list"),
])
def test_a_bad_kind_is_named(table, message):
    assert message in error_of(table)


def test_a_kind_naming_a_robot_the_run_does_not_have_is_an_error():
    scenario = load("heterogeneous")
    scenario.check_robots(["r0", "r1", "r2", "r3", "r4", "r5", "r6"])
    message = r"robot_kinds\[1\].ids: r5 is not one of the run.s 5 robots \(r0, r1, r2, ...\)"
    with pytest.raises(ScenarioError, match=message):
        scenario.check_robots(["r0", "r1", "r2", "r3", "r4"])


def test_a_bad_kind_in_a_file_names_the_file_and_the_field(tmp_path):
    message = load_error(tmp_path, '[[robot_kinds]]\nname = "slow"\nids = ["r1"]\nmax_turn_rate = -1\n')
    assert "scenario.toml: robot_kinds[0].max_turn_rate: must be positive" in message
