"""`pe-mujoco compare` (and its alias `pe-mujoco sweep`): ideal against physics, over seeds and
starts, with statistics; the one study runner, on a local pool or a Ray cluster.

Each learned technique (Q(lambda) only, reward-based GA, QLBGFC) is trained by
:func:`pe_mujoco.study.pipeline.driver.train` in each mode for N seeds (one job per trainer x mode x
seed; QLBGFC's job also gives the Q(lambda) tables); every trained pair of controllers, and the
classical strategy, is then evaluated in every mode from the same starts: the paper's (6, 7)
and a grid of evader starts at 4, 8 and 12 m on 8 bearings. Jobs are files (see
:mod:`pe_mujoco.study.runs.jobs`), so a study runs its jobs in parallel and resumes where it stopped;
a training job also checkpoints, so an interrupted one continues where it was.

Keys (see :mod:`pe_mujoco.study.pipeline.techniques`): `summary[eval_mode]["qlbgfc@physics"]`,
`cross_play[eval_mode]["qlbgfc_vs_classical"]`, `divergence["qlbgfc@kinematic"]`,
`learning_curves["qlbgfc@kinematic"]["q_norm"]`, `learning_time_s["qlbgfc@kinematic"]["stage2"]`;
the same keys in every job file and in paths.npz (`"physics/qlbgfc@kinematic"`).

A mode listed twice (e.g. modes=("kinematic", "kinematic")) is evaluated twice, in two separate
jobs, and the divergence between the two is a check of the evaluation's determinism.

Output: results.json, report.md, paths.npz, figures/ (see :mod:`pe_mujoco.study.reports.compare`),
study.json, jobs/<job>/ (each job's policies, checkpoints, curves and result).

The study owns its folder while it runs (a lock, see :mod:`pe_mujoco.study.runs.outdir`). Every job's
result carries a fingerprint of the job's configuration (all but the thread count). resume=True
continues only the study that study.json describes: other settings (--seeds, --scale, --horizon,
--modes, --techniques, --set) are refused naming the flags, and so is any finished job whose
fingerprint differs. resume=False moves the earlier outputs aside into previous-<UTC time>/
(nothing is deleted), after every argument has been validated.

Every job carries its kind and its work, counted from its configuration (:func:`job_work`:
:func:`pe_mujoco.study.pipeline.work.train_work` for a training, :func:`eval_work` for an
evaluation), so the job runner shows the time left as jobs finish. Before the first job, `run`
calls `before_jobs(plan)` (the CLI prints the estimated time there, from
:mod:`pe_mujoco.study.bench.estimate`); :func:`dry_run` (`compare --dry-run`) checks every argument
as a run does and returns the plan, running, creating and writing nothing.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ...control import policy_files
from ...control.policies import ClassicalPolicy
from ...control.rollout import play_games
from ...core import files as storage
from ...core.config import EVADER, MODES, PURSUER, ROLES, RunConfig, preset, with_overrides
from ...core.errors import ConfigError
from ...core.game import BatchedGame
from .. import metrics as stats
from ..pipeline import driver
from ..pipeline import techniques as tech
from ..pipeline.work import train_work
from ..runs import jobs as job_runner
from ..runs import outdir, validation

TECHNIQUES = tech.NAMES
LEARNED = tech.LEARNED
BACKENDS = job_runner.BACKENDS
START_DISTANCES = (4.0, 8.0, 12.0)
START_BEARINGS = 8


def evaluation_starts(paper_start=(6.0, 7.0)) -> np.ndarray:
    """(25, 2): the paper's start, then distances 4, 8, 12 m at 8 bearings (0, 45, ..., 315 degrees)."""
    bearings = np.arange(START_BEARINGS) * 2 * math.pi / START_BEARINGS
    grid = [(d * math.cos(b), d * math.sin(b)) for d in START_DISTANCES for b in bearings]
    return np.array([paper_start, *grid])


