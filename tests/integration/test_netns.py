"""Two hosts on one machine: the world and the agents in separate network namespaces, joined by a veth pair.

Run as root with `ip netns`; otherwise skipped. Uses deploy/zenoh's configs, as a lab would.
"""
from __future__ import annotations

import contextlib
import json
import os
import queue
import random
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from world import protocol as wire

pytestmark = pytest.mark.integration

DEPLOY = Path(__file__).resolve().parents[2] / "deploy" / "zenoh"
PORT = 7447
CUT_SECONDS = 3.0          # longer than the agents' lease (1 s): the far robots are removed
SHORT_CUT_SECONDS = 0.3    # well within it: nothing happens but a pause


def _netns_unavailable() -> str | None:
    if os.geteuid() != 0:
        return "needs root to make network namespaces"
    if shutil.which("ip") is None:
        return "needs the `ip` command (iproute2)"
    if subprocess.run(["ip", "netns", "list"], capture_output=True).returncode != 0:
        return "`ip netns` does not work here"
    return None


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True)


class Hosts:
    """Namespaces `world` and `agents` with a veth link 10.231.N.1 <-> 10.231.N.2."""

    def __init__(self):
        tag = f"{os.getpid() % 10000}{random.randrange(100)}"
        self.world_ns, self.agents_ns = f"vcw{tag}", f"vca{tag}"
        self.world_if, self.agents_if = f"vw{tag}", f"va{tag}"
        subnet = f"10.231.{random.randrange(256)}"
        self.world_ip, self.agents_ip = f"{subnet}.1", f"{subnet}.2"

    def create(self) -> None:
        for ns in (self.world_ns, self.agents_ns):
            _ip("netns", "add", ns)
            _ip("-n", ns, "link", "set", "lo", "up")
        _ip("link", "add", self.world_if, "netns", self.world_ns, "type", "veth",
            "peer", "name", self.agents_if, "netns", self.agents_ns)
        _ip("-n", self.world_ns, "addr", "add", f"{self.world_ip}/24", "dev", self.world_if)
        _ip("-n", self.agents_ns, "addr", "add", f"{self.agents_ip}/24", "dev", self.agents_if)
        self.link(True)
        _ip("-n", self.world_ns, "link", "set", self.world_if, "up")

    def link(self, up: bool) -> None:
        """Cut or mend the wire at the agents' end, as a pulled cable or a switch failure would."""
        _ip("-n", self.agents_ns, "link", "set", self.agents_if, "up" if up else "down")

    def remove(self) -> None:
        for ns in (self.world_ns, self.agents_ns):   # deleting a namespace also deletes its veth end
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)

    def start(self, ns: str, *args: str) -> subprocess.Popen:
        argv = ["ip", "netns", "exec", ns, sys.executable, *args]
        return subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL,
                                text=True, env=dict(os.environ, PYTHONUNBUFFERED="1"),
                                cwd=Path(__file__).resolve().parents[2])


@contextlib.contextmanager
def created(hosts, reason: str | None = None):
    """Hosts made for a test and removed after it, or the test skipped (why: `reason`, or no namespaces here)."""
    reason = reason or _netns_unavailable()
    if reason:
        pytest.skip(reason)
    try:
        hosts.create()
        yield hosts
    finally:
        hosts.remove()


@pytest.fixture
def hosts():
    with created(Hosts()) as made:
        yield made


class Lines:
    """JSON lines from the monitor process, read on a thread so the test never blocks on a pipe."""

    def __init__(self, proc: subprocess.Popen):
        self.items: queue.Queue = queue.Queue()
        self.events: list[dict] = []
        self.progress: dict | None = None
        threading.Thread(target=self._read, args=(proc,), daemon=True).start()

    def _read(self, proc) -> None:
        for line in proc.stdout:
            self.items.put(json.loads(line))

    def until(self, predicate, timeout: float, what: str):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                item = self.items.get(timeout=0.1)
            except queue.Empty:
                continue
            if item["type"] == "Progress":
                self.progress = item
            else:
                self.events.append(item)
            if predicate(self):
                return
        raise AssertionError(f"timed out after {timeout} s waiting for {what}; events: {self.events[-8:]}")

    def of(self, kind: str, since: int = 0) -> list[dict]:
        return [e for e in self.events[since:] if e["type"] == kind]


def monitor(endpoint: str, namespace: str) -> None:
    """Print the world's events and progress as JSON lines (run inside the world's namespace)."""
    from world.protocol.session import open_session, session_config

    keys = wire.Keys(namespace)
    printing = threading.Lock()   # callbacks of two subscribers may run at once: one whole line each

    def show(sample) -> None:
        msg = wire.decode(sample.payload.to_bytes())
        line = json.dumps({"type": type(msg).__name__, **{k: v for k, v in vars(msg).items()
                                                          if isinstance(v, (int, float, str, list, tuple))}})
        with printing:
            print(line, flush=True)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    with open_session(session_config("client", connect=[endpoint]), 30.0) as session:
        session.declare_subscriber(keys.all_events, show)
        session.declare_subscriber(keys.progress, show)
        stop.wait()


