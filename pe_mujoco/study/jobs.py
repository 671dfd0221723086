"""Independent jobs whose results are files: run in parallel, interrupted, resumed.

A job is a function name and keyword arguments. Its result is `out/jobs/<name>/result.json`,
written atomically when the job finishes, so a rerun skips every finished job and an
interrupted run loses only the jobs in flight. Backends: `local` (a process pool on this
machine, or in-process with one worker) and `ray` (see :mod:`pe_mujoco.sweep`).
"""
from __future__ import annotations

import importlib
import os
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from multiprocessing import get_context
from pathlib import Path

from ..core import files as storage
from ..core.progress import progress_bar


@dataclass(frozen=True)
class Job:
    name: str                        # unique in a study: the job's folder
    function: str                    # "package.module:function", called as function(job_dir, **kwargs)
    kwargs: dict = field(default_factory=dict)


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
    storage.write_json(result_path(Path(out), job), result)
    return result


def read_result(out: Path, job: Job) -> dict:
    return storage.read_json(result_path(out, job))


def default_workers() -> int:
    return os.cpu_count() or 1


def run_jobs(jobs: list[Job], out: Path, *, workers: int | None = None, quiet: bool = True, desc: str = "jobs",
             submit=None) -> list[dict]:
    """Run the jobs not yet done (in parallel), then return every job's result, in order.

    submit: a backend other than the local pool (a callable taking the pending jobs and out and
    returning when they are all done), e.g. the Ray backend.
    """
    out = Path(out)
    pending = [job for job in jobs if not is_done(out, job)]
    workers = default_workers() if workers is None else workers
    if workers < 1:
        raise ValueError(f"jobs must be >= 1, got {workers}")
    if pending:
        if submit is not None:
            submit(pending, out)
        elif workers == 1 or len(pending) == 1:
            for job in progress_bar(pending, desc=desc, quiet=quiet):
                execute(job, str(out))
        else:
            with ProcessPoolExecutor(max_workers=min(workers, len(pending)), mp_context=get_context("spawn")) as pool:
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
