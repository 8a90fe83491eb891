"""What code a trial ran: the sources that decide its outcome, their hash, and the git commit."""
from __future__ import annotations

import functools
import hashlib
import subprocess
from pathlib import Path

# What decides a trial's outcome: the simulator, the agents, the code that builds and runs trials, and the code
# that turns a trial into its result.json (the analysis and the allocation tables it calls, and the recorder's
# reader for trials over Zenoh). Reports, figures and the command line are left out, so editing them does not mark
# the phases of a batch as mixed.
TRIAL_SOURCES = ("world", "robot_agent", "tools/run/inproc.py", "tools/run/distraction.py",
                 "tools/experiments/trials.py", "tools/experiments/remote.py", "tools/experiments/engine.py",
                 "tools/experiments/experiments.py", "tools/experiments/calibrate.py", "tools/analysis/states.py",
                 "tools/experiments/allocation.py", "tools/recording/reader.py", "tools/recording/recorder.py")
ROOT = Path(__file__).resolve().parents[2]


def sources_sha256(root: Path | None = None) -> str:
    """A hash of TRIAL_SOURCES under root (the project's), the same on every host that installed this version."""
    root = root or ROOT
    digest = hashlib.sha256()
    files = [p for name in TRIAL_SOURCES for p in ([root / name] if name.endswith(".py") else (root / name).rglob("*"))]
    for path in sorted(p for p in files if p.suffix in (".py", ".toml") and p.is_file()):
        digest.update(str(path.relative_to(root)).encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


@functools.cache
def own_sources_sha256() -> str:
    """sources_sha256() of this process's install, computed once (a worker checks every task against it)."""
    return sources_sha256()


def code_fingerprint(root: Path | None = None) -> dict:
    """The git commit and a hash of the sources a trial runs (TRIAL_SOURCES), so mixed code versions show."""
    root = root or ROOT
    try:
        commit = subprocess.run(["git", "-C", str(root), "describe", "--always", "--dirty"], capture_output=True,
                                text=True, timeout=10).stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        commit = None
    return {"git": commit, "sources_sha256": sources_sha256(root)}
