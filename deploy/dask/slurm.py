"""A Dask cluster on SLURM for `vchain experiment|calibrate --scheduler`: single-threaded workers as batch jobs.

Needs vchain installed with the cluster extra (`pip install -e '.[cluster]'`, dask-jobqueue) on the login node, and
the same vchain version in a Python the compute nodes can run (--python). Run it on the login node and keep it
running while the batch runs: the scheduler lives in this process. It prints the address to pass to --scheduler;
Ctrl-C or SIGTERM cancels the jobs. See deploy/dask.md.

    python deploy/dask/slurm.py --jobs 4 --cores 16 --memory 16GB --walltime 08:00:00 --account lab
    python deploy/dask/slurm.py --dry-run ...      # print the sbatch script it would submit, and exit
"""
from __future__ import annotations

import argparse
import signal
import sys
import threading


# What vchain's local cluster turns off too (tools/experiments/engine.py LOCAL_CONFIG): the workers' profiler and
# fine-grained monitors, which only a dashboard reads.
WORKER_ENV = ("DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED=False", "DASK_DISTRIBUTED__ADMIN__TICK__INTERVAL=100ms",
              "DASK_DISTRIBUTED__ADMIN__SYSTEM_MONITOR__INTERVAL=2s")


def parse(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=int, default=1, help="SLURM jobs to submit (default: %(default)s)")
    parser.add_argument("--cores", type=int, default=8,
                        help="cores per job, one single-threaded worker process each (default: %(default)s)")
    parser.add_argument("--memory", default="8GB", help="memory per job, shared by its workers; one running a "
                        "trial takes about 0.3 GB (default: %(default)s)")
    parser.add_argument("--walltime", default="08:00:00", help="per job (default: %(default)s)")
    parser.add_argument("--queue", default=None, help="the partition (#SBATCH -p)")
    parser.add_argument("--account", default=None, help="the account (#SBATCH -A)")
    parser.add_argument("--interface", default=None,
                        help="network interface on which the compute nodes reach this host, e.g. ib0 or eth0")
    parser.add_argument("--port", type=int, default=8786, help="the scheduler's port (default: %(default)s)")
    parser.add_argument("--python", default=sys.executable,
                        help="the Python with vchain installed, as the compute nodes see it (default: this one)")
    parser.add_argument("--dry-run", action="store_true", help="print the job script and exit")
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    from dask_jobqueue import SLURMCluster

    args = parse(argv)
    # processes == cores: every worker process has one thread, as `dask worker --nthreads 1` and vchain's local
    # cluster; a trial is single-threaded Python, and two in one process would share its interpreter lock.
    cluster = SLURMCluster(cores=args.cores, processes=args.cores, memory=args.memory, walltime=args.walltime,
                           queue=args.queue, account=args.account, interface=args.interface, python=args.python,
                           job_script_prologue=[f"export {v}" for v in WORKER_ENV],
                           scheduler_options={"port": 0 if args.dry_run else args.port})
    try:
        if args.dry_run:
            print(cluster.job_script())
            return 0
        cluster.scale(jobs=args.jobs)
        print(f"scheduler: {cluster.scheduler_address}", flush=True)
        print(f"vchain experiment all --scheduler {cluster.scheduler_address} ...   (Ctrl-C here cancels the jobs)",
              file=sys.stderr, flush=True)
        stop = threading.Event()
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: stop.set())
        stop.wait()
        return 0
    finally:
        cluster.close()


if __name__ == "__main__":
    sys.exit(main())
