"""Bad command-line input: one clear line on stderr, exit status 2, no traceback."""
from __future__ import annotations

import socket

import pytest

from .conftest import vchain


def assert_one_line_error(result, fragment: str) -> None:
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 2, result.stderr
    assert len(lines) == 1, result.stderr
    assert "Traceback" not in result.stderr
    assert fragment in lines[0]


@pytest.mark.parametrize("args, fragment", [
    (["run", "--robots", "0"], "must be at least 1"),
    (["run", "--sim-hours", "-1"], "positive"),
    (["run", "--sim-seconds", "nan"], "positive"),
    (["run", "--controller", "clever"], "invalid choice"),
    (["run", "--controller", "static", "--allocation", "4:3"], "does not split 6 robots"),
    (["run", "--namespace", "a b"], "invalid namespace"),
    (["run", "--connect", "127.0.0.1:7447"], "Zenoh endpoint"),
    (["agent", "--id", "robot3"], "robot ids look like"),
    (["world", "--speed", "0"], "positive"),
    (["set-values", "circuit1=x", "circuit2=1", "--connect", "tcp/127.0.0.1:9"], "error"),
    (["frobnicate"], "invalid choice"),
])
def test_bad_arguments(args, fragment):
    assert_one_line_error(vchain(*args, timeout=30), fragment)


def test_missing_scenario_file(tmp_path):
    assert_one_line_error(vchain("world", "--scenario", str(tmp_path / "nope.toml")), "no such scenario file")


def test_invalid_scenario_names_the_field(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[referee]\narrival_radius = 'far'\n")
    assert_one_line_error(vchain("world", "--scenario", str(path)), "referee.arrival_radius")


def test_port_in_use():
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        assert_one_line_error(vchain("world", "--listen", f"tcp/127.0.0.1:{port}"), "in use")


def test_unreadable_qtable(tmp_path):
    path = tmp_path / "r0.json"
    path.write_text("{not json")
    result = vchain("agent", "--id", "r0", "--qtable", str(path), "--connect", "tcp/127.0.0.1:9", "--wait", "1")
    assert result.returncode == 2
    assert "Traceback" not in result.stderr


def test_missing_qtables_for_run(tmp_path):
    assert_one_line_error(vchain("run", "--qtables", str(tmp_path), "--out", str(tmp_path / "out")),
                          "no Q-table for r0")


def test_out_is_a_file(tmp_path):
    path = tmp_path / "file"
    path.write_text("")
    assert_one_line_error(vchain("run", "--out", str(path)), "is a file")


def test_analyze_a_file_that_is_not_mcap(tmp_path):
    path = tmp_path / "x.mcap"
    path.write_text("hello")
    assert_one_line_error(vchain("analyze", str(path)), "x.mcap")


def test_agent_with_no_world_to_connect_to():
    result = vchain("agent", "--id", "r0", "--connect", "tcp/127.0.0.1:9", "--wait", "1")
    assert_one_line_error(result, "")
