"""An agent that has finished its run exits with its own status, even when SIGINT or SIGTERM comes during the exit."""
from __future__ import annotations

import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from robot_agent.node import ignore_stop_signals_while_exiting

ROOT = Path(__file__).resolve().parents[2]

# The agent's process in small: stop handlers as the command line installs them, the end of a run, then a teardown
# that is slow (as Zenoh's is) and runs after Python's finalization has put the default signal actions back.
CHILD = textwrap.dedent("""
    import os, signal, sys, threading, time
    sys.path.insert(0, {root!r})
    from robot_agent.node import ignore_stop_signals_while_exiting

    class SlowTeardown:
        def __del__(self, write=os.write, sleep=time.sleep):
            write(1, b"tearing down\\n")
            sleep(0.5)

    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    if sys.argv[1] == "ignore":
        ignore_stop_signals_while_exiting()
    teardown = SlowTeardown()
    sys.exit(0)
""").format(root=str(ROOT))


def _signalled_while_exiting(mode: str, sig: signal.Signals) -> int:
    child = subprocess.Popen([sys.executable, "-c", CHILD, mode], stdout=subprocess.PIPE, stdin=subprocess.DEVNULL)
    try:
        assert child.stdout.readline() == b"tearing down\n"
        child.send_signal(sig)
        return child.wait(10)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait(10)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_stop_signal_during_the_exit_does_not_kill_a_finished_agent(sig):
    assert _signalled_while_exiting("keep", sig) == -sig     # what happened before: killed by the signal
    assert _signalled_while_exiting("ignore", sig) == 0


def test_pythons_default_handlers_are_left_alone():
    before = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    ignore_stop_signals_while_exiting()
    assert {sig: signal.getsignal(sig) for sig in before} == before