def study_config(scale: str, seed: int, mode: str, overrides: dict | None = None, threads: int | None = None,
                 horizon_plays: int | None = None, *, teams: bool = False) -> RunConfig:
    """The run configuration of one job. `threads` sizes the physics thread pool through
    physics.threads (no effect on results) unless the overrides set physics.threads themselves;
    `horizon_plays` is the evaluation horizon (eval_plays); `teams`: a team game is allowed."""
    overrides = dict(overrides or {})
    config = validation.apply_overrides(preset(scale, seed=seed, mode=mode), overrides, teams=teams)
    extra = {}
    if threads and "physics.threads" not in overrides:
        extra["physics.threads"] = threads
    if horizon_plays is not None:
        extra["eval_plays"] = horizon_plays
    return with_overrides(config, extra)


# --- jobs -----------------------------------------------------------------------------------------
def train_job(folder: Path, *, trainer: str, config: dict) -> dict:
    """Train one technique in one mode (by the driver, checkpointed in folder/checkpoint, continued
    if a checkpoint is there); save its policies and learning curves into `folder`."""
    config = RunConfig.from_dict(config)
    result = driver.train(trainer, config, Path(folder) / "checkpoint", resume=True)
    result.save_policies(folder, config)
    storage.write_npz(Path(folder) / "curves.npz", **result.curves())
    return {"trainer": trainer, "mode": config.mode, "seed": config.seed, "learning_time_s": result.learning_time_s}


def train_name(trainer: str, mode: str, seed: int) -> str:
    return f"train_{trainer}_{mode}_s{seed}"


def load_players(study: Path, train_mode: str, seed: int, game, techniques=TECHNIQUES) -> dict:
    """(pursuer, evader) per technique, the learned ones as trained in `train_mode` with `seed`."""
    players = {}
    for technique in techniques:
        if technique == "classical":
            players[technique] = (ClassicalPolicy(PURSUER, game), ClassicalPolicy(EVADER, game))
            continue
        folder = Path(study) / "jobs" / train_name(tech.trainer_of(technique, techniques), train_mode, seed)
        players[technique] = tuple(policy_files.load_policy(str(folder / f"{technique}_{ROLES[r]}.json"), r, game)
                                   for r in (PURSUER, EVADER))
    return players


def eval_job(folder: Path, *, study: str, config: dict, train_modes=MODES, techniques=TECHNIQUES, repeat: int = 0) -> dict:
    """Evaluate, in config.mode, every pair trained with config.seed (in each of train_modes) and the
    classical one from all starts for config.eval_plays periods, and the cross-play of the pairs
    trained in config.mode."""
    config = RunConfig.from_dict(config)
    mode, horizon_plays = config.mode, config.eval_plays
    starts = evaluation_starts(config.game.eval_evader_start)
    train_modes = list(dict.fromkeys(train_modes))
    techniques = list(techniques)
    game = BatchedGame(config.game, len(starts), mode, config.physics)
    self_play, trajectories, failed = {}, {}, {}          # failed: key -> (B,) games that failed (diverged)
    try:
        players = {m: load_players(Path(study), m, config.seed, config.game, techniques) for m in train_modes}
        for train_mode in train_modes:
            for technique in techniques:
                if technique == "classical" and train_mode != train_modes[0]:
                    continue
                key = tech.controller_key(technique, train_mode)
                rollout = play_games(game, *players[train_mode][technique], starts, horizon_plays, record=True)
                self_play[key] = rollout.capture_time.tolist()
                failed[key] = rollout.failed.tolist()
                trajectories[key] = rollout.trajectory.astype(np.float32)
                trajectories[tech.plays_key(key)] = rollout.plays
        cross_play = {}
        for pursuer in techniques:
            for evader in techniques:
                rollout = play_games(game, players[mode][pursuer][PURSUER], players[mode][evader][EVADER], starts, horizon_plays)
                cross_play[tech.matchup_key(pursuer, evader)] = rollout.capture_time.tolist()
                failed[tech.matchup_key(pursuer, evader)] = rollout.failed.tolist()
    finally:
        game.close()
    storage.write_npz(Path(folder) / "trajectories.npz", **trajectories)
    return {"mode": mode, "seed": config.seed, "repeat": repeat, "horizon_s": horizon_plays * config.game.control_period,
            "self_play": self_play, "cross_play": cross_play, "failed": failed}


