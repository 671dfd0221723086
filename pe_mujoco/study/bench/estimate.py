"""How long a study (`pe-mujoco compare` / `sweep`, `pe-mujoco teams`) will take, said before it starts.

    estimate = study_estimate(compare.plan(out, ...))   # measures its rates here first (seconds)
    estimate = study_estimate(teams.plan(out, ...))     # the same for the team-size study
    estimate.line()     # "estimated 4 min 10 s for 6 jobs (4 training, 2 evaluation), 2 at a time on ..."
    estimate.lines()    # that line, then each kind of job: its counted work, its rates and its time

The work is the jobs' own: each job counts it from its configuration (`Job.work`, {stage: units};
:mod:`pe_mujoco.study.pipeline.work`, :func:`pe_mujoco.study.studies.compare.eval_work` and
:func:`pe_mujoco.study.studies.teams.eval_work`). The
rates come from :func:`calibrate`: one tiny run of each kind of job ("train qlbgfc in physics",
"evaluate in kinematic"), the job's own function on its own configuration with the counts cut
(TINY, populations cut to TINY_POPULATION, the evaluation horizon to TINY_EVAL_PLAYS, a team
study's held-out starts to TINY_STARTS), in a temporary study; each stage's seconds (the driver's `learning_time_s`; an evaluation: its wall
time) over its counted units is that kind's rate for that stage. The tiny run's games end at
capture as a real run's do, so the rates include it, for barely trained controllers (their
warnings, a diverged world's included, are not shown). A first pass
at 2 plays a game loads the compiled kernels and is not counted.

A job's estimate is its units times its kind's rates. Jobs run `workers` at a time in order,
training before evaluation, each to the first worker free (:func:`makespan`), slowed in
proportion when more threads run than there are cores (:func:`phase_seconds`); WORKER_START_S
per phase starts a pool's processes and REPORT_S writes the report. On Ray, `workers` at a time.

The MuJoCo floor: each physics job's estimate times the share of its tiny run spent inside
MuJoCo's own calls (:class:`pe_mujoco.core.physics.StepCount`), spread over every core: what no
schedule and no Python can undercut on this machine with this model.

While a study runs, the job runner's ETA (:class:`pe_mujoco.study.runs.jobs.Eta`) replaces this
with the measured seconds per unit of the finished jobs.
"""
from __future__ import annotations

import dataclasses
import heapq
import importlib
import logging
import os
import tempfile
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

from ...core.config import RunConfig, with_overrides
from ..runs import jobs as job_runner
from ..runs.jobs import format_duration

GAS = ("stage1", "stage2", "reward_ga")
TINY = {"qlambda.episodes": 2, **{f"{ga}.{name}": value for ga in GAS
                                  for name, value in (("iterations", 1), ("candidates", 2), ("validation_starts", 2))}}
TINY_POPULATION, TINY_EVAL_PLAYS, TINY_STARTS = 20, 30, 4   # at most, in the tiny runs
WARM_UP = {"qlambda.max_plays": 2, "eval_plays": 2, **{f"{ga}.plays": 2 for ga in GAS}}
WORKER_START_S, REPORT_S = 2.0, 3.0                    # measured on a 2-core machine


def tiny_config(config: dict, extra: dict | None = None) -> dict:
    """The configuration of a job's tiny run (see the module doc), as a job's config dict."""
    full = RunConfig.from_dict(config)
    caps = {f"{ga}.population": min(getattr(full, ga).population, TINY_POPULATION) for ga in GAS}
    return with_overrides(full, {**TINY, **caps, "eval_plays": min(full.eval_plays, TINY_EVAL_PLAYS), **(extra or {})}).to_dict()


@dataclass
class Rates:
    """Measured by :func:`calibrate`: per kind of job, seconds per counted unit of each stage, and
    the share of its time spent inside MuJoCo's calls."""

    seconds_per_unit: dict = field(default_factory=dict)    # kind -> {stage: s per unit}
    mujoco_share: dict = field(default_factory=dict)        # kind -> fraction of its wall time
    seconds: float = 0.0                                    # the calibration took


