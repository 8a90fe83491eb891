"""The one executor of trial batches: Dask distributed, on an embedded local cluster or a scheduler's workers.

`with Engine(jobs=N) as engine` runs trials on N single-threaded worker processes of this machine (a
`distributed.LocalCluster`, started with the first batch, no dashboard); `Engine(scheduler="tcp://HOST:8786")`
sends them to a cluster started with `dask scheduler` and `dask worker` (deploy/dask.md), connected to at once, so
an unreachable scheduler fails before anything runs. `engine.run(specs)` is one batch; a command opens one engine
and may run many batches on it.

Each task carries its spec and input files as data and comes back as the files the trial wrote
(tools/experiments/remote.py), so a trial's result depends on its spec alone, not on the worker or the order. The
scheduler gives a dead worker's trials to another worker (up to `distributed.scheduler.allowed-failures`, 3, deaths
per trial; then the trial fails).

While an engine is open, SIGINT (even when the shell started us with it ignored, as it does background jobs) and
SIGTERM raise KeyboardInterrupt: the batch's futures are cancelled and the local cluster is closed, its workers
killed after STOP_TIMEOUT_S; finished trials' files stay, and `--resume` carries on, an unfinished in-process trial
from its last snapshot (checkpoint.pkl in its directory, which a local cluster's workers write; a scheduler's
workers, which need not see this disk, keep none). The local workers ignore SIGINT (a terminal's Ctrl-C reaches
them too; this process decides), and each exits at once when this process dies, even by SIGKILL (Dask's
AsyncProcess watches a pipe from its parent). Trials already running on a remote cluster's workers run to their end
there; their results are dropped.
"""
from __future__ import annotations

import asyncio
import logging
import os
import signal
import threading
import traceback
import uuid
from pathlib import Path

from tools.errors import InputError
from tools.experiments.provenance import sources_sha256
from tools.experiments.remote import TrialFiles, pack, run_packed, unpack
from tools.experiments.trials import CHECKPOINT_FILE, ERROR_FILE, RESULT_FILE, TrialSpec, failure, finished_result

CONNECT_TIMEOUT_S = 5.0   # to reach a scheduler; an unreachable one is an InputError after this
STOP_TIMEOUT_S = 0.5      # a local worker still running a trial when the batch stops is killed after this


class Engine:
    """Dask distributed for batches of trials; a context manager (see the module docstring)."""

    def __init__(self, jobs: int | None = None, scheduler: str | None = None):
        self.scheduler = scheduler
        self.jobs = None if scheduler is not None else max(1, jobs or os.cpu_count() or 1)
        self._cluster = None
        self._client = None
        self._handlers: dict[int, object] = {}
        self._code = sources_sha256()   # every task carries it; a worker with other code refuses the trial

    def __enter__(self) -> Engine:
        self._catch_signals()
        try:
            if self.scheduler is not None:
                self._client = _connect(self.scheduler)
        except BaseException:
            self._restore_signals()
            raise
        return self

    def __exit__(self, kind, value, tb) -> None:
        try:
            self._close(interrupted=kind is not None and issubclass(kind, KeyboardInterrupt))
        finally:
            self._restore_signals()

    # ------------------------------------------------------------ a batch
    def run(self, specs: list[TrialSpec], desc: str = "trials", resume: bool = False) -> list[dict]:
        """Run the specs; their results in spec order.

        A failed trial comes back as {"spec", "error"}, its traceback also in its error.txt. With `resume`, a trial
        whose result.json exists is not run again (a stored spec that differs is ResumeMismatch). A progress bar
        goes to stderr.
        """
        from tools.run.progress import progress_bar

        results: list[dict | None] = [finished_result(s) if resume else None for s in specs]
        todo = [i for i, r in enumerate(results) if r is None]
        if todo:
            self.start()   # before the bar, so that its rate is the trials'
        with progress_bar(total=len(specs), initial=len(specs) - len(todo), desc=desc, unit="trial") as bar:
            def done(i: int, result: dict) -> None:
                results[i] = result
                bar.update(1)
                failed = sum(1 for r in results if r is not None and "error" in r)
                if failed:
                    bar.set_postfix_str(f"{failed} failed")

            if todo:
                self._run_todo(specs, todo, done, resume)
        return results   # type: ignore[return-value]

    def _run_todo(self, specs: list[TrialSpec], todo: list[int], done, resume: bool) -> None:
        from distributed import as_completed

        client = self.start()
        futures = {}
        for i in todo:
            spec = specs[i]
            # a trial run again is not done until it is; without --resume it starts from zero
            for stale in (RESULT_FILE, ERROR_FILE) + (() if resume else (CHECKPOINT_FILE,)):
                (Path(spec.out_dir) / stale).unlink(missing_ok=True)
            try:
                task = pack(spec, self._code, self._checkpoint(spec))
            except Exception:
                done(i, failure(spec, traceback.format_exc()))
                continue
            futures[client.submit(run_packed, task, key=_key(spec), pure=False)] = i
        try:
            for future in as_completed(futures, loop=client.loop):
                i = futures[future]
                done(i, _collect(specs[i], future))
        except BaseException as stop:   # Ctrl-C or SIGTERM: nothing more starts; __exit__ stops what runs
            if isinstance(stop, KeyboardInterrupt):   # a result in flight when it came is forgotten: expected
                _quiet_dask(logging.CRITICAL)
            client.cancel(list(futures), force=True)
            raise

    def _checkpoint(self, spec: TrialSpec) -> Path | None:
        """Where the trial keeps its snapshots: its own directory, which only a local cluster's workers see."""
        return Path(spec.out_dir) / CHECKPOINT_FILE if self.scheduler is None else None

    # ------------------------------------------------------------ the cluster
    def start(self):
        """Start the local cluster now (else the first batch does); the Dask client."""
        if self._client is None:
            self._cluster, self._client = _local_cluster(self.jobs)   # type: ignore[arg-type]
        return self._client

    def _close(self, interrupted: bool) -> None:
        client, cluster = self._client, self._cluster
        self._client = self._cluster = None
        try:
            if client is not None:
                client.close()
        finally:
            if cluster is not None:
                if interrupted:   # a worker in mid-trial would take Dask's 4 s grace period to stop
                    _quiet_dask(logging.CRITICAL)   # its complaints about the workers it kills are expected
                    cluster.sync(_kill_workers, list(cluster.workers.values()))
                cluster.close()

    def _catch_signals(self) -> None:
        if threading.current_thread() is not threading.main_thread():
            return   # signals reach only the main thread; a caller elsewhere stops the batch itself
        self._handlers = {signal.SIGINT: signal.signal(signal.SIGINT, signal.default_int_handler),
                          signal.SIGTERM: signal.signal(signal.SIGTERM, _interrupt)}

    def _restore_signals(self) -> None:
        for number, handler in self._handlers.items():
            signal.signal(number, handler)   # type: ignore[arg-type]
        self._handlers = {}