def eval_work(config: RunConfig, train_modes=MODES, techniques=TECHNIQUES) -> dict[str, int]:
    """{"evaluation": game-plays} of eval_job at most: every self-play pair (:func:`controller_keys`)
    and every cross-play matchup, from each evaluation start, for config.eval_plays periods."""
    rollouts = len(controller_keys(list(techniques), list(dict.fromkeys(train_modes)))) + len(list(techniques)) ** 2
    return {"evaluation": rollouts * len(evaluation_starts(config.game.eval_evader_start)) * config.eval_plays}


def job_work(function: str, kwargs: dict) -> tuple[str, dict]:
    """(kind, {stage: units}) of a train_job or eval_job with these arguments: "train qlbgfc in
    physics" or "evaluate in kinematic", and its work counted from its configuration."""
    config, name = RunConfig.from_dict(kwargs["config"]), function.rpartition(":")[2]
    if name == "train_job":
        return f"train {kwargs['trainer']} in {config.mode}", train_work(kwargs["trainer"], config)
    if name == "eval_job":
        return (f"evaluate in {config.mode}",
                eval_work(config, kwargs.get("train_modes", MODES), kwargs.get("techniques", TECHNIQUES)))
    raise ValueError(f"function must be this module's train_job or eval_job, got {function!r}")


def eval_name(mode: str, seed: int, repeat: int = 0) -> str:
    return f"eval_{mode}_s{seed}" + (f"_r{repeat}" if repeat else "")


def eval_slots(modes) -> list[tuple[str, int]]:
    """(mode, repeat) of each evaluation: a mode listed again is a separate, repeated evaluation."""
    modes = list(modes)
    return [(mode, modes[:i].count(mode)) for i, mode in enumerate(modes)]


def job_fingerprint(function: str, kwargs: dict) -> str:
    """What a job's result depends on: its function and arguments, without the thread count and
    the study's path."""
    data = {k: v for k, v in kwargs.items() if k != "study"}
    if "config" in data:
        data["config"] = outdir.config_fingerprint(RunConfig.from_dict(data["config"]))
    return outdir.fingerprint({"function": function, "kwargs": data})


TRAIN_JOB, EVAL_JOB = f"{__name__}:train_job", f"{__name__}:eval_job"       # a study's job functions


def study_job(name: str, function: str, kwargs: dict) -> job_runner.Job:
    """One of a study's jobs: with its fingerprint, kind and counted work."""
    kind, work = job_work(function, kwargs)
    return job_runner.Job(name, function, kwargs, fingerprint=job_fingerprint(function, kwargs), kind=kind, work=work)


def study_jobs(study: Path, seeds: int, scale: str, horizon_plays: int, overrides: dict | None = None,
               threads: int | None = None, modes=MODES, techniques=TECHNIQUES) -> tuple[list, list]:
    """(training jobs, evaluation jobs) of a study, each with its fingerprint, kind and counted work."""
    techniques = list(techniques)
    train_modes = list(dict.fromkeys(modes))
    train = [study_job(train_name(t, m, s), TRAIN_JOB, dict(trainer=t, config=study_config(scale, s, m, overrides, threads).to_dict()))
             for s in range(seeds) for m in train_modes for t in tech.trainers_for(techniques)]
    evaluate = [study_job(eval_name(m, s, r), EVAL_JOB,
                          dict(study=str(study), config=study_config(scale, s, m, overrides, threads, horizon_plays).to_dict(),
                               train_modes=train_modes, techniques=techniques, repeat=r))
                for s in range(seeds) for m, r in eval_slots(modes)]
    return train, evaluate


