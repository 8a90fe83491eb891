"""Fuzzing the command line in-process: random argv for every subcommand gives help (0), one line on stderr and
exit status 2, or reaches the point where the command would start its work; never a traceback.

Work is stubbed at its edges (Zenoh sessions, child processes, the trial engine, simulations, the viewer's server),
so valid input ends in `Reached` instead of a run.
"""
from __future__ import annotations

import argparse
import contextlib
import io
import logging
import os
import signal
import subprocess

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tools import cli


class Reached(Exception):
    """The command got past its checks and began its work."""


def _stop(*_, **__):
    raise Reached


def _subcommands() -> dict[str, argparse.ArgumentParser]:
    parser = cli.build_parser()
    (subparsers,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return dict(subparsers.choices)


SUBCOMMANDS = _subcommands()


def _option_tokens(parser: argparse.ArgumentParser) -> list[str]:
    if parser.prog.endswith(" record"):   # `vchain record` hands its argv to the recorder's own parser
        from tools.cli.verb import record
        parser = record.record_parser()
    tokens = []
    for action in parser._actions:
        tokens += action.option_strings
        tokens += [str(c) for c in action.choices or ()] if not isinstance(action.choices, dict) else []
    return tokens


FILES = ["missing.mcap", "text.mcap", "empty.mcap", "adir", "qt.json", "bad.toml", "out/x.mcap", "."]
VALUES = ["0", "-1", "1", "2", "6", "1.5", "1e308", "-0", "nan", "inf", "-inf", "x", "", " ", "3:3", "4:3", "1:2:3",
          "r0", "r1", "r999999", "robot3", "r0,r1", "r0,r0", "17,14", "14", "1,nan", "circuit1=14", "circuit2=x",
          "circuit1", "tcp/127.0.0.1:9", "127.0.0.1:9", "tcp/", "tcp://127.0.0.1:9", "tcp://:1", "a b", "ns/ok",
          "ns//bad", "--", "-", "--bogus", "-h", "--help", "6.1", "all", "zenoh", "inproc", "\u00e9\u00e8", "\x00"]
safe_text = st.text(max_size=12).filter(lambda t: not t.startswith(("/", "~")) and ".." not in t and "\x00" not in t)


def argv_for(name: str) -> st.SearchStrategy[list[str]]:
    token = st.sampled_from(_option_tokens(SUBCOMMANDS[name])) | st.sampled_from(VALUES) | st.sampled_from(FILES) \
        | safe_text
    prefix = st.sampled_from([[], [], ["--log-level", "ERROR"], ["--log-level", "LOUD"]])
    return st.builds(lambda p, rest: [*p, name, *rest], prefix, st.lists(token, max_size=9))


@contextlib.contextmanager
def stubbed_edges(tmp_path):
    """Every way a command starts real work ends in Reached; nothing touches signals, logging or the cwd."""
    import zenoh

    from tools.experiments import engine
    from tools.recording import view
    from tools.run import inproc

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(zenoh, "open", _stop)
        mp.setattr(subprocess, "Popen", _stop)
        mp.setattr(engine.Engine, "run", _stop)         # a batch of trials
        mp.setattr(engine, "_connect", _stop)           # --scheduler: the engine connects when it opens
        mp.setattr(inproc, "run_inproc", _stop)   # also what bench runs: it imports it where it runs it
        mp.setattr(inproc, "inproc_steps", _stop)   # an in-process trial's (run_trial's) steps
        mp.setattr(view, "start_server", _stop)
        mp.setattr(signal, "signal", lambda *_: None)
        mp.setattr(logging, "basicConfig", lambda **_: None)
        mp.chdir(tmp_path)
        yield


def run_cli(argv: list[str]) -> tuple[object, str]:
    """tools.cli.main(argv) in this process: its exit status (or Reached) and what it wrote on stderr."""
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            status = cli.main(argv)
        except SystemExit as exc:
            status = exc.code if isinstance(exc.code, int) else 2
        except Reached:
            status = Reached
    return status, err.getvalue()


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    path = tmp_path_factory.mktemp("cli_fuzz")
    (path / "text.mcap").write_text("hello")
    (path / "empty.mcap").write_bytes(b"")
    (path / "adir").mkdir()
    (path / "qt.json").write_text("{not json")
    (path / "bad.toml").write_text("[referee]\narrival_radius = 'far'\n")
    return path


def test_every_subcommand_is_fuzzed():
    assert {"run", "world", "agent", "agents", "record", "analyze", "set-values", "bench", "experiment",
            "calibrate", "info", "recover"} <= set(SUBCOMMANDS)


@pytest.mark.parametrize("name", sorted(SUBCOMMANDS))
@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_random_argv_gives_help_one_line_error_or_reaches_the_work(name, data, workdir):
    argv = data.draw(argv_for(name), label="argv")
    with stubbed_edges(workdir):
        status, stderr = run_cli(argv)
    assert "Traceback" not in stderr, stderr
    assert status in (0, 2, Reached), (status, stderr)
    if status == 2:
        lines = stderr.strip().splitlines()
        assert len(lines) == 1 and "error" in lines[0], stderr


def test_the_stubs_are_reached_by_valid_input(workdir):
    with stubbed_edges(workdir):
        for argv in (["world"], ["agent", "--id", "r0"], ["set-values", "circuit1=1", "circuit2=2"],
                     ["record", "-o", "x.mcap"], ["run", "--sim-seconds", "10"], ["agents", "--count", "2"]):
            status, stderr = run_cli(argv)
            assert status is Reached, (argv, status, stderr)
    assert os.getcwd() != str(workdir)


@pytest.mark.parametrize("argv", [
    ["play", "\r"],                                  # a line break in a file name once split the error line
    ["analyze", "a\nb.mcap"],
    ["--log-level", "ERROR", "record"],              # once a KeyError traceback: `record` after a global option
    ["--log-level", "ERROR", "record", "-o", "adir"],
    ["render", ""],                                  # once a ValueError traceback: no name to derive the output from
    ["render", "."],
    ["record", "-o", "0", "\x85"],                   # the recorder's own parser once printed a NEL raw: two lines
])
def test_inputs_the_fuzz_found(argv, workdir):
    with stubbed_edges(workdir):
        status, stderr = run_cli(argv)
    assert status == 2 and len(stderr.strip().splitlines()) == 1 and "Traceback" not in stderr, stderr


def test_one_line_escapes_every_line_break():
    text = "a\nb\rc\x0bd\x0ce\x1cf\x1dg\x1eh\x85i\u2028j\u2029k é"
    assert len(cli.one_line(text).splitlines()) == 1
    assert cli.one_line(text).endswith("k é") and "\\n" in cli.one_line(text)
