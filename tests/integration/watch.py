"""Helpers for the fault tests: a listener that timestamps what it hears, /proc readings, the processes' reports."""
from __future__ import annotations

import json
import os
import subprocess
import threading
import time
from pathlib import Path

from tools.bench.scaling import memory_status_kb
from world import protocol as wire


class TimedListener:
    """Decodes what the world publishes (events, progress, state, status) and notes when each arrived."""

    def __init__(self, session, keys: wire.Keys, extra_keys: tuple[str, ...] = ()):
        self.received: list[tuple[float, str, object]] = []   # (time.monotonic() at receipt, key, message)
        self.lock = threading.Lock()
        for key in (keys.all_events, keys.progress, keys.state, keys.all_robot_status, *extra_keys):
            session.declare_subscriber(key, self.on_sample)

    def on_sample(self, sample) -> None:
        now = time.monotonic()
        message = wire.decode(sample.payload.to_bytes())
        with self.lock:
            self.received.append((now, str(sample.key_expr), message))

    def timed(self, cls, robot_id: str | None = None, after: float = 0.0) -> list[tuple[float, object]]:
        with self.lock:
            return [(t, m) for t, _, m in self.received if isinstance(m, cls) and t >= after
                    and (robot_id is None or getattr(m, "robot_id", None) == robot_id)]

    def of(self, cls, robot_id: str | None = None, after: float = 0.0) -> list:
        return [m for _, m in self.timed(cls, robot_id, after)]

    def tick(self) -> int:
        progress = self.of(wire.Progress)
        return progress[-1].tick if progress else -1


def cpu_seconds(pid: int) -> float:
    """User plus system CPU time of a process, from /proc/<pid>/stat."""
    with open(f"/proc/{pid}/stat") as stat:
        fields = stat.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def rss_kib(pid: int) -> int:
    memory = memory_status_kb(Path(f"/proc/{pid}/status"))
    if "VmRSS" not in memory:
        raise AssertionError(f"no VmRSS for {pid}")
    return memory["VmRSS"]


def open_files(pid: int) -> int:
    return len(os.listdir(f"/proc/{pid}/fd"))


def last_json_line(proc: subprocess.Popen) -> dict:
    """The JSON report a process prints last on stderr (world: ticks, published, rejected; agent: published)."""
    return json_report(proc.stderr.read().decode(errors="replace"))


def json_report(stderr: str) -> dict:
    lines = stderr.strip().splitlines()
    for line in reversed(lines):
        if line.startswith("{"):
            return json.loads(line)
    raise AssertionError("no JSON report on stderr:\n" + "\n".join(lines[-20:]))
