"""Lockstep over a bad link: world and agents on two hosts (network namespaces) joined by a delaying, lossy link.

This machine's kernel has no netem qdisc (`tc qdisc add ... netem` says "unknown"), so the link is emulated in user
space: one TUN device in each namespace, and a process that carries each IP packet from one to the other after
`delay` ms (± `jitter`, each direction) or drops it with probability `loss`. TCP above it really retransmits.

    python -m tools.bench.netem [--delays 0,1,2,5,10,20,50] [--robots 3] [--figure PATH]   (root)

prints ticks per second against delay as JSON lines, and draws the curve.
"""
from __future__ import annotations

import argparse
import fcntl
import heapq
import json
import os
import random
import selectors
import signal
import struct
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from tools.recording.reader import read_recording
from world import protocol as wire

ROOT = Path(__file__).resolve().parents[2]
PORT = 7447
_TUNSETIFF, _IFF_TUN, _IFF_NO_PI = 0x400454CA, 0x0001, 0x1000


@dataclass(frozen=True)
class Impairment:
    """What the link does to each packet, each direction: netem's delay, jitter and loss."""
    delay_ms: float = 0.0
    jitter_ms: float = 0.0
    loss: float = 0.0

    def __str__(self) -> str:
        return f"delay {self.delay_ms:g} ms ± {self.jitter_ms:g}, loss {self.loss:.0%}"


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True)


def _open_tun(name: str) -> int:
    fd = os.open("/dev/net/tun", os.O_RDWR | os.O_NONBLOCK)
    fcntl.ioctl(fd, _TUNSETIFF, struct.pack("16sH", name.encode(), _IFF_TUN | _IFF_NO_PI))
    return fd


def carry(fds: tuple[int, int], impairment: Impairment, seed: int, stop) -> None:
    """Move packets between the two TUN devices until stop() says so: delayed, jittered (so reordered, as netem
    does), or dropped."""
    rng = random.Random(seed)
    selector = selectors.DefaultSelector()
    for fd in fds:
        selector.register(fd, selectors.EVENT_READ)
    other = {fds[0]: fds[1], fds[1]: fds[0]}
    pending: list[tuple[float, int, int, bytes]] = []   # (due, order, destination, packet)
    order = 0
    while not stop():
        now = time.monotonic()
        timeout = min(0.1, max(0.0, pending[0][0] - now)) if pending else 0.1
        for key, _ in selector.select(timeout):
            packet = os.read(key.fd, 65536)
            if rng.random() < impairment.loss:
                continue
            jitter = rng.uniform(-impairment.jitter_ms, impairment.jitter_ms)
            due = time.monotonic() + max(0.0, impairment.delay_ms + jitter) / 1000
            heapq.heappush(pending, (due, order, other[key.fd], packet))
            order += 1
        now = time.monotonic()
        while pending and pending[0][0] <= now:
            _, _, destination, packet = heapq.heappop(pending)
            os.write(destination, packet)


class Hosts:
    """Namespaces `world` and `agents`, joined by the emulated link world_ip <-> agents_ip."""

    def __init__(self, tag: str | None = None):
        tag = tag or f"{os.getpid() % 10000}{random.randrange(100)}"
        self.world_ns, self.agents_ns = f"vnw{tag}", f"vna{tag}"
        self.world_if, self.agents_if = f"tw{tag}", f"ta{tag}"
        subnet = f"10.232.{random.randrange(256)}"
        self.world_ip, self.agents_ip = f"{subnet}.1", f"{subnet}.2"
        self.link: subprocess.Popen | None = None

    def create(self) -> None:
        for ns in (self.world_ns, self.agents_ns):
            _ip("netns", "add", ns)
            _ip("-n", ns, "link", "set", "lo", "up")

    def impair(self, impairment: Impairment, seed: int = 0) -> None:
        """(Re)start the link process with this impairment; the hosts keep their namespaces."""
        self.mend()
        self.link = subprocess.Popen(
            [sys.executable, "-m", "tools.bench.netem", "link", self.world_ns, self.agents_ns, self.world_if,
             self.agents_if, self.world_ip, self.agents_ip, json.dumps(vars(impairment)), str(seed)],
            stdout=subprocess.PIPE, text=True, cwd=ROOT)
        if self.link.stdout.readline().strip() != "ready":
            raise RuntimeError("the emulated link did not come up")

    def mend(self) -> None:
        if self.link is not None and self.link.poll() is None:
            self.link.send_signal(signal.SIGTERM)
            self.link.wait(10)
        self.link = None

    def remove(self) -> None:
        self.mend()
        for ns in (self.world_ns, self.agents_ns):
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)

    def start(self, ns: str, *args: str) -> subprocess.Popen:
        return subprocess.Popen(["ip", "netns", "exec", ns, sys.executable, "-m", "tools", *args],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True,
                                env=dict(os.environ, PYTHONUNBUFFERED="1"), cwd=ROOT)


