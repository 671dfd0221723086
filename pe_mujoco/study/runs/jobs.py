"""Independent jobs whose results are files: run in parallel, interrupted, resumed.

A job is a function name and keyword arguments. Its result is `out/jobs/<name>/result.json`,
written atomically when the job finishes, so a rerun skips every finished job and an
interrupted run loses only the jobs in flight. Backends (:func:`submitter`): `local` (a process
pool on this machine, or in-process with one worker) and `ray` (each job a Ray task, on a
cluster at `address` or on a local Ray started for the run). With Ray, every node needs
pe-mujoco installed and `out` on a shared filesystem: each job writes its files there, as a
local job does, so the results are identical whichever backend ran them.

A job may carry a `fingerprint` of the configuration it runs under; its result file records it,
and :func:`check_results` (called by run_jobs before any work) refuses a finished job whose
fingerprint differs (a copied job folder, another --horizon...) with a :class:`JobMismatch`.

The result file is written last, atomically, after everything else the job writes: a job that
dies part way has no result and is rerun. Local pool workers die with their parent: each one
asks the kernel for SIGKILL when the parent goes (PR_SET_PDEATHSIG, Linux) and also watches its
parent's pid, so a SIGKILLed `compare` leaves no worker running on, writing jobs.
"""
from __future__ import annotations

import importlib
import os
import signal
import sys
import threading
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from multiprocessing import get_context
from pathlib import Path

from ...core import files as storage
from ...core.progress import progress_bar

BACKENDS = ("local", "ray")


@dataclass(frozen=True)
class Job:
    name: str                        # unique in a study: the job's folder
    function: str                    # "package.module:function", called as function(job_dir, **kwargs)
    kwargs: dict = field(default_factory=dict)
    fingerprint: str | None = None   # of the configuration it runs under; recorded in its result


def job_dir(out: Path, job: Job) -> Path:
    return Path(out) / "jobs" / job.name


def result_path(out: Path, job: Job) -> Path:
    return job_dir(out, job) / "result.json"


def is_done(out: Path, job: Job) -> bool:
    return result_path(out, job).is_file()


def execute(job: Job, out: str) -> dict:
    """Run one job (in whatever process) and write its result file; returns the result."""
    module, _, name = job.function.partition(":")
    function = getattr(importlib.import_module(module), name)
    folder = job_dir(Path(out), job)
    folder.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    result = function(folder, **job.kwargs)
    result = dict(result, job=job.name, wall_time_s=time.perf_counter() - start)
    if job.fingerprint is not None:
        result["fingerprint"] = job.fingerprint
    storage.write_json(result_path(Path(out), job), result)
    return result


def read_result(out: Path, job: Job) -> dict:
    return storage.read_json(result_path(out, job))


def default_workers() -> int:
    return os.cpu_count() or 1


class JobMismatch(ValueError):
    """A finished job in the output folder was made under another configuration."""


def check_results(jobs: list[Job], out: Path) -> None:
    """Every finished job among `jobs` was made under the job's fingerprint (jobs without one are
    not checked): else JobMismatch naming the first few that were not."""
    wrong = []
    for job in jobs:
        if job.fingerprint is None or not is_done(out, job):
            continue
        found = read_result(out, job).get("fingerprint")
        if found != job.fingerprint:
            wrong.append(job.name)
    if wrong:
        names = ", ".join(wrong[:3]) + (f" and {len(wrong) - 3} more" if len(wrong) > 3 else "")
        raise JobMismatch(f"finished job(s) {names} in {Path(out) / 'jobs'} were made under another configuration; "
                          "resume with the settings they were made with, or start over without --resume")


PR_SET_PDEATHSIG = 1


def _watch_parent(parent: int) -> None:
    while True:
        if os.getppid() != parent:
            os._exit(1)
        time.sleep(0.5)


def _worker_init(parent: int) -> None:
    """Pool-worker initializer: die with the parent (see the module doc)."""
    if sys.platform.startswith("linux"):
        try:
            import ctypes
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent:                       # the parent died before the prctl
        os._exit(1)
    threading.Thread(target=_watch_parent, args=(parent,), name="parent-watchdog", daemon=True).start()


def run_jobs(jobs: list[Job], out: Path, *, workers: int | None = None, quiet: bool = True, desc: str = "jobs",
             submit=None) -> list[dict]:
    """Run the jobs not yet done (in parallel), then return every job's result, in order.

    submit: a backend other than the local pool (a callable taking the pending jobs and out and
    returning when they are all done), e.g. the Ray backend.
    """
    out = Path(out)
    workers = default_workers() if workers is None else workers
    if not isinstance(workers, int) or isinstance(workers, bool) or workers < 1:
        raise ValueError(f"jobs must be >= 1, got {workers!r}")
    check_results(jobs, out)
    pending = [job for job in jobs if not is_done(out, job)]
    if pending:
        if submit is not None:
            submit(pending, out)
        elif workers == 1 or len(pending) == 1:
            for job in progress_bar(pending, desc=desc, quiet=quiet):
                execute(job, str(out))
        else:
            with ProcessPoolExecutor(max_workers=min(workers, len(pending)), mp_context=get_context("spawn"),
                                     initializer=_worker_init, initargs=(os.getpid(),)) as pool:
                futures = {pool.submit(execute, job, str(out)) for job in pending}
                bar = progress_bar(None, desc=desc, quiet=quiet, total=len(pending))
                try:
                    while futures:
                        done, futures = wait(futures, return_when=FIRST_COMPLETED)
                        for future in done:
                            future.result()          # re-raise a job's error here
                            bar.update(1)
                finally:
                    bar.close()
    return [read_result(out, job) for job in jobs]


def check_backend(backend: str, address: str | None) -> None:
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {list(BACKENDS)}, got {backend!r}")
    if address is not None and backend != "ray":
        raise ValueError("--address goes with --backend ray")


def ray_submitter(address: str | None, *, quiet: bool = True, desc: str = "jobs (ray)"):
    """A job backend that runs each job as a Ray task (a local Ray when address is None)."""
    def submit(pending: list[Job], out: Path) -> None:
        try:
            import ray
        except ImportError:
            raise RuntimeError('the ray backend needs Ray: pip install "pe-mujoco[ray]"') from None
        if not ray.is_initialized():
            ray.init(address=address, include_dashboard=False, log_to_driver=False, ignore_reinit_error=True)
        task = ray.remote(num_cpus=1)(execute)
        waiting = [task.remote(job, str(out)) for job in pending]
        bar = progress_bar(None, desc=desc, quiet=quiet, total=len(waiting))
        try:
            while waiting:
                done, waiting = ray.wait(waiting, num_returns=1)
                ray.get(done)                        # re-raise a job's error here
                bar.update(len(done))
        finally:
            bar.close()
    return submit


def submitter(backend: str, address: str | None = None, *, quiet: bool = True):
    """run_jobs' `submit` for a backend: None (the local pool) or the Ray submitter."""
    check_backend(backend, address)
    return ray_submitter(address, quiet=quiet) if backend == "ray" else None


def shutdown(backend: str, address: str | None = None) -> None:
    """Stop the local Ray a `ray` backend without address started."""
    if backend == "ray" and address is None:
        try:
            import ray
        except ImportError:                 # never started: the submitter already said Ray is missing
            return
        if ray.is_initialized():
            ray.shutdown()
