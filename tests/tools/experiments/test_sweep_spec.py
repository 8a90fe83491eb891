"""A sweep's declaration: grids and listed points, dotted scenario paths, and errors that name the field."""
from __future__ import annotations

import pytest

from tools.errors import InputError
from tools.experiments.sweep_spec import PHASES, load_spec


def spec_of(tmp_path, text: str):
    path = tmp_path / "sweep.toml"
    path.write_text(text)
    return load_spec(path)


def error_of(tmp_path, text: str) -> str:
    with pytest.raises(InputError) as info:
        spec_of(tmp_path, text)
    return str(info.value)


def test_a_grid_is_every_combination_and_listed_points_follow(tmp_path):
    spec = spec_of(tmp_path, """
[grid]
"layout.corridor_width" = [1.7, 1.9]
layout.end_width = [1.5, 2.5]
[[points]]
"avoidance.laser_proximity" = 1.2
""")
    grid = [{"layout.corridor_width": w, "layout.end_width": e} for w in (1.7, 1.9) for e in (1.5, 2.5)]
    assert [p.changes for p in spec.points] == grid + [{"avoidance.laser_proximity": 1.2}]
    assert spec.points[1].name == "p01-corridor_width=1.7-end_width=2.5"
    assert spec.axes == ["layout.corridor_width", "layout.end_width", "avoidance.laser_proximity"]
    assert spec.experiments == PHASES and spec.trials == 6


def test_each_point_is_the_base_world_with_its_changes(tmp_path):
    (tmp_path / "base.toml").write_text('[layout]\nkind = "block"\n[learning]\nepsilon = 0.05\n')
    spec = spec_of(tmp_path, 'scenario = "base.toml"\n[grid]\n"layout.corridor_width" = [2.0]\n')
    world = spec.scenario(spec.points[0])
    assert world.learning.epsilon == 0.05 and world.layout.corridor_width == 2.0
    assert {w[1] for w in world.arena.walls} == {2.0, 6.0}
    assert spec.base == {"layout": {"kind": "block"}, "learning": {"epsilon": 0.05}}   # left as it was


def test_a_later_phase_brings_the_phases_it_starts_from(tmp_path):
    assert spec_of(tmp_path, 'experiments = ["swap"]\n[[points]]\n"learning.alpha" = 0.2\n').experiments == \
        ("initial", "vacancy", "swap")


@pytest.mark.parametrize("text, named", [
    ('[grid]\n"layout.corridor_width" = [1.8, 5.0]\n[grid.layout]\nkind = ["block"]\n', "corridor_width"),
    ('[[points]]\n"robot.max_sped" = 0.4\n', "max_sped"),
    ('trails = 3\n[[points]]\n"learning.alpha" = 0.2\n', "trails"),
    ('[grid]\n"learning.alpha" = 0.2\n', "grid.learning.alpha"),
    ('trials = 0\n[[points]]\n"learning.alpha" = 0.2\n', "trials"),
    ('experiments = ["sideways"]\n[[points]]\n"learning.alpha" = 0.2\n', "experiments"),
    ('name = "x"\n', "no worlds"),
    ('[calibration]\nmargins = "yes"\n[[points]]\n"learning.alpha" = 0.2\n', "calibration.margins"),
    ('[calibration]\nmargin_repeats = 0\n[[points]]\n"learning.alpha" = 0.2\n', "calibration.margin_repeats"),
])
def test_a_bad_spec_is_one_error_that_names_what_is_wrong(tmp_path, text, named):
    assert named in error_of(tmp_path, text)


def test_a_bad_point_is_named_before_anything_runs(tmp_path):
    message = error_of(tmp_path, '[[points]]\n"layout.kind" = "block"\n"layout.corridor_width" = 4.5\n')
    assert "p00" in message and "corridor_width" in message


def test_the_calibration_may_ask_for_the_decision_margins(tmp_path):
    spec = spec_of(tmp_path, '[calibration]\nmargins = true\nmargin_repeats = 3\n[[points]]\n"learning.alpha" = 0.2\n')
    assert (spec.calibration.margins, spec.calibration.margin_repeats) == (True, 3)
    assert not spec_of(tmp_path, '[[points]]\n"learning.alpha" = 0.2\n').calibration.margins
