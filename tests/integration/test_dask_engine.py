"""The engine with real processes: a worker of a `dask scheduler` + `dask worker` cluster killed with -9 in the
middle of a batch, and `vchain experiment` stopped by SIGTERM, SIGINT or SIGKILL to its parent process alone, or by
Ctrl-C (SIGINT to its process group)."""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from tools.experiments.engine import Engine
from tools.experiments.trials import TIMING_FILE, TrialSpec, failures, trial_seed
from world.protocol.session import free_port

from .conftest import vchain, vchain_argv, wait_until

pytestmark = pytest.mark.integration

DASK = Path(sys.executable).with_name("dask")
STOPPED_WITHIN_S = 10.0


def trial_files(root: Path) -> dict[str, bytes]:
    """The files a batch must reproduce byte for byte: all but timing.json (wall-clock seconds) and the report's."""
    kept = (".json", ".gz", ".csv")
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file() and p.suffix in kept and p.name not in (TIMING_FILE, "experiment.json", "aggregate.json")}


def results_in(root: Path) -> list[Path]:
    return list(root.rglob("result.json"))


# ---------------------------------------------------------------- a cluster of real `dask` processes
class DaskCluster:
    """`dask scheduler` and `dask worker`s on loopback and their own ports, each in its own process group."""

    def __init__(self, logs: Path):
        self.logs = logs
        port = free_port()
        self.address = f"tcp://127.0.0.1:{port}"
        self.processes: list[subprocess.Popen] = []
        self.scheduler = self._start("scheduler", "scheduler", "--host", "127.0.0.1", "--port", str(port),
                                     "--no-dashboard")

    def add_worker(self, name: str) -> subprocess.Popen:
        return self._start(name, "worker", self.address, "--nworkers", "1", "--nthreads", "1", "--no-dashboard",
                           "--name", name)

    def _start(self, name: str, *args: str) -> subprocess.Popen:
        log = open(self.logs / f"{name}.log", "wb")
        process = subprocess.Popen([str(DASK), *args], stdout=log, stderr=subprocess.STDOUT,
                                   stdin=subprocess.DEVNULL, start_new_session=True)
        log.close()
        self.processes.append(process)
        return process

    def kill(self, process: subprocess.Popen) -> None:
        """SIGKILL to the process group: a `dask worker` is a nanny and the worker process it restarts."""
        os.killpg(process.pid, signal.SIGKILL)
        process.wait(10)

    def close(self) -> None:
        for process in reversed(self.processes):
            if process.poll() is None:
                os.killpg(process.pid, signal.SIGTERM)
        for process in self.processes:
            try:
                process.wait(10)
            except subprocess.TimeoutExpired:
                os.killpg(process.pid, signal.SIGKILL)
                process.wait(10)


@pytest.fixture
def cluster(tmp_path):
    logs = tmp_path / "logs"
    logs.mkdir()
    c = DaskCluster(logs)
    yield c
    c.close()


def batch(out: Path, scenario: Path) -> list[TrialSpec]:
    """Four learning trials of six robots, a few seconds each, with a scenario file the workers get as text."""
    ids = tuple(f"r{i}" for i in range(6))
    return [TrialSpec(experiment="kill", group="vc", trial=i, seed=trial_seed(0, "kill:vc", i), robot_ids=ids,
                      controller="vc", sim_seconds=300.0, stable_start=60.0, out_dir=out / f"trial-{i:03d}",
                      bin_s=60.0, scenario=scenario) for i in range(4)]


def test_a_worker_killed_mid_batch_loses_nothing(cluster, tmp_path):
    from distributed import Client

    scenario = tmp_path / "world.toml"
    scenario.write_text("[referee]\ncircuit_values = [17.0, 14.0]\n")
    out = tmp_path / "out"
    specs = batch(out, scenario)
    with Engine(jobs=2) as local:   # the reference: the same seeds on the local cluster
        assert not failures(local.run(specs, desc="local"))
    reference = trial_files(out)
    shutil.rmtree(out)

    workers = {name: cluster.add_worker(name) for name in ("w1", "w2")}
    monitor = Client(cluster.address, timeout=30, set_as_default=False)
    try:
        monitor.wait_for_workers(2, timeout=60)
        group_of = {addr: next(p for p in workers.values() if p.pid == os.getpgid(pid))
                    for addr, pid in monitor.run(os.getpid).items()}
        results: list = []
        runner = threading.Thread(target=lambda: results.extend(_run_remote(cluster.address, specs)))
        runner.start()
        busy = wait_until(lambda: results_in(out) and [a for a, keys in monitor.processing().items() if keys],
                          120, "a finished trial while a worker runs another")
        finished_at_kill = len(results_in(out))
        cluster.kill(group_of[busy[0]])
        runner.join(180)
        assert not runner.is_alive(), "the batch did not finish after a worker was killed"
        assert finished_at_kill < len(specs)
        assert len(monitor.scheduler_info()["workers"]) == 1   # the killed worker stayed dead: its trial moved
    finally:
        monitor.close()
    assert len(results) == len(specs) and not failures(results), failures(results)
    assert trial_files(out) == reference