def link_main(world_ns, agents_ns, world_if, agents_if, world_ip, agents_ip, impairment, seed) -> None:
    """The link process: make both TUN devices, put one in each namespace, carry packets until SIGTERM."""
    stopping = []
    signal.signal(signal.SIGTERM, lambda *_: stopping.append(True))
    fds = (_open_tun(world_if), _open_tun(agents_if))
    for ns, name, here, there in ((world_ns, world_if, world_ip, agents_ip), (agents_ns, agents_if, agents_ip,
                                                                               world_ip)):
        _ip("link", "set", name, "netns", ns)
        _ip("-n", ns, "addr", "add", here, "peer", there, "dev", name)
        _ip("-n", ns, "link", "set", name, "up")
    print("ready", flush=True)
    carry(fds, Impairment(**json.loads(impairment)), int(seed), lambda: bool(stopping))


def run_lockstep(hosts: Hosts, out: Path, robots: int, seed: int, sim_seconds: float,
                 namespace: str = "netem") -> Path:
    """World and recorder on the world's host, the agents on the other: the recording of one lockstep run."""
    endpoint = f"tcp/{hosts.world_ip}:{PORT}"
    recording = out / "run.mcap"
    world = hosts.start(hosts.world_ns, "world", "--robots", str(robots), "--seed", str(seed), "--sim-seconds",
                        f"{sim_seconds:g}", "--namespace", namespace, "--listen", endpoint, "--wait-recorder")
    recorder = hosts.start(hosts.world_ns, "record", "-o", str(recording), "--namespace", namespace, "--connect",
                           endpoint)
    agents = hosts.start(hosts.agents_ns, "agents", "--count", str(robots), "--seed", str(seed), "--namespace",
                         namespace, "--connect", endpoint)
    try:
        if world.wait(600) != 0:
            raise RuntimeError(f"the world exited with {world.returncode}: {world.stderr.read()[-1500:]}")
        agents.wait(60)
        recorder.send_signal(signal.SIGINT)
        recorder.wait(60)
    finally:
        for proc in (world, recorder, agents):
            if proc.poll() is None:
                proc.kill()
            proc.wait(10)
    (out / "world.log").write_text(world.stderr.read())
    return recording


def ticks_per_second(recording: Path, namespace: str = "netem") -> float:
    """From the world's progress messages (tick, wall seconds) while it was running."""
    keys = wire.Keys(namespace)
    progress = [wire.decode(p) for topic, _, p in read_recording(recording) if topic == keys.progress]
    running = [p for p in progress if p.phase == "running"]
    if not running or progress[-1].wall_seconds <= running[0].wall_seconds:
        return float("nan")
    return (progress[-1].tick - running[0].tick) / (progress[-1].wall_seconds - running[0].wall_seconds)


def sim_seconds_for(delay_ms: float, wall_seconds: float = 4.0) -> float:
    """A run of about `wall_seconds` at one round trip a tick: 100 to 1500 ticks (dt = 0.1 s)."""
    ticks = min(1500, max(100, round(wall_seconds * 1000 / (2 * delay_ms + 1))))
    return ticks / 10


def curve(delays: list[float], robots: int) -> list[dict]:
    rows = []
    hosts = Hosts()
    try:
        hosts.create()
        for delay in delays:
            hosts.impair(Impairment(delay_ms=delay))
            with tempfile.TemporaryDirectory() as tmp:
                rate = ticks_per_second(run_lockstep(hosts, Path(tmp), robots, 0, sim_seconds_for(delay)))
            rows.append({"delay_ms": delay, "robots": robots, "ticks_per_s": round(rate, 1),
                         "bound_ticks_per_s": round(1000 / (2 * delay), 1) if delay else None})
            print(json.dumps(rows[-1]), flush=True)
    finally:
        hosts.remove()
    return rows


def draw(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.6))
    ax.plot([r["delay_ms"] for r in rows], [r["ticks_per_s"] for r in rows], "o-", label="measured")
    bound = [r for r in rows if r["bound_ticks_per_s"]]
    ax.plot([r["delay_ms"] for r in bound], [r["bound_ticks_per_s"] for r in bound], "--", color="grey",
            label="1 / (2 x delay): one round trip a tick")
    ax.set_xscale("symlog", linthresh=1)
    ax.set_yscale("log")
    ax.set_xlabel("one-way delay, each direction (ms)")
    ax.set_ylabel("lockstep ticks per second")
    ax.set_title(f"{rows[0]['robots']} robots across an emulated link")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tools.bench.netem", description=__doc__.splitlines()[0])
    parser.add_argument("--delays", default="0,1,2,5,10,20,50", help="one-way delays in ms (default: %(default)s)")
    parser.add_argument("--robots", type=int, default=3)
    parser.add_argument("--figure", type=Path, help="draw the curve here (PNG)")
    args = parser.parse_args(argv)
    try:
        delays = [float(d) for d in args.delays.split(",")]
    except ValueError:
        parser.error(f"--delays: expected numbers such as 0,5,50, got {args.delays!r}")
    if os.geteuid() != 0:
        parser.error("needs root (network namespaces and TUN devices)")
    rows = curve(delays, args.robots)
    if args.figure:
        draw(rows, args.figure)
    return 0


if __name__ == "__main__":
    if sys.argv[1:2] == ["link"]:
        link_main(*sys.argv[2:10])
    else:
        sys.exit(main())
