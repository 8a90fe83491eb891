"""Zenoh session configuration: --zenoh-config precedence, bad files, and the deploy/ configs."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from tools import cli
from tools.cli.verb import record
from world.protocol.session import (ConfigFileError, file_endpoints, load_config_file, resolve_endpoints,
                                    session_config)

DEPLOY = Path(__file__).resolve().parents[2] / "deploy" / "zenoh"


def _get(config, key: str):
    return json.loads(config.get_json(key))


@pytest.fixture
def login_file(tmp_path):
    path = tmp_path / "login.json5"
    path.write_text("""// a comment, as json5 allows
    { mode: "peer", connect: { endpoints: ["tcp/10.9.9.9:7447"] },
      transport: { auth: { usrpwd: { user: "r3", password: "secret" } }, link: { tx: { lease: 5000 } } },
      scouting: { multicast: { enabled: true } } }""")
    return path


def test_the_file_is_the_base_and_the_process_sets_its_role_on_top(login_file):
    config = session_config("client", config_file=login_file)
    assert _get(config, "transport/auth/usrpwd/user") == "r3"
    assert _get(config, "mode") == "client"
    assert _get(config, "scouting/multicast/enabled") is False
    assert _get(config, "connect/endpoints") == ["tcp/10.9.9.9:7447"]   # none given: the file's stay
    assert _get(config, "transport/link/tx/lease") == 5000


def test_command_line_endpoints_and_the_agent_lease_replace_the_files(login_file):
    config = session_config("client", connect=["tcp/127.0.0.1:1234"], lease_ms=1000, config_file=login_file)
    assert _get(config, "connect/endpoints") == ["tcp/127.0.0.1:1234"]
    assert _get(config, "transport/link/tx/lease") == 1000


def test_a_file_without_listen_endpoints_does_not_listen_on_every_interface(login_file):
    assert _get(session_config("client", config_file=login_file), "listen/endpoints") == []
    assert file_endpoints(login_file, "listen", "router") == []


def test_endpoints_come_from_the_command_line_then_the_file_then_the_default(login_file, tmp_path):
    assert resolve_endpoints(["tcp/1.1.1.1:1"], login_file, "connect", "client") == ["tcp/1.1.1.1:1"]
    assert resolve_endpoints(None, login_file, "connect", "client") == ["tcp/10.9.9.9:7447"]
    assert resolve_endpoints(None, None, "connect", "client") == ["tcp/127.0.0.1:7447"]
    per_mode = tmp_path / "per_mode.json5"
    per_mode.write_text('{ listen: { endpoints: { router: ["tcp/0.0.0.0:9000"] } } }')
    assert file_endpoints(per_mode, "listen", "router") == ["tcp/0.0.0.0:9000"]


@pytest.mark.parametrize("text, reason", [
    ('{ mode: "client", ', "expected"),
    ('{ no_such_section: 1 }', "unknown field"),
])
def test_a_bad_file_is_one_line_naming_it(tmp_path, text, reason):
    path = tmp_path / "bad.json5"
    path.write_text(text)
    with pytest.raises(ConfigFileError) as caught:
        load_config_file(path)
    assert str(caught.value).startswith(f"{path}: ") and reason in str(caught.value)
    assert "\n" not in str(caught.value) and ".rs:" not in str(caught.value)


@pytest.mark.parametrize("argv", [
    ["world"], ["agent", "--id", "r0"], ["agents", "--count", "2"], ["run", "--sim-seconds", "1"],
    ["set-values", "circuit1=1", "circuit2=2"], ["play", "x.mcap"], ["view"],
])
def test_every_entry_point_rejects_a_bad_config_file_with_one_line(tmp_path, capsys, argv):
    bad = tmp_path / "bad.json5"
    bad.write_text("{ oops")
    with pytest.raises(SystemExit) as caught:
        cli.main([*argv, "--zenoh-config", str(bad)])
    assert caught.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--zenoh-config" in err and str(bad) in err


def test_the_recorder_rejects_a_missing_config_file_with_one_line(tmp_path, capsys):
    missing = tmp_path / "missing.json5"
    assert record.run(["-o", str(tmp_path / "x.mcap"), "--zenoh-config", str(missing)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(missing) in err


def test_a_per_robot_config_path_is_checked_for_each_robot(tmp_path, capsys):
    (tmp_path / "r0.json5").write_text("{}")
    status = cli.main(["agents", "--count", "2", "--zenoh-config", str(tmp_path / "{id}.json5")])
    assert status == 2
    assert "r1" in capsys.readouterr().err   # r0's file exists, r1's does not


@pytest.mark.parametrize("name", sorted(p.name for p in DEPLOY.glob("*.json5")))
def test_the_deploy_configs_load_in_the_installed_zenoh(name):
    mode = "router" if name.startswith("world") else "client"
    config = session_config(mode, config_file=DEPLOY / name)
    assert _get(config, "mode") == mode