def _interrupt(signum, frame) -> None:
    raise KeyboardInterrupt(f"signal {signum}")


def _key(spec: TrialSpec) -> str:
    """A task's name on the scheduler (its dashboard, its logs): the trial's, made unique."""
    return f"trial {spec.experiment}/{spec.group}/{spec.trial}-{uuid.uuid4().hex[:8]}"


def _collect(spec: TrialSpec, future) -> dict:
    """A finished task's result, its files written back; a task that did not finish as a failure."""
    try:
        files: TrialFiles = future.result()
    except Exception as exc:   # e.g. KilledWorker: the trial took down more workers than allowed
        return failure(spec, f"the trial did not finish on the cluster: {type(exc).__name__}: {exc}\n")
    finally:
        future.release()
    try:
        return unpack(spec, files)
    except OSError:
        return failure(spec, traceback.format_exc())


# Without a dashboard nobody reads the workers' statistical profiler (a thread sampling the running trial's stack
# every 10 ms) or their fine-grained monitors: off, and slower, they cost about 2% of a core instead of 10% (an idle
# two-worker cluster, measured). Nannies hand this to every worker process they start, restarted ones too.
# And each worker runs this module's dask_setup when it starts (a Dask preload).
LOCAL_CONFIG = {"distributed.worker.profile.enabled": False, "distributed.admin.system-monitor.interval": "2s",
                "distributed.admin.tick.interval": "100ms", "distributed.worker.preload": [__name__]}


def dask_setup(worker) -> None:
    """A local worker ignores SIGINT: Ctrl-C reaches the terminal's whole process group, and the client alone
    decides (it stops the batch and kills the workers); a worker would die printing Dask's tracebacks."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _local_cluster(jobs: int):
    """An embedded LocalCluster of `jobs` single-threaded worker processes, and its client."""
    import dask
    from distributed import Client, LocalCluster

    _quiet_dask()
    # No dashboard, and the scheduler's bare HTTP server on a free loopback port, not 8787 (which another cluster
    # may hold: Dask then warns). memory_limit=0: no pausing or restarting workers at a share of this machine's
    # memory, as with plain processes. The worker processes log nothing below CRITICAL: their lines would land in
    # the progress bar (a worker being stopped mid-heartbeat logs a traceback), and whatever goes wrong with a
    # trial comes back to the client as its failure.
    with dask.config.set(LOCAL_CONFIG):
        cluster = LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True, dashboard_address=None,
                               scheduler_kwargs={"dashboard_address": "127.0.0.1:0"}, memory_limit=0,
                               silence_logs=logging.CRITICAL)
        try:
            return cluster, Client(cluster, set_as_default=False)
        except BaseException:
            cluster.close()
            raise


def _connect(address: str):
    from distributed import Client

    _quiet_dask()
    try:
        return Client(address, timeout=CONNECT_TIMEOUT_S, set_as_default=False)
    except Exception as exc:   # refused, timed out, or something that is no Dask scheduler answered
        reason = (str(exc).strip().splitlines() or [""])[0]
        raise InputError(f"cannot reach a Dask scheduler at {address} within {CONNECT_TIMEOUT_S:g} s "
                         f"({type(exc).__name__}{': ' + reason if reason else ''})") from None


def _quiet_dask(level: int = logging.WARNING) -> None:
    """Dask's INFO lines (every worker and client that comes and goes) only when the command line asked for INFO."""
    if logging.getLogger().getEffectiveLevel() >= logging.WARNING:
        logging.getLogger("distributed").setLevel(level)


async def _kill_workers(nannies) -> None:
    await asyncio.gather(*(nanny.close(timeout=STOP_TIMEOUT_S, reason="vchain: batch stopped") for nanny in nannies))