# --- aggregation ----------------------------------------------------------------------------------
def divergence_between(first_files, second_files, keys, first_failed=None, second_failed=None) -> dict:
    """{key: {"mean_m": mean_ci, "max_m": max or None, "failed": games left out, "games": all}} between
    the trajectories of two lists of evaluation files (one per seed, paired in order), for each
    controller key. A game that failed in either evaluation (`first_failed`, `second_failed`: one
    {key: (B,) bool} per file) has no path to compare: it is left out and counted in "failed"."""
    pairs = [(storage.read_npz(a), storage.read_npz(b)) for a, b in zip(first_files, second_files)]
    divergence = {}
    for key in keys:
        means, maxima, failed = [], [], 0
        for i, (a, b) in enumerate(pairs):
            m, x = stats.path_distance_while_both_play(a[key], a[tech.plays_key(key)], b[key], b[tech.plays_key(key)])
            bad = np.zeros(len(m), dtype=bool)
            for flags in (first_failed, second_failed):
                if flags is not None and key in flags[i]:
                    bad |= np.asarray(flags[i][key], dtype=bool)
            failed += int(bad.sum())
            means.append(np.asarray(m)[~bad])
            maxima.append(np.asarray(x)[~bad])
        kept = np.concatenate(maxima)
        divergence[key] = {"mean_m": stats.mean_ci(np.concatenate(means)),
                           "max_m": float(np.max(kept)) if kept.size else None,
                           "failed": failed, "games": failed + int(kept.size)}
    return divergence


def _capture_summary(runs: list[dict], table: str, key: str) -> dict:
    """Capture rate (failed games apart) and capture time over the runs' games of `key` in `table`,
    "rate_over_seeds": the mean and 95% t-interval of the runs' (one per seed) own rates, and
    "captured_per_seed": each run's captures."""
    per_run = [(np.asarray(r[table][key], dtype=float),
                np.asarray(r.get("failed", {}).get(key, np.zeros(len(r[table][key]), dtype=bool)), dtype=bool)) for r in runs]
    times = np.concatenate([t for t, _ in per_run])
    failed = np.concatenate([f for _, f in per_run])
    per_seed = [stats.capture_rate(t, f) for t, f in per_run]
    return {**stats.capture_rate(times, failed), "capture_time_s": stats.mean_ci(times[~failed]),
            "rate_over_seeds": stats.mean_ci([np.nan if c["rate"] is None else c["rate"] for c in per_seed]),
            "captured_per_seed": [c["captured"] for c in per_seed]}


def controller_keys(techniques, train_modes) -> list[str]:
    """Every controller a study evaluates: classical once, each learned technique per training mode."""
    keys = []
    for technique in techniques:
        for train_mode in ([None] if technique == "classical" else train_modes):
            keys.append(tech.controller_key(technique, train_mode))
    return list(dict.fromkeys(keys))


def aggregate(study: Path, seeds: int, train_results: list[dict], eval_results: list[dict], modes=MODES,
              techniques=TECHNIQUES) -> dict:
    """The study's numbers, computed from the job results and files alone."""
    study = Path(study)
    techniques = list(techniques)
    train_modes = list(dict.fromkeys(modes))
    by_eval = {(r["mode"], r.get("repeat", 0), r["seed"]): r for r in eval_results}
    keys = controller_keys(techniques, train_modes)
    summary, cross = {}, {}
    for eval_mode in train_modes:                               # a repeated mode's first evaluation
        runs = [by_eval[(eval_mode, 0, s)] for s in range(seeds)]
        classical = np.concatenate([r["self_play"]["classical"] for r in runs]).astype(float)
        classical_mean = stats.mean_ci(classical)["mean"]
        summary[eval_mode] = {}
        for key in keys:
            entry = _capture_summary(runs, "self_play", key)
            mean = entry["capture_time_s"]["mean"]
            entry["gap_to_classical_s"] = None if mean is None or classical_mean is None else mean - classical_mean
            summary[eval_mode][key] = entry
        cross[eval_mode] = {}
        for pursuer in techniques:
            for evader in techniques:
                key = tech.matchup_key(pursuer, evader)
                cross[eval_mode][key] = _capture_summary(runs, "cross_play", key)
    divergence = {}
    slots = eval_slots(modes)
    if len(slots) == 2:
        (first, r1), (second, r2) = slots
        divergence = divergence_between(
            [study / "jobs" / eval_name(first, s, r1) / "trajectories.npz" for s in range(seeds)],
            [study / "jobs" / eval_name(second, s, r2) / "trajectories.npz" for s in range(seeds)], keys,
            [by_eval[(first, r1, s)].get("failed", {}) for s in range(seeds)],
            [by_eval[(second, r2, s)].get("failed", {}) for s in range(seeds)])
    curves, learning = {}, {}
    for result in train_results:
        key = tech.controller_key(result["trainer"], result["mode"])
        data = storage.read_npz(study / "jobs" / train_name(result["trainer"], result["mode"], result["seed"]) / "curves.npz")
        for name in data:
            curves.setdefault(key, {}).setdefault(name, []).append(data[name].tolist())
        for stage, seconds in result["learning_time_s"].items():
            learning.setdefault(key, {}).setdefault(stage, []).append(seconds)
    return {"seeds": seeds, "modes": list(modes), "techniques": techniques, "starts": evaluation_starts().tolist(),
            "horizon_s": eval_results[0]["horizon_s"], "summary": summary, "divergence": divergence,
            "cross_play": cross, "learning_curves": curves,
            "learning_time_s": {key: {stage: stats.mean_ci(v) for stage, v in stages.items()} for key, stages in learning.items()}}


