"""Helpers for integration tests: real processes, real Zenoh on loopback, a free port and namespace each."""
from __future__ import annotations

import os
import subprocess
import sys
import time
import uuid

import pytest

from tools.session import free_port, open_session, session_config
from world import protocol as wire


def vchain_argv(*args: str) -> list[str]:
    return [sys.executable, "-m", "tools", *args]


def vchain(*args: str, timeout: float = 120.0, check: bool = False) -> subprocess.CompletedProcess:
    result = subprocess.run(vchain_argv(*args), capture_output=True, text=True, timeout=timeout,
                            stdin=subprocess.DEVNULL)
    if check and result.returncode != 0:
        raise AssertionError(f"vchain {' '.join(args)} exited {result.returncode}:\n{result.stderr[-3000:]}")
    return result


def start(*args: str) -> subprocess.Popen:
    return subprocess.Popen(vchain_argv(*args), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            stdin=subprocess.DEVNULL, env=dict(os.environ, PYTHONUNBUFFERED="1"))


def wait_until(predicate, timeout: float, what: str, interval: float = 0.05):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(interval)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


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
