"""Lockstep across a delaying, lossy link between two hosts records the same bytes as an in-process run of the seed.

Root only (network namespaces, TUN devices; tools/bench/netem.py emulates the link, since this kernel has no netem
qdisc); otherwise skipped. The 50 ms and 5% loss runs take longer and need VCHAIN_NETEM_LONG=1.
"""
from __future__ import annotations

import os

import pytest

from tools.bench.netem import Hosts, Impairment, run_lockstep, ticks_per_second
from tools.recording.reader import read_recording
from world import protocol as wire

from .conftest import vchain
from .test_netns import created

pytestmark = pytest.mark.integration

ROBOTS, SEED, SIM_SECONDS = 3, 5, 10
LONG = pytest.mark.skipif(not os.environ.get("VCHAIN_NETEM_LONG"), reason="set VCHAIN_NETEM_LONG=1 to run")


@pytest.fixture(scope="module")
def link():
    with created(Hosts(), None if os.path.exists("/dev/net/tun") else "needs /dev/net/tun") as hosts:
        yield hosts


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> dict[str, list[bytes]]:
    """The same seed in one process: what every run over the link must record."""
    out = tmp_path_factory.mktemp("inproc")
    vchain("run", "--transport", "inproc", "--robots", ROBOTS, "--seed", SEED, "--sim-seconds", SIM_SECONDS,
           "--namespace", "netem", "--out", out, check=True, timeout=300)
    (run_dir,) = out.iterdir()
    return _payloads(run_dir / "run.mcap")


def _payloads(recording) -> dict[str, list[bytes]]:
    """The run's own messages by key, but progress (it carries wall-clock time)."""
    progress = wire.Keys("netem").progress
    out: dict[str, list[bytes]] = {}
    for topic, _, payload in read_recording(recording):
        if topic.startswith("netem/") and topic != progress:
            out.setdefault(topic, []).append(payload)
    return out


@pytest.mark.parametrize("impairment", [
    Impairment(delay_ms=5, jitter_ms=2),
    pytest.param(Impairment(delay_ms=50), marks=LONG),
    Impairment(loss=0.01),
    pytest.param(Impairment(loss=0.05), marks=LONG),
], ids=str)
def test_lockstep_over_a_bad_link_is_bit_identical_to_in_process(link, reference, tmp_path, impairment):
    link.impair(impairment, seed=SEED)
    recording = run_lockstep(link, tmp_path, ROBOTS, SEED, SIM_SECONDS)
    recorded = _payloads(recording)
    print(f"{impairment}: {ticks_per_second(recording, 'netem'):.1f} ticks/s, "
          f"{sum(map(len, recorded.values()))} messages")
    assert recorded.keys() == reference.keys()
    for key in reference:
        assert recorded[key] == reference[key], f"{key} differs from the in-process run ({impairment})"
    assert len(recorded[wire.Keys("netem").obs("r2")]) == SIM_SECONDS * 10 + 1