def _start_run(hosts, namespace: str, endpoint: str, procs: list) -> tuple:
    """The world and a watcher on the world's host, r0 beside them, r1 and r2 across the link."""
    procs.append(world := hosts.start(
        hosts.world_ns, "-m", "tools", "world", "--robots", "3", "--sim-seconds", "100000", "--namespace",
        namespace, "--zenoh-config", str(DEPLOY / "world.json5"), "--listen", endpoint))
    procs.append(watcher := hosts.start(hosts.world_ns, "-m", "tests.integration.test_netns", "monitor",
                                        endpoint, namespace))
    lines = Lines(watcher)
    # One robot on the world's host keeps the lockstep going while the far ones are cut off.
    procs.append(near := hosts.start(hosts.world_ns, "-m", "tools", "agent", "--id", "r0", "--namespace",
                                     namespace, "--connect", endpoint))
    procs.append(far := hosts.start(
        hosts.agents_ns, "-m", "tools", "agents", "--count", "2", "--first-index", "1", "--namespace",
        namespace, "--zenoh-config", str(DEPLOY / "agent.json5"), "--connect", endpoint))
    return world, lines, near, far


def _stop(procs: list) -> None:
    for proc in procs:
        if proc.poll() is None:
            proc.kill()
        proc.wait(10)


def test_a_cut_shorter_than_the_lease_removes_no_robot(hosts):
    namespace, endpoint, procs = "test_netns_short", f"tcp/{hosts.world_ip}:{PORT}", []
    try:
        world, lines, near, far = _start_run(hosts, namespace, endpoint, procs)
        lines.until(lambda s: s.progress and s.progress["robots"] == 3 and s.progress["tick"] > 100, 90,
                    "three robots stepping across the link")
        tick_at_cut = lines.progress["tick"]
        hosts.link(False)
        time.sleep(SHORT_CUT_SECONDS)
        hosts.link(True)
        lines.until(lambda s: s.progress["tick"] > tick_at_cut + 300, 30, "the run going on after the cut")
        time.sleep(1.5)   # past the lease: a removal would have come by now
        lines.until(lambda s: s.progress["tick"] > tick_at_cut + 350, 30, "the run going on")
        assert lines.of("RemovalEvent") == [], "a cut shorter than the lease removed a robot"
        assert [e["robot_id"] for e in lines.of("JoinEvent")] == ["r0", "r1", "r2"]
        assert lines.progress["robots"] == 3
        world.send_signal(signal.SIGINT)
        assert world.wait(30) == 0
        assert far.wait(30) == 0 and near.wait(30) == 0
    finally:
        _stop(procs)


def test_robots_across_a_cut_link_are_removed_and_rejoin(hosts):
    namespace = "test_netns"
    endpoint = f"tcp/{hosts.world_ip}:{PORT}"
    procs = []
    try:
        world, lines, near, far = _start_run(hosts, namespace, endpoint, procs)
        lines.until(lambda s: s.progress and s.progress["robots"] == 3 and s.progress["tick"] > 100, 90,
                    "three robots stepping across the link")
        assert {e["robot_id"] for e in lines.of("JoinEvent")} == {"r0", "r1", "r2"}

        mark = len(lines.events)
        hosts.link(False)
        cut_at = time.monotonic()
        lines.until(lambda s: {e["robot_id"] for e in s.of("RemovalEvent", mark)} == {"r1", "r2"}, 20,
                    "the far robots' removal")
        removed_after = time.monotonic() - cut_at
        tick_at_removal = lines.progress["tick"]
        lines.until(lambda s: s.progress["robots"] == 1 and s.progress["tick"] > tick_at_removal + 100, 20,
                    "the run going on with the near robot")
        time.sleep(max(0.0, CUT_SECONDS - (time.monotonic() - cut_at)))

        mark = len(lines.events)
        hosts.link(True)
        mended_at = time.monotonic()
        lines.until(lambda s: {e["robot_id"] for e in s.of("JoinEvent", mark)} == {"r1", "r2"}, 40,
                    "the far robots rejoining")
        rejoined_after = time.monotonic() - mended_at
        tick_at_rejoin = lines.progress["tick"]
        lines.until(lambda s: s.progress["robots"] == 3 and s.progress["tick"] > tick_at_rejoin + 50, 30,
                    "three robots stepping again")
        print(f"removed {removed_after:.2f} s after the cut, rejoined {rejoined_after:.2f} s after the mend")

        world.send_signal(signal.SIGINT)
        assert world.wait(30) == 0
        assert far.wait(30) == 0 and near.wait(30) == 0   # the final observation reached every robot
    finally:
        _stop(procs)


if __name__ == "__main__" and sys.argv[1:2] == ["monitor"]:
    monitor(*sys.argv[2:4])