def _run_remote(address: str, specs: list[TrialSpec]) -> list[dict]:
    with Engine(scheduler=address) as engine:
        return engine.run(specs, desc="cluster")


# ---------------------------------------------------------------- stopping `vchain experiment`
EXPERIMENT = ("experiment", "initial", "--trials", "2", "--jobs", "2", "--time-scale", "0.01", "--seed", "3")


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    """An uninterrupted run's files, made in the directory the stopped runs use (result.json records it)."""
    root = tmp_path_factory.mktemp("stop")
    vchain(*EXPERIMENT, "--out", root / "out", check=True, timeout=300)
    (root / "out").rename(root / "reference")
    return root / "out", trial_files(root / "reference")


def start_batch(out: Path, terminal: bool = False) -> subprocess.Popen:
    """The batch as a shell starts a background job, with SIGINT ignored (Python then installs no handler); or,
    `terminal`, as the foreground job of a terminal, in a process group of its own that Ctrl-C signals."""
    if terminal:
        options: dict = {"start_new_session": True}
    else:
        options = {"preexec_fn": lambda: signal.signal(signal.SIGINT, signal.SIG_IGN)}
    return subprocess.Popen(vchain_argv(*EXPERIMENT, "--out", out), stdin=subprocess.DEVNULL,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, **options)


def children(pid: int) -> set[int]:
    return {int(c) for task in Path(f"/proc/{pid}/task").iterdir() for c in (task / "children").read_text().split()}


def running(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] not in ("Z", "X")
    except FileNotFoundError:
        return False


def first_result_then_workers(batch_process: subprocess.Popen, out: Path) -> set[int]:
    wait_until(lambda: results_in(out) or batch_process.poll() is not None, 120, "the first result.json")
    assert batch_process.poll() is None, batch_process.stderr.read().decode()[-2000:]
    workers = children(batch_process.pid)
    assert len(workers) >= 2, workers   # two worker processes (and multiprocessing's resource tracker)
    return workers


@pytest.mark.parametrize("sig, terminal", [(signal.SIGTERM, False), (signal.SIGINT, False), (signal.SIGINT, True)],
                         ids=["SIGTERM to the parent", "SIGINT to the parent", "Ctrl-C: SIGINT to the group"])
def test_a_signal_stops_the_batch_and_resume_finishes_it(uninterrupted, sig, terminal):
    out, reference = uninterrupted
    shutil.rmtree(out, ignore_errors=True)
    batch_process = start_batch(out, terminal)
    workers = first_result_then_workers(batch_process, out)
    sent = time.monotonic()
    if terminal:   # the workers get it too: they must leave the stopping to the parent, without tracebacks
        os.killpg(batch_process.pid, sig)
    else:
        batch_process.send_signal(sig)
    try:
        status = batch_process.wait(STOPPED_WITHIN_S)
    except subprocess.TimeoutExpired:
        batch_process.kill()
        raise AssertionError(f"still running {STOPPED_WITHIN_S} s after {sig.name}") from None
    stderr = batch_process.stderr.read().decode()
    assert status == 130 and "interrupted; finished trials are kept" in stderr, stderr[-2000:]
    assert "Traceback" not in stderr and " ERROR " not in stderr, stderr[-3000:]
    wait_until(lambda: not any(running(w) for w in workers), 5, "the worker processes to exit")
    assert len(results_in(out)) < 4, f"the batch finished within {time.monotonic() - sent:.1f} s of the signal"
    vchain(*EXPERIMENT, "--out", out, "--resume", check=True, timeout=300)
    assert trial_files(out) == reference


def test_a_parent_killed_with_sigkill_leaves_no_worker_running(tmp_path):
    batch_process = start_batch(tmp_path / "out")
    workers = first_result_then_workers(batch_process, tmp_path / "out")
    batch_process.kill()
    batch_process.wait(10)
    wait_until(lambda: not any(running(w) for w in workers), 5, "the orphaned worker processes to exit")
