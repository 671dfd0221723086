"""`pe-mujoco sweep`: technique x mode x seed jobs on this machine or on a Ray cluster,
aggregated like `compare`.

    pe-mujoco sweep --seeds 8 --techniques qlbgfc,reward_ga --modes kinematic,physics --out runs/sweep
    pe-mujoco sweep ... --backend ray --address ray://head:10001

With Ray, every node needs pe-mujoco installed and the --out folder on a shared filesystem:
each job writes its files there, exactly as a local job does, so the results are identical
whichever backend ran them.
"""
from __future__ import annotations

from pathlib import Path

from . import compare, jobs
from ..core.config import MODES
from ..core.progress import progress_bar

BACKENDS = ("local", "ray")


def parse_list(name: str, text: str, allowed) -> list[str]:
    items = [item.strip() for item in text.split(",") if item.strip()]
    unknown = [item for item in items if item not in allowed]
    if not items or unknown:
        raise ValueError(f"{name} must be a comma-separated list of {list(allowed)}, got {text!r}")
    return list(dict.fromkeys(items))


def ray_submitter(address: str | None, *, quiet: bool = True):
    """A job backend that runs each job as a Ray task (a local Ray when address is None)."""
    def submit(pending: list[jobs.Job], out: Path) -> None:
        try:
            import ray
        except ImportError:
            raise RuntimeError('the ray backend needs Ray: pip install "pe-mujoco[ray]"') from None
        if not ray.is_initialized():
            ray.init(address=address, include_dashboard=False, log_to_driver=False, ignore_reinit_error=True)
        task = ray.remote(num_cpus=1)(jobs.execute)
        waiting = [task.remote(job, str(out)) for job in pending]
        bar = progress_bar(None, desc="sweep (ray)", quiet=quiet, total=len(waiting))
        try:
            while waiting:
                done, waiting = ray.wait(waiting, num_returns=1)
                ray.get(done)                        # re-raise a job's error here
                bar.update(len(done))
        finally:
            bar.close()
    return submit


def run(out: Path, *, seeds: int, techniques: list[str], modes: list[str], backend: str = "local",
        address: str | None = None, scale: str = "quick", workers: int | None = None, horizon_s: float = 60.0,
        overrides: dict | None = None, quiet: bool = True, resume: bool = True, log=print) -> dict:
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {list(BACKENDS)}, got {backend!r}")
    if address is not None and backend != "ray":
        raise ValueError("--address goes with --backend ray")
    submit = ray_submitter(address, quiet=quiet) if backend == "ray" else None
    try:
        return compare.run(out, seeds=seeds, scale=scale, workers=workers, horizon_s=horizon_s, overrides=overrides,
                           quiet=quiet, submit=submit, modes=tuple(modes), techniques=techniques, resume=resume, log=log)
    finally:
        if backend == "ray":
            import ray
            if ray.is_initialized() and address is None:
                ray.shutdown()


__all__ = ["BACKENDS", "MODES", "parse_list", "ray_submitter", "run"]
