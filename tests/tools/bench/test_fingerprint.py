"""The reference fingerprints: a run's hash is a function of its seed, and unknown run names are refused."""
from __future__ import annotations

from tools.bench import fingerprint


def test_the_same_seed_gives_the_same_hash_and_another_seed_another():
    first = fingerprint.fingerprint(6, "vc", 0, 20.0)
    assert fingerprint.fingerprint(6, "vc", 0, 20.0) == first and len(first) == 16
    assert fingerprint.fingerprint(6, "vc", 1, 20.0) != first


def test_unknown_run_names_are_refused(capsys):
    assert fingerprint.main(["6-vc-s0", "7-vc-s9"]) == 2
    assert "7-vc-s9" in capsys.readouterr().err
