"""The reference fingerprints: a run's hash is a function of its seed, and unknown run names are refused."""
from __future__ import annotations

import json

from tools.bench import fingerprint


def test_the_same_seed_gives_the_same_hash_and_another_seed_another():
    first = fingerprint.fingerprint(6, "vc", 0, 20.0)
    assert fingerprint.fingerprint(6, "vc", 0, 20.0) == first and len(first) == 16
    assert fingerprint.fingerprint(6, "vc", 1, 20.0) != first


def test_unknown_run_names_are_refused(capsys):
    assert fingerprint.main(["6-vc-s0", "7-vc-s9"]) == 2
    assert "7-vc-s9" in capsys.readouterr().err


def test_the_output_names_numpys_kernels_for_the_sensors_functions_before_the_hashes(capsys, monkeypatch):
    monkeypatch.setattr(fingerprint, "RUNS", (("tiny", 2, "vc", 0, 2),))
    assert fingerprint.main([]) == 0
    first, run, hashes = capsys.readouterr().out.splitlines()
    assert first.startswith("numpy kernels: ") and all(f"{name} " in first for name in ("arctan2", "cos", "sin"))
    assert run.split()[:2] == ["tiny", fingerprint.fingerprint(2, "vc", 0, 2)]
    assert json.loads(hashes) == {"tiny": run.split()[1]}
