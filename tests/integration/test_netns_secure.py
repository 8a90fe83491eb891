"""`--secure` across two hosts: a capture on the veth between them holds no password, key or payload in clear.

Root only (network namespaces, tcpdump: installed from Debian's packages if missing); otherwise skipped. A plain
run captured the same way is the control: there the keys and payloads are in clear, so the check can fail.
"""
from __future__ import annotations

import shutil
import signal
import subprocess
import time

import pytest

from tools.run.security import write_secure_run
from world import protocol as wire

from .test_netns import DEPLOY, PORT, hosts  # noqa: F401  (the fixture)

pytestmark = pytest.mark.integration

ROBOTS = ("r0", "r1")
# msgpack of {"type": "Observation"} and {"type": "Command"}, as every observation and command starts
PAYLOAD_MARKS = (b"\xa4type\xabObservation", b"\xa4type\xa7Command")


@pytest.fixture(scope="module")
def tcpdump() -> str:
    if shutil.which("tcpdump") is None and shutil.which("apt-get"):
        subprocess.run(["apt-get", "install", "-y", "-q", "tcpdump"], capture_output=True, timeout=300)
    path = shutil.which("tcpdump")
    if path is None:
        pytest.skip("needs tcpdump (apt-get install tcpdump)")
    return path


class Capture:
    """tcpdump on the agents' end of the veth, whole packets, written as they come."""

    def __init__(self, hosts, tcpdump: str, path):
        self.path = path
        self.proc = subprocess.Popen(["ip", "netns", "exec", hosts.agents_ns, tcpdump, "-i", hosts.agents_if, "-U",
                                      "-s", "0", "-w", str(path), "tcp"], stderr=subprocess.PIPE, text=True)
        line = self.proc.stderr.readline()   # "listening on ...": the capture runs from here
        assert "listening" in line, line

    def stop(self) -> bytes:
        time.sleep(0.3)   # the last packets
        self.proc.send_signal(signal.SIGINT)
        self.proc.wait(10)
        return self.path.read_bytes()


def _run(hosts, namespace: str, world_config, agent_config: str) -> None:
    """A short lockstep run: the world on one host, the two agents on the other."""
    endpoint = f"tcp/{hosts.world_ip}:{PORT}"   # a secure config makes it tls/
    world = hosts.start(hosts.world_ns, "-m", "tools", "world", "--robots", str(len(ROBOTS)), "--sim-seconds", "30",
                        "--namespace", namespace, "--zenoh-config", str(world_config), "--listen", endpoint)
    agents = hosts.start(hosts.agents_ns, "-m", "tools", "agents", "--count", str(len(ROBOTS)), "--namespace",
                         namespace, "--zenoh-config", agent_config, "--connect", endpoint)
    try:
        try:
            assert world.wait(60) == 0, world.stderr.read()[-2000:]
        except subprocess.TimeoutExpired:
            agents.kill()
            raise AssertionError("the run did not end; the agents said: " + agents.stderr.read()[-2000:]) from None
        assert agents.wait(30) == 0, agents.stderr.read()[-2000:]
    finally:
        for proc in (world, agents):
            if proc.poll() is None:
                proc.kill()
            proc.wait(10)


def test_a_secure_run_across_hosts_shows_nothing_in_clear_on_the_wire(hosts, tcpdump, tmp_path):  # noqa: F811
    namespace = "test_netns_tls"
    secrets_of = write_secure_run(tmp_path, wire.Keys(namespace), list(ROBOTS), world_hosts=[hosts.world_ip])
    key = wire.Keys(namespace).obs("r0").encode()

    capture = Capture(hosts, tcpdump, tmp_path / "plain.pcap")
    _run(hosts, namespace, DEPLOY / "world.json5", str(DEPLOY / "agent.json5"))
    plain = capture.stop()
    assert key in plain and all(mark in plain for mark in PAYLOAD_MARKS), "the control run was not captured"

    capture = Capture(hosts, tcpdump, tmp_path / "secure.pcap")
    _run(hosts, namespace, secrets_of.world_config, str(secrets_of.directory / "{id}.json5"))
    secure = capture.stop()
    passwords = [line.split(":", 1)[1].encode()
                 for line in (secrets_of.directory / "credentials.txt").read_text().splitlines()]
    records = secure.count(b"\x17\x03\x03")   # TLS 1.2/1.3 application-data record headers
    print(f"capture: plain run {len(plain)} bytes, {plain.count(key)} times {key.decode()}; secure run "
          f"{len(secure)} bytes, {records} TLS application-data record headers")
    assert len(secure) > len(plain) // 2, "the secure run was not captured"
    assert key not in secure, "a key crossed the link in clear"
    assert not [mark for mark in PAYLOAD_MARKS if mark in secure], "a payload crossed the link in clear"
    assert not [p for p in passwords if p in secure], "a password crossed the link in clear"
    assert records > 100, "the secure run's traffic is not TLS"
