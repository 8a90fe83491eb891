"""Zenoh session configuration shared by every process: loopback by default, no multicast, explicit endpoints."""
from __future__ import annotations

import json
import socket
import time

DEFAULT_PORT = 7447
DEFAULT_ENDPOINT = f"tcp/127.0.0.1:{DEFAULT_PORT}"


class SessionError(RuntimeError):
    """Zenoh could not be opened as asked (port in use, nothing to connect to, bad endpoint)."""


def session_config(mode: str, listen: list[str] | None = None, connect: list[str] | None = None,
                   lease_ms: int | None = None, config_file: str | None = None):
    """Build a zenoh.Config; the world is a router, everything else a client of it."""
    import zenoh

    config = zenoh.Config.from_file(config_file) if config_file else zenoh.Config()
    config.insert_json5("mode", json.dumps(mode))
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("scouting/gossip/enabled", "false")
    config.insert_json5("adminspace/enabled", "false")
    config.insert_json5("listen/endpoints", json.dumps(list(listen or [])))
    config.insert_json5("connect/endpoints", json.dumps(list(connect or [])))
    if lease_ms is not None:
        # The lease that detects a hung process is the one on that process's own session.
        config.insert_json5("transport/link/tx/lease", str(int(lease_ms)))
        config.insert_json5("transport/link/tx/keep_alive", "4")
    return config


def open_session(config, wait_seconds: float = 0.0):
    """Open a session, retrying while the router is not up yet (client mode fails at once otherwise)."""
    import zenoh

    deadline = time.monotonic() + wait_seconds
    while True:
        try:
            return zenoh.open(config)
        except zenoh.ZError as exc:
            if time.monotonic() >= deadline:
                raise SessionError(str(exc).splitlines()[0] if str(exc) else "zenoh open failed") from None
            time.sleep(0.1)


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def tcp_port_in_use(endpoint: str) -> bool:
    """True when a tcp/HOST:PORT endpoint cannot be bound here."""
    if not endpoint.startswith("tcp/"):
        return False
    host, _, port = endpoint[4:].rpartition(":")
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind((host.strip("[]") or "127.0.0.1", int(port)))
        except OSError:
            return True
        except ValueError:
            raise SessionError(f"bad endpoint {endpoint!r}: expected tcp/HOST:PORT") from None
    return False
