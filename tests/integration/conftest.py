"""Helpers for integration tests: real processes, real Zenoh on loopback, a free port and namespace each.

The helpers live in tests/processes.py (tests/tools uses them too); they are imported here so that the
integration tests keep importing them from `.conftest` and get the `net` and `processes` fixtures."""
from __future__ import annotations

from tests.processes import Net, net, processes, start, vchain, vchain_argv, wait_until

__all__ = ["Net", "net", "processes", "start", "vchain", "vchain_argv", "wait_until"]