def calibrate(jobs: list, *, threads: int = 1) -> Rates:
    """Rates for every kind among `jobs` (compare's jobs, training first): a tiny run of the first
    job of each kind, on `threads` threads (numba's and MuJoCo's), after an uncounted warm-up pass."""
    import numba

    from ...core.physics import StepCount
    start, rates = time.perf_counter(), Rates()
    firsts: dict = {}
    for job in jobs:
        firsts.setdefault(job.kind, job)
    before = numba.get_num_threads()
    numba.set_num_threads(max(1, min(threads, numba.config.NUMBA_NUM_THREADS)))
    absl_level = logging.getLogger("absl").level
    logging.getLogger("absl").setLevel(logging.ERROR)        # a barely trained car's diverged world says so
    try:
        with tempfile.TemporaryDirectory() as folder, warnings.catch_warnings():
            warnings.simplefilter("ignore")
            for extra, study in ((WARM_UP, Path(folder, "warm_up")), (None, Path(folder, "timed"))):
                for job in firsts.values():
                    kwargs = {**job.kwargs, "config": tiny_config(job.kwargs["config"], extra)}
                    if "study" in kwargs:
                        kwargs["study"] = str(study)
                    if "starts" in kwargs:                      # a team study's held-out starts
                        kwargs["starts"] = min(kwargs["starts"], TINY_STARTS)
                    tiny, steps = dataclasses.replace(job, kwargs=kwargs, work=count_work(job.function, kwargs)), StepCount.now()
                    result = job_runner.execute(tiny, str(study))
                    mujoco, wall = StepCount.since(steps), result["wall_time_s"]
                    seconds = result.get("learning_time_s") or {stage: wall for stage in tiny.work}
                    rates.seconds_per_unit[job.kind] = {stage: seconds[stage] / max(1, units) for stage, units in tiny.work.items()}
                    rates.mujoco_share[job.kind] = min(1.0, (mujoco["single_s"] + mujoco["batched_s"]) / max(wall, 1e-9))
    finally:
        numba.set_num_threads(before)
        logging.getLogger("absl").setLevel(absl_level)
    rates.seconds = time.perf_counter() - start
    return rates


def count_work(function: str, kwargs: dict) -> dict:
    """{stage: units} of a study's job, counted by its own module's `job_work(function, kwargs)`
    (compare's jobs, the teams study's evaluation)."""
    module = importlib.import_module(function.partition(":")[0])
    return module.job_work(function, kwargs)[1]


def job_seconds(job, rates: Rates) -> float:
    """A job's estimate: its counted units of each stage at its kind's rate for that stage."""
    per_unit = rates.seconds_per_unit[job.kind]
    return sum(units * per_unit[stage] for stage, units in job.work.items())


def makespan(durations, workers: int) -> float:
    """Wall time of jobs of these durations taken in order by `workers` parallel workers, each job
    going to the first worker free (as the local pool and Ray hand them out)."""
    durations = list(durations)
    free = [0.0] * max(1, min(int(workers), len(durations)))
    for duration in durations:
        heapq.heapreplace(free, free[0] + duration)
    return max(free) if durations else 0.0


def phase_seconds(durations, *, workers: int, cores: int, threads: int, pool: bool) -> float:
    """One phase (training or evaluation): the makespan of its jobs, each slowed down in proportion
    when more threads run at once than there are cores, plus the pool's start."""
    durations = list(durations)
    running = min(workers, len(durations))
    if not running:
        return 0.0
    slowdown = max(1.0, running * threads / max(1, cores))
    return (WORKER_START_S if pool and running > 1 else 0.0) + makespan([d * slowdown for d in durations], running)


