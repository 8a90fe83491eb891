"""Zenoh session settings every process uses: loopback by default, no multicast, explicit endpoints.

The transport half of the wire contract; it imports zenoh only inside its functions, so `from world import protocol`
never loads zenoh.
"""
from __future__ import annotations

import json
import re
import socket
import time
from pathlib import Path

DEFAULT_PORT = 7447
DEFAULT_ENDPOINT = f"tcp/127.0.0.1:{DEFAULT_PORT}"


class SessionError(RuntimeError):
    """Zenoh could not be opened as asked (port in use, nothing to connect to, bad endpoint)."""


class ConfigFileError(SessionError):
    """A --zenoh-config file that Zenoh cannot load."""


def zenoh_error_line(exc: Exception) -> str:
    """Zenoh's message on one line, without the Rust source location it appends."""
    text = " ".join(part.strip(" |") for part in str(exc).splitlines() if part.strip(" |"))
    return re.sub(r"\s+at /\S+\.rs:\d+\.?$", "", text).strip() or type(exc).__name__


def load_config_file(path: str | Path):
    """The zenoh.Config of a json5 file; ConfigFileError (one line) when it is missing or invalid."""
    import zenoh

    try:
        return zenoh.Config.from_file(str(path))
    except zenoh.ZError as exc:
        raise ConfigFileError(f"{path}: {zenoh_error_line(exc)}") from None


def file_endpoints(config_file: str | Path | None, kind: str, mode: str) -> list[str]:
    """The `listen` or `connect` endpoints a config file names for `mode` ([] when it leaves Zenoh's default)."""
    import zenoh

    if config_file is None:
        return []
    path = f"{kind}/endpoints"
    value = json.loads(load_config_file(config_file).get_json(path))
    if value == json.loads(zenoh.Config().get_json(path)):
        return []
    if isinstance(value, dict):   # Zenoh also accepts endpoints per mode
        value = value.get(mode, [])
    return list(value)


def resolve_endpoints(given: list[str] | None, config_file: str | Path | None, kind: str, mode: str,
                      default: str = DEFAULT_ENDPOINT) -> list[str]:
    """Endpoints from the command line, else the config file's, else the default."""
    return list(given or file_endpoints(config_file, kind, mode) or [default])


def per_robot_config(config_file: str | Path | None, robot_id: str) -> Path | None:
    """`{id}` in a --zenoh-config path stands for the robot id, so each agent can log in as itself."""
    return None if config_file is None else Path(str(config_file).replace("{id}", robot_id))


def uses_tls(config) -> bool:
    """True when a config names a CA (transport/link/tls/root_ca_certificate): a secure deployment's file."""
    return json.loads(config.get_json("transport/link/tls/root_ca_certificate")) is not None


def as_tls(endpoint: str) -> str:
    """tcp/HOST:PORT as tls/HOST:PORT; other endpoints as they are."""
    return "tls/" + endpoint[4:] if endpoint.startswith("tcp/") else endpoint


def _upgrade_endpoints(config) -> None:
    """Every tcp/ endpoint of a TLS config (given or the file's) becomes tls/: certificates never speak clear TCP."""
    for kind in ("listen", "connect"):
        value = json.loads(config.get_json(f"{kind}/endpoints"))
        if isinstance(value, dict):   # endpoints per mode
            value = {mode: [as_tls(ep) for ep in eps] for mode, eps in value.items()}
        else:
            value = [as_tls(ep) for ep in value]
        config.insert_json5(f"{kind}/endpoints", json.dumps(value))


def session_config(mode: str, listen: list[str] | None = None, connect: list[str] | None = None,
                   lease_ms: int | None = None, config_file: str | Path | None = None):
    """Build a zenoh.Config; the world is a router, everything else a client of it.

    Precedence: a --zenoh-config file is the base (authentication, access control, TLS, timeouts, ...); on top
    of it the process always sets its mode, turns multicast scouting and gossip off, and sets the agent's lease.
    Endpoints given here replace the file's; when none are given, the file's stay. With a TLS file (one that
    names a CA), every tcp/ endpoint becomes tls/, loopback included.
    """
    import zenoh

    config = load_config_file(config_file) if config_file else zenoh.Config()
    config.insert_json5("mode", json.dumps(mode))
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("scouting/gossip/enabled", "false")
    if not config_file:
        config.insert_json5("adminspace/enabled", "false")
    for kind, endpoints in (("listen", listen), ("connect", connect)):
        if endpoints or not config_file:
            config.insert_json5(f"{kind}/endpoints", json.dumps(list(endpoints or [])))
        elif kind == "listen" and not file_endpoints(config_file, kind, mode):
            # Zenoh's default would listen on every interface: only listen where someone asked to.
            config.insert_json5("listen/endpoints", "[]")
    if lease_ms is not None:
        # The lease that detects a hung process is the one on that process's own session.
        config.insert_json5("transport/link/tx/lease", str(int(lease_ms)))
        config.insert_json5("transport/link/tx/keep_alive", "4")
    if config_file and uses_tls(config):
        _upgrade_endpoints(config)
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
                raise SessionError(zenoh_error_line(exc) if str(exc) else "zenoh open failed") from None
            time.sleep(0.1)


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def tcp_port_in_use(endpoint: str) -> bool:
    """True when a tcp/HOST:PORT (or tls/) endpoint cannot be bound here."""
    if not endpoint.startswith(("tcp/", "tls/")):
        return False
    host, _, port = endpoint[4:].rpartition(":")
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind((host.strip("[]") or "127.0.0.1", int(port)))
        except OSError:
            return True
        except ValueError:
            raise SessionError(f"bad endpoint {endpoint!r}: expected tcp/HOST:PORT or tls/HOST:PORT") from None
    return False
