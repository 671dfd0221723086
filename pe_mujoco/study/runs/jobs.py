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

A job may also carry its `kind` ("train qlbgfc in physics": jobs of a kind do the same work but
for the seed) and its `work`, counted from its configuration before it runs ({stage: units},
:mod:`pe_mujoco.study.pipeline.work`). While jobs run, :class:`Eta` says the time left from the
finished ones alone: each kind's measured wall seconds per unit of counted work, times the units
left, shared over the workers (in the progress bar's postfix, and in one `log` line per finished job).
"""
from __future__ import annotations

import importlib
import math
import os
import signal
import subprocess
import sys
import threading
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from multiprocessing import get_context
from pathlib import Path

from ...core import files as storage
from ...core.errors import ConfigError, Unavailable, UserError
from ...core.progress import progress_bar

BACKENDS = ("local", "ray")


@dataclass(frozen=True)
class Job:
    name: str                        # unique in a study: the job's folder
    function: str                    # "package.module:function", called as function(job_dir, **kwargs)
    kwargs: dict = field(default_factory=dict)
    fingerprint: str | None = None   # of the configuration it runs under; recorded in its result
    kind: str = ""                   # what it does, seed aside: jobs of one kind share a rate (see Eta)
    work: dict = field(default_factory=dict)    # {stage: units} counted from its configuration

    @property
    def units(self) -> int:
        """Its counted work, all stages together; 1 for a job that counts none (then the ETA of its
        kind is the mean wall time of the finished ones)."""
        return sum(self.work.values()) or 1


def format_duration(seconds: float) -> str:
    """"4.2 s", "45 s", "12 min 30 s", "1 h 40 min", "3 d 4 h": two units at most, rounded."""
    if not math.isfinite(seconds):
        return "unknown"
    seconds = max(0.0, seconds)
    if seconds < 60:
        return f"{seconds:.0f} s" if seconds >= 10 else f"{seconds:.1f} s"
    if seconds < 3600:
        minutes, rest = divmod(int(round(seconds / 10.0) * 10), 60)
        return f"{minutes} min" + (f" {rest} s" if rest else "")
    if seconds < 86400:
        hours, minutes = divmod(int(round(seconds / 600.0) * 10), 60)
        return f"{hours} h" + (f" {minutes} min" if minutes else "")
    days, hours = divmod(int(round(seconds / 3600.0)), 24)
    return f"{days} d" + (f" {hours} h" if hours else "")


class Eta:
    """The time left to `jobs` run `workers` at a time, from the finished ones alone (no calibration):

        left = sum over unfinished jobs of units x (wall s / units of the finished jobs of its kind)
               - what the busy workers did on the jobs in flight, (workers x elapsed - finished wall s),
        shared over min(workers, unfinished jobs); None while an unfinished job's kind has no finished job.
    """

    def __init__(self, jobs: list[Job], workers: int):
        self.jobs, self.workers = list(jobs), max(1, int(workers))
        self.wall_s: dict[str, float] = {}           # finished job name -> its wall seconds

    def finished(self, job: Job, wall_s: float) -> None:
        self.wall_s[job.name] = float(wall_s)

    def seconds_per_unit(self, kind: str) -> float | None:
        done = [job for job in self.jobs if job.kind == kind and job.name in self.wall_s]
        return sum(self.wall_s[job.name] for job in done) / sum(job.units for job in done) if done else None

    def remaining_s(self, elapsed_s: float) -> float | None:
        """Seconds left, `elapsed_s` after the jobs started; 0 when all are finished."""
        left = [job for job in self.jobs if job.name not in self.wall_s]
        if not left:
            return 0.0
        rates = [self.seconds_per_unit(job.kind) for job in left]
        if None in rates:
            return None
        in_flight = max(0.0, min(self.workers, len(self.jobs)) * elapsed_s - sum(self.wall_s.values()))
        return max(0.0, sum(r * job.units for r, job in zip(rates, left)) - in_flight) / min(self.workers, len(left))

    def text(self, elapsed_s: float) -> str:
        """"ETA 4 min 10 s", or what it waits for."""
        seconds = self.remaining_s(elapsed_s)
        if seconds is not None:
            return f"ETA {format_duration(seconds)}"
        waiting = next(job.kind for job in self.jobs if job.name not in self.wall_s
                       and self.seconds_per_unit(job.kind) is None)
        return f"ETA after the first {waiting or 'job'}"


def job_dir(out: Path, job: Job) -> Path:
    return Path(out) / "jobs" / job.name


def result_path(out: Path, job: Job) -> Path:
    return job_dir(out, job) / "result.json"


def is_done(out: Path, job: Job) -> bool:
    return result_path(out, job).is_file()


def execute(job: Job, out: str, *, write: bool = True) -> dict:
    """Run one job (in whatever process) and write its result file (unless not `write`: the Ray
    backend's driver writes it, so a job finishing after its driver died leaves no result); returns
    the result."""
    module, _, name = job.function.partition(":")
    function = getattr(importlib.import_module(module), name)
    folder = job_dir(Path(out), job)
    folder.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    result = function(folder, **job.kwargs)
    result = dict(result, job=job.name, wall_time_s=time.perf_counter() - start)
    if job.fingerprint is not None:
        result["fingerprint"] = job.fingerprint
    if write:
        storage.write_json(result_path(Path(out), job), result)
    return result


def execute_unwritten(job: Job, out: str) -> dict:
    """:func:`execute` without writing the result (a Ray task's body)."""
    return execute(job, out, write=False)


def read_result(out: Path, job: Job) -> dict:
    return storage.read_json(result_path(out, job))


def default_workers() -> int:
    return os.cpu_count() or 1


class JobMismatch(UserError, ValueError):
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
             submit=None, log=None) -> list[dict]:
    """Run the jobs not yet done (in parallel), then return every job's result, in order.

    submit: a backend other than the local pool (a callable taking the pending jobs, out and a
    function to call with each finished job and its result, returning when they are all done),
    e.g. the Ray backend. log: called with one line per finished job, its wall time and the ETA
    (:class:`Eta`), which the progress bar also shows.
    """
    out = Path(out)
    workers = default_workers() if workers is None else workers
    if not isinstance(workers, int) or isinstance(workers, bool) or workers < 1:
        raise ValueError(f"jobs must be >= 1, got {workers!r}")
    check_results(jobs, out)
    pending = [job for job in jobs if not is_done(out, job)]
    if pending:
        eta, start = Eta(pending, 1 if submit is None and len(pending) == 1 else workers), time.perf_counter()
        bar = progress_bar(None, desc=desc, quiet=quiet, total=len(pending))

        def on_finish(job: Job, result: dict) -> None:
            eta.finished(job, result["wall_time_s"])
            bar.update(1)
            bar.set_postfix_str(eta.text(time.perf_counter() - start))
            if log is not None:
                log(f"{desc}: {job.name} done in {format_duration(result['wall_time_s'])} "
                    f"({len(eta.wall_s)} of {len(pending)}); {eta.text(time.perf_counter() - start)}")
        try:
            if submit is not None:
                submit(pending, out, on_finish)
            elif workers == 1 or len(pending) == 1:
                for job in pending:
                    on_finish(job, execute(job, str(out)))
            else:
                with ProcessPoolExecutor(max_workers=min(workers, len(pending)), mp_context=get_context("spawn"),
                                         initializer=_worker_init, initargs=(os.getpid(),)) as pool:
                    futures = {pool.submit(execute, job, str(out)): job for job in pending}
                    waiting = set(futures)
                    while waiting:
                        done, waiting = wait(waiting, return_when=FIRST_COMPLETED)
                        for future in done:
                            on_finish(futures[future], future.result())     # re-raises a job's error here
        finally:
            bar.close()
    return [read_result(out, job) for job in jobs]


def check_backend(backend: str, address: str | None) -> None:
    if backend not in BACKENDS:
        raise ConfigError(f"backend must be one of {list(BACKENDS)}, got {backend!r}")
    if address is not None and backend != "ray":
        raise ConfigError("--address goes with --backend ray")


def ray_submitter(address: str | None, *, quiet: bool = True, desc: str = "jobs (ray)"):
    """A job backend that runs each job as a Ray task (a local Ray when address is None)."""
    def submit(pending: list[Job], out: Path, on_finish) -> None:
        try:
            import ray
        except ImportError:
            raise Unavailable('the ray backend needs Ray: pip install "pe-mujoco[ray]"') from None
        if not ray.is_initialized():
            ray.init(address=address, include_dashboard=False, log_to_driver=False, ignore_reinit_error=True)
            if address is None:
                watch_local_ray(ray)
        task = ray.remote(num_cpus=1)(execute_unwritten)
        jobs = {task.remote(job, str(out)): job for job in pending}
        waiting = list(jobs)
        while waiting:
            done, waiting = ray.wait(waiting, num_returns=1)
            for ref, result in zip(done, ray.get(done)):     # re-raises a job's error here
                storage.write_json(result_path(Path(out), jobs[ref]), result)    # by the driver, while it lives
                on_finish(jobs[ref], result)
    return submit


# A process of its own that outlives a killed driver by at most ~0.5 s, then kills the local Ray
# the driver started: its server processes and every process they started (the raylet's workers
# and agents, which rename themselves "ray::..."), tracked while the driver lives since an orphan
# loses its parent. Ray's own clean-up on a driver's exit does not run after a SIGKILL.
RAY_WATCHDOG = """
import os, signal, sys, time
driver, known = int(sys.argv[1]), {int(p) for p in sys.argv[2:]}

def children():
    found = {}
    for name in os.listdir("/proc"):
        if name.isdigit():
            try:
                with open(f"/proc/{name}/stat") as f:
                    found[int(name)] = int(f.read().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                pass
    return found

while True:
    parents = children()
    grew = True
    while grew:
        more = {pid for pid, parent in parents.items() if parent in known} - known
        known |= more
        grew = bool(more)
    try:
        os.kill(driver, 0)
    except ProcessLookupError:
        break
    except PermissionError:
        pass
    time.sleep(0.5)
for pid in known:
    try:
        os.kill(pid, signal.SIGKILL)
    except OSError:
        pass
"""


def watch_local_ray(ray) -> subprocess.Popen | None:
    """Start :data:`RAY_WATCHDOG` for the local Ray this driver just started (Linux; elsewhere None)."""
    if not Path("/proc").is_dir():
        return None
    try:
        node = ray._private.worker._global_node
        pids = [str(info.process.pid) for infos in node.all_processes.values() for info in infos]
    except AttributeError:                      # a Ray whose internals moved: no watchdog rather than a wrong one
        return None
    return subprocess.Popen([sys.executable, "-c", RAY_WATCHDOG, str(os.getpid()), *pids],
                            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)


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