def save_paths(study: Path, modes=MODES) -> None:
    """Paths from the paper's start (start 0) for seed 0, every pair, each evaluation mode:
    paths.npz entries `"<eval mode>/<controller key>"`."""
    paths = {}
    for eval_mode in dict.fromkeys(modes):
        data = storage.read_npz(Path(study) / "jobs" / eval_name(eval_mode, 0) / "trajectories.npz")
        for key in data:
            if key.endswith(tech.plays_key("")):
                continue
            length = int(data[tech.plays_key(key)][0]) + 1
            paths[tech.evaluated_key(eval_mode, key)] = data[key][:length, 0]
    storage.write_npz(Path(study) / "paths.npz", **paths)


# the study settings study.json records, and the flag that sets each
SETTINGS_FLAGS = {"seeds": "--seeds", "scale": "--scale", "horizon_s": "--horizon", "modes": "--modes",
                  "techniques": "--techniques", "overrides": "--set"}


def check_resumable(out: Path, settings: dict) -> None:
    """resume: the study in `out` (study.json, when there) has these settings, else ResumeMismatch."""
    outdir.check_saved_settings(Path(out) / "study.json", settings, SETTINGS_FLAGS, what="study")


@dataclass(frozen=True)
class Plan:
    """A study's validated settings and jobs, before anything is touched."""

    out: Path
    seeds: int
    scale: str
    techniques: list
    modes: tuple
    backend: str
    address: str | None
    workers: int
    threads: int
    horizon_s: float
    overrides: dict
    config: RunConfig
    settings: dict
    train: list
    evaluate: list


