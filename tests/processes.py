"""Process helpers for the tests that start real `vchain` processes: one way to run, start, wait for and clean up
them, and a test's own Zenoh port and namespace (tests/integration/conftest.py and tests/tools use these)."""
from __future__ import annotations

import os
import subprocess
import sys
import time
import uuid

import pytest

from world import protocol as wire
from world.protocol.session import free_port, open_session, session_config

PYTHON = sys.executable


def vchain_argv(*args) -> list[str]:
    return [PYTHON, "-m", "tools", *map(str, args)]


def vchain(*args, timeout: float = 120.0, check: bool = False, **kwargs) -> subprocess.CompletedProcess:
    """Run `vchain ARGS` to the end, with text output captured and no standard input."""
    result = subprocess.run(vchain_argv(*args), capture_output=True, text=True, timeout=timeout,
                            stdin=subprocess.DEVNULL, **kwargs)
    if check and result.returncode != 0:
        raise AssertionError(f"vchain {' '.join(map(str, args))} exited {result.returncode}:\n"
                             f"{result.stderr[-3000:]}")
    return result


def start(*args, text: bool = False) -> subprocess.Popen:
    """Start `vchain ARGS` in the background, its output piped and unbuffered."""
    return subprocess.Popen(vchain_argv(*args), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            stdin=subprocess.DEVNULL, text=text, env=dict(os.environ, PYTHONUNBUFFERED="1"))


def wait_until(predicate, timeout: float, what: str, interval: float = 0.05):
    """The first truthy value of predicate() within `timeout` seconds; AssertionError naming `what` if none."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(interval)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


def assert_one_line_error(result: subprocess.CompletedProcess, *fragments: str) -> None:
    """Bad input: exit status 2 and one line on stderr (no traceback) that holds every fragment."""
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 2, result.stderr
    assert len(lines) == 1 and "Traceback" not in result.stderr, result.stderr
    for fragment in fragments:
        assert fragment in lines[0], lines[0]


class Net:
    """One test's own port and namespace."""

    def __init__(self):
        self.port = free_port()
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        self.namespace = f"test_{uuid.uuid4().hex[:8]}"
        self.keys = wire.Keys(self.namespace)

    def world(self, *extra: str) -> subprocess.Popen:
        return start("world", "--listen", self.endpoint, "--namespace", self.namespace, *extra)

    def agent(self, robot_id: str, *extra: str) -> subprocess.Popen:
        return start("agent", "--id", robot_id, "--connect", self.endpoint, "--namespace", self.namespace, *extra)

    def session(self):
        return open_session(session_config("client", connect=[self.endpoint]), 10.0)


@pytest.fixture
def net():
    return Net()


@pytest.fixture
def processes():
    """Processes a test started; killed at the end whatever happened."""
    started: list[subprocess.Popen] = []
    yield started
    for proc in started:
        if proc.poll() is None:
            proc.kill()
        proc.wait(10)
