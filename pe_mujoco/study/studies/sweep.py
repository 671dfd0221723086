"""`pe-mujoco sweep` is `pe-mujoco compare` under another name (kept for its users): technique x
mode x seed jobs on this machine or on a Ray cluster, aggregated by the one study runner,
:func:`pe_mujoco.study.studies.compare.run`.

    pe-mujoco sweep --seeds 8 --techniques qlbgfc,reward_ga --modes kinematic,physics --out runs/sweep
    pe-mujoco sweep ... --backend ray --address ray://head:10001
    pe-mujoco sweep ... --dry-run       # the estimated time (pe_mujoco.study.bench.estimate); nothing is run or written
"""
from __future__ import annotations

from ..runs.jobs import BACKENDS, ray_submitter
from .compare import dry_run, run

__all__ = ["BACKENDS", "dry_run", "ray_submitter", "run"]