def plan(out: Path, *, seeds: int = 5, scale: str = "quick", techniques=LEARNED, modes=MODES, backend: str = "local",
         address: str | None = None, workers: int | None = None, horizon_s: float = 60.0,
         overrides: dict | None = None) -> Plan:
    """Check every argument of a study (as :func:`run` does, creating nothing) and list its jobs."""
    validation.check_seeds(seeds)
    job_runner.check_backend(backend, address)
    workers = validation.check_jobs(min(job_runner.default_workers(), validation.max_jobs()) if workers is None else workers)
    learned = [t for t in tech.check(techniques) if t != "classical"]
    if not learned:
        raise ConfigError(f"a study needs at least one learned technique of {list(LEARNED)}")
    techniques = ["classical", *[t for t in LEARNED if t in learned]]
    modes = tuple(modes)
    unknown = [m for m in modes if m not in MODES]
    if not modes or unknown:
        raise ConfigError(f"modes must be some of {list(MODES)}, got {list(modes)}")
    config = study_config(scale, 0, "kinematic", overrides)
    horizon_plays = validation.check_horizon(horizon_s, config.game.control_period)
    if "physics" in modes:                               # the physics jobs' timestep and batches, before any work
        config.physics.substeps(config.game.control_period)
    validation.check_batches(config, modes)
    out = outdir.check_folder(out)
    threads = max(1, job_runner.default_workers() // max(1, workers))
    settings = {"seeds": seeds, "scale": scale, "horizon_s": horizon_s, "modes": list(modes), "techniques": techniques,
                "overrides": overrides or {}}
    train, evaluate = study_jobs(out, seeds, scale, horizon_plays, overrides, threads, modes=modes, techniques=techniques)
    return Plan(out, seeds, scale, techniques, modes, backend, address, workers, threads, horizon_s, overrides or {},
                config, settings, train, evaluate)


def dry_run(out: Path, *, resume: bool = False, **arguments) -> Plan:
    """`compare --dry-run`: every argument checked as by a real run (and, with resume, the study in
    `out` and its finished jobs, as a real resume checks them); returns the plan, whose estimate
    the CLI prints. Nothing is run, created or written, and no lock is taken."""
    study = plan(out, **arguments)
    if resume:
        outdir.check_resume(study.out, "compare")
        check_resumable(study.out, study.settings)
        job_runner.check_results(study.train + study.evaluate, study.out)
    return study


def run(out: Path, *, seeds: int = 5, scale: str = "quick", techniques=LEARNED, modes=MODES, backend: str = "local",
        address: str | None = None, workers: int | None = None, horizon_s: float = 60.0, overrides: dict | None = None,
        quiet: bool = True, resume: bool | None = None, log=print, before_jobs=None) -> dict:
    """The whole study: train, evaluate, aggregate, report. With resume=True (--resume) `out` must
    hold an earlier study, whose finished jobs are kept if they were made under these settings;
    resume=None (the default here) does the same when there is one; resume=False moves the
    earlier outputs aside first (see :func:`outdir.door`). Every argument is checked before anything is touched.
    before_jobs: called with the Plan once the folder is the study's, before the first job (the
    CLI prints the estimated time there). `log` also gets a line per finished job with the ETA."""
    study = plan(out, seeds=seeds, scale=scale, techniques=techniques, modes=modes, backend=backend, address=address,
                 workers=workers, horizon_s=horizon_s, overrides=overrides)
    out, modes, techniques, workers = study.out, study.modes, study.techniques, study.workers
    train, evaluate, settings, config = study.train, study.evaluate, study.settings, study.config
    if resume:
        outdir.check_resume(out, "compare")             # before the folder is touched
    with outdir.door(out, "compare", settings=settings, resume=resume, log=log):
        if resume is not False:
            check_resumable(out, settings)
            job_runner.check_results(train + evaluate, out)
        if before_jobs is not None:
            before_jobs(study)
        storage.write_json(out / "study.json", {**settings, "backend": backend, "config": config.to_dict()})
        submit = job_runner.submitter(backend, address, quiet=quiet)
        try:
            train_results = job_runner.run_jobs(train, out, workers=workers, quiet=quiet, desc="study: training",
                                                submit=submit, log=log)
            log(f"training done ({len(train)} jobs)")
            eval_results = job_runner.run_jobs(evaluate, out, workers=workers, quiet=quiet, desc="study: evaluation",
                                               submit=submit, log=log)
            log(f"evaluation done ({len(evaluate)} jobs)")
        finally:
            job_runner.shutdown(backend, address)
        results = aggregate(out, seeds, train_results, eval_results, modes=modes, techniques=techniques)
        results.update(scale=scale, overrides=overrides or {})
        storage.write_json(out / "results.json", results)
        save_paths(out, modes)
        from ..reports import compare as compare_plots
        compare_plots.draw_all(out, results)
        storage.write_text(out / "report.md", compare_plots.report_markdown(results))
    return results


__all__ = ["BACKENDS", "LEARNED", "TECHNIQUES", "Plan", "aggregate", "check_resumable", "divergence_between", "dry_run",
           "EVAL_JOB", "TRAIN_JOB", "eval_job", "eval_work", "evaluation_starts", "job_fingerprint", "job_work", "plan", "run",
           "study_job", "study_jobs", "train_job"]