def floor_seconds(jobs, rates: Rates, *, cores: int, threads: int) -> float:
    """The MuJoCo floor of `jobs` (see the module doc): their seconds inside MuJoCo's calls shared
    over `cores` cores, `threads` a job, and no less than the longest job's alone; 0 without physics."""
    inside = [job_seconds(job, rates) * rates.mujoco_share.get(job.kind, 0.0) for job in jobs]
    return max(sum(inside) * threads / max(1, cores), max(inside, default=0.0))


@dataclass
class Estimate:
    """A study's estimated wall time (see the module doc) and its workings."""

    study: object                    # compare.Plan or teams.Plan
    rates: Rates
    seconds: dict                    # job name -> its estimate
    done: set                        # names of the jobs already finished (a resume)
    cores: int
    total_s: float
    floor_s: float

    def line(self) -> str:
        """The one line: the estimate, what it covers and where its rates come from."""
        study, every = self.study, self.study.train + self.study.evaluate
        pending = len(every) - len(self.done)
        scope = (f"{len(every)} jobs ({len(study.train)} training, {len(study.evaluate)} evaluation)" if not self.done
                 else f"the {pending} of {len(every)} jobs not finished ({len(self.done)} are)")
        where = (f"{min(study.workers, max(1, pending))} at a time on {self.cores} cores, {study.threads} thread(s) each"
                 if study.backend == "local" else f"on Ray, reckoned {study.workers} at a time")
        floor = f"; MuJoCo alone needs {format_duration(self.floor_s)}" if self.floor_s > 0 else ""
        return (f"estimated {format_duration(self.total_s)} for {scope}, {where}{floor}; rates from a tiny run of each "
                f"kind of job here ({format_duration(self.rates.seconds)})")

    def lines(self) -> list[str]:
        """line(), then per kind of job: how many, each one's time, and its work at its rates."""
        kinds: dict[str, list] = {}
        for job in self.study.train + self.study.evaluate:
            if job.name not in self.done:
                kinds.setdefault(job.kind, []).append(job)
        out = [self.line()]
        for kind, group in kinds.items():
            rate = self.rates.seconds_per_unit[kind]
            work = ", ".join(f"{stage} {units:,} units x {rate[stage] * 1e6:.3g} us" for stage, units in group[0].work.items())
            share = self.rates.mujoco_share.get(kind, 0.0)
            out.append(f"{kind} x{len(group)}: {format_duration(self.seconds[group[0].name])} each ({work}"
                       + (f"; {share:.0%} inside MuJoCo" if share else "") + ")")
        out.append(f"plus {WORKER_START_S:g} s per phase to start a pool's workers and {REPORT_S:g} s for the report")
        return out


def study_estimate(study, *, resume: bool = False, rates: Rates | None = None, cores: int | None = None) -> Estimate:
    """The estimate of a compare.Plan or teams.Plan; resume: its finished jobs cost nothing. rates: measured
    ones (default: :func:`calibrate` now, on the plan's jobs and threads)."""
    every = study.train + study.evaluate
    if not every:
        raise ValueError("a study has at least one job")
    cores = cores or os.cpu_count() or 1
    rates = rates or calibrate(every, threads=study.threads)
    done = {job.name for job in every if resume and job_runner.is_done(study.out, job)}
    seconds = {job.name: job_seconds(job, rates) for job in every}
    pool = study.backend == "local" and study.workers > 1
    total = REPORT_S + sum(phase_seconds([seconds[j.name] for j in phase if j.name not in done], workers=study.workers,
                                         cores=cores, threads=study.threads, pool=pool)
                           for phase in (study.train, study.evaluate))
    floor = floor_seconds([j for j in every if j.name not in done], rates, cores=cores, threads=study.threads)
    return Estimate(study, rates, seconds, done, cores, total, floor)


__all__ = ["Estimate", "REPORT_S", "Rates", "TINY", "WORKER_START_S", "calibrate", "count_work", "floor_seconds", "format_duration",
           "job_seconds", "makespan", "phase_seconds", "study_estimate", "tiny_config"]
