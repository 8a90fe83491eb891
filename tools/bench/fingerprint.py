"""Reference fingerprints: sha256 over every (key, payload) of seven in-process runs and one 500-robot run."""
from __future__ import annotations

import hashlib
import json
import sys
import time

from tools.bench.scaling import bench_scenario
from tools.run.inproc import default_agents, run_inproc

# name, robots, controller, seed, simulated seconds
RUNS = (("6-vc-s0", 6, "vc", 0, 600), ("6-vc-s1", 6, "vc", 1, 600), ("6-random-s0", 6, "random", 0, 600),
        ("6-random-s1", 6, "random", 1, 600), ("30-vc-s0", 30, "vc", 0, 200), ("100-vc-s0", 100, "vc", 0, 60),
        ("100-vc-s1", 100, "vc", 1, 60), ("500-vc-s0", 500, "vc", 0, 6))


def fingerprint(robots: int, controller: str, seed: int, sim_seconds: float) -> str:
    """The first 16 hex digits of the sha256 over each published (key, length, payload) of one in-process run."""
    digest = hashlib.sha256()

    def sink(key: str, payload: bytes) -> None:
        digest.update(key.encode())
        digest.update(len(payload).to_bytes(4, "little"))
        digest.update(payload)

    run_inproc(bench_scenario(robots), default_agents(robots, controller, seed), seed, sim_seconds, sink=sink)
    return digest.hexdigest()[:16]


def numpy_kernels() -> str:
    """Which of numpy's compiled variants this machine runs for the float64 functions of the sensors: an AVX-512
    machine runs other kernels than an AVX2 one, and the last bits of the readings, so the hashes, can differ."""
    from numpy.lib.introspect import opt_func_info

    found = opt_func_info(func_name="^(sin|cos|arctan2)$", signature="float64")
    return ", ".join(f"{name} {kernel['current']}" for name, signatures in sorted(found.items())
                     for kernel in signatures.values())


def main(names: list[str]) -> int:
    """Print numpy's kernels, `name hash seconds` for each run (all, or those named), then the hashes as one JSON
    line."""
    unknown = set(names) - {run[0] for run in RUNS}
    if unknown:
        print(f"fingerprint: unknown run {', '.join(sorted(unknown))}; the runs are "
              f"{', '.join(run[0] for run in RUNS)}", file=sys.stderr)
        return 2
    print(f"numpy kernels: {numpy_kernels()}", flush=True)
    out = {}
    for name, robots, controller, seed, seconds in RUNS:
        if names and name not in names:
            continue
        started = time.time()
        out[name] = fingerprint(robots, controller, seed, seconds)
        print(name, out[name], f"{time.time() - started:.1f}s", flush=True)
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
