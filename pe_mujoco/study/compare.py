"""`pe-mujoco compare`: ideal against physics, over seeds and starts, with statistics.

Each learned technique (Q(lambda) only, reward-based GA, QLBGFC) is trained in kinematic and in
physics mode for N seeds; every trained pair of controllers, and the classical strategy, is
then evaluated in both modes from the same starts: the paper's (6, 7) and a grid of evader
starts at 4, 8 and 12 m on 8 bearings. Jobs are files (see :mod:`pe_mujoco.study.jobs`), so a study
runs its jobs in parallel and resumes where it stopped.

Output: results.json, report.md, paths.npz, figures/ (see :mod:`pe_mujoco.compare_plots`),
jobs/<job>/ (each job's policies, curves and result).
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from . import jobs as job_runner
from . import stats
from ..control import policy_files
from ..core import files as storage
from ..core.config import EVADER, MODES, PURSUER, ROLES, RunConfig, preset, with_overrides
from ..core.game import BatchedGame
from ..control.policies import ClassicalPolicy
from ..control.rollout import play_games

TECHNIQUES = ("classical", "qlambda", "reward_ga", "qlbgfc")
LEARNED = ("qlambda", "reward_ga", "qlbgfc")
TRAINERS = ("qlbgfc", "reward_ga")            # the qlbgfc job's phase 1 also gives the Q(lambda) tables
START_DISTANCES = (4.0, 8.0, 12.0)
START_BEARINGS = 8


def evaluation_starts(paper_start=(6.0, 7.0)) -> np.ndarray:
    """(25, 2): the paper's start, then distances 4, 8, 12 m at 8 bearings (0, 45, ..., 315 degrees)."""
    bearings = np.arange(START_BEARINGS) * 2 * math.pi / START_BEARINGS
    grid = [(d * math.cos(b), d * math.sin(b)) for d in START_DISTANCES for b in bearings]
    return np.array([paper_start, *grid])


def study_config(scale: str, seed: int, mode: str, overrides: dict | None = None, threads: int | None = None) -> RunConfig:
    """The run configuration of one job; `threads` sizes the physics thread pool (no effect on results)."""
    config = with_overrides(preset(scale, seed=seed, mode=mode), dict(overrides or {}))
    if threads:
        config = with_overrides(config, {"physics.threads": threads})
    return config


# --- jobs -----------------------------------------------------------------------------------------
def train_job(folder: Path, *, technique: str, mode: str, seed: int, scale: str, overrides: dict | None = None,
              threads: int | None = None) -> dict:
    """Train one technique in one mode; save its policies and learning curves into `folder`."""
    from ..learn import qlbgfc, reward_ga
    config = study_config(scale, seed, mode, overrides, threads)
    game = config.game
    if technique == "qlbgfc":
        result = qlbgfc.train(game, config.qlambda, config.stage1, config.stage2, np.random.default_rng(seed),
                              mode=mode, physics=config.physics)
        phase1 = result.phase1
        for role in (PURSUER, EVADER):
            table = phase1.lookup_table(role)
            policy_files.save_lookup_table(folder / f"qlambda_{ROLES[role]}.json", role, table["action"], phase1.q_tables[role],
                                      game, config.qlambda)
            policy_files.save_controller(folder / f"qlbgfc_{ROLES[role]}.json", role, result.controllers[role], game, "qlbgfc")
        storage.write_npz(folder / "curves.npz", q_norm=phase1.q_norm, ga_best=result.stage2.best_fitness)
        times = result.learning_time_s
    elif technique == "reward_ga":
        import time
        start = time.perf_counter()
        result = reward_ga.train(game, config.reward_ga, np.random.default_rng([seed, 1]), mode=mode, physics=config.physics)
        times = {"reward_ga": time.perf_counter() - start}
        for role in (PURSUER, EVADER):
            policy_files.save_controller(folder / f"reward_ga_{ROLES[role]}.json", role, result.best[role], game, "reward_ga")
        storage.write_npz(folder / "curves.npz", ga_best=result.best_fitness)
    else:
        raise ValueError(f"technique must be one of {list(TRAINERS)}, got {technique!r}")
    return {"technique": technique, "mode": mode, "seed": seed, "learning_time_s": times}


def train_name(technique: str, mode: str, seed: int) -> str:
    return f"train_{technique}_{mode}_s{seed}"


def trainer_of(technique: str) -> str:
    return "reward_ga" if technique == "reward_ga" else "qlbgfc"


def load_players(study: Path, train_mode: str, seed: int, game, techniques=TECHNIQUES) -> dict:
    """(pursuer, evader) per technique, the learned ones as trained in `train_mode` with `seed`."""
    players = {"classical": (ClassicalPolicy(PURSUER, game), ClassicalPolicy(EVADER, game))}
    for technique in [t for t in techniques if t != "classical"]:
        folder = Path(study) / "jobs" / train_name(trainer_of(technique), train_mode, seed)
        players[technique] = tuple(policy_files.load_policy(str(folder / f"{technique}_{ROLES[r]}.json"), r, game)
                                   for r in (PURSUER, EVADER))
    return players


def eval_job(folder: Path, *, study: str, mode: str, seed: int, scale: str, horizon_plays: int,
             overrides: dict | None = None, threads: int | None = None, train_modes=MODES,
             techniques=TECHNIQUES) -> dict:
    """Evaluate, in `mode`, every pair trained with `seed` (in both modes) and the classical one
    from all starts, and the cross-play of the pairs trained in `mode`."""
    config = study_config(scale, seed, mode, overrides, threads)
    starts = evaluation_starts(config.game.eval_evader_start)
    game = BatchedGame(config.game, len(starts), mode, config.physics)
    self_play, trajectories = {}, {}
    try:
        train_modes = list(dict.fromkeys(train_modes))
        players = {train_mode: load_players(Path(study), train_mode, seed, config.game, techniques) for train_mode in train_modes}
        for train_mode in train_modes:
            for technique in techniques:
                if technique == "classical" and train_mode != train_modes[0]:
                    continue
                key = f"{technique}__{'none' if technique == 'classical' else train_mode}"
                rollout = play_games(game, *players[train_mode][technique], starts, horizon_plays, record=True)
                self_play[key] = rollout.capture_time.tolist()
                trajectories[key] = rollout.trajectory.astype(np.float32)
                trajectories[f"{key}__plays"] = rollout.plays
        cross_play = {}
        for pursuer in techniques:
            for evader in techniques:
                rollout = play_games(game, players[mode][pursuer][PURSUER], players[mode][evader][EVADER], starts, horizon_plays)
                cross_play[f"{pursuer}__{evader}"] = rollout.capture_time.tolist()
    finally:
        game.close()
    storage.write_npz(folder / "trajectories.npz", **trajectories)
    return {"mode": mode, "seed": seed, "horizon_s": horizon_plays * config.game.control_period,
            "self_play": self_play, "cross_play": cross_play}


def eval_name(mode: str, seed: int) -> str:
    return f"eval_{mode}_s{seed}"


def study_jobs(study: Path, seeds: int, scale: str, horizon_plays: int, overrides: dict | None = None,
               threads: int | None = None, modes=MODES, techniques=TECHNIQUES) -> tuple[list, list]:
    trainers = list(dict.fromkeys(trainer_of(t) for t in techniques if t != "classical"))
    train = {train_name(t, m, s): job_runner.Job(train_name(t, m, s), "pe_mujoco.study.compare:train_job",
                                                 dict(technique=t, mode=m, seed=s, scale=scale, overrides=overrides, threads=threads))
             for s in range(seeds) for m in modes for t in trainers}
    evaluate = {eval_name(m, s): job_runner.Job(eval_name(m, s), "pe_mujoco.study.compare:eval_job",
                                                dict(study=str(study), mode=m, seed=s, scale=scale, horizon_plays=horizon_plays,
                                                     overrides=overrides, threads=threads, train_modes=list(modes),
                                                     techniques=list(techniques)))
                for s in range(seeds) for m in modes}
    return list(train.values()), list(evaluate.values())


# --- aggregation ----------------------------------------------------------------------------------
def trajectory_divergence(first: np.ndarray, first_plays: np.ndarray, second: np.ndarray, second_plays: np.ndarray):
    """Per game: (mean, max) distance between the two runs' reference points (both robots) over
    the time both are still playing. Trajectories are (T + 1, B, 2, 3)."""
    means, maxima = [], []
    for b in range(first.shape[1]):
        length = int(min(first_plays[b], second_plays[b])) + 1
        gap = np.linalg.norm(first[:length, b, :, :2] - second[:length, b, :, :2], axis=-1)
        means.append(float(gap.mean()))
        maxima.append(float(gap.max()))
    return np.array(means), np.array(maxima)


def _capture_summary(times) -> dict:
    return {**stats.capture_rate(times), "capture_time_s": stats.mean_ci(times)}


def aggregate(study: Path, seeds: int, train_results: list[dict], eval_results: list[dict], modes=MODES,
              techniques=TECHNIQUES) -> dict:
    """The study's numbers, computed from the job results alone."""
    study = Path(study)
    by_eval = {(r["mode"], r["seed"]): r for r in eval_results}
    summary = {}
    for eval_mode in modes:
        classical = np.concatenate([by_eval[(eval_mode, s)]["self_play"]["classical__none"] for s in range(seeds)])
        classical_mean = stats.mean_ci(classical)["mean"]
        for technique in techniques:
            for train_mode in (["none"] if technique == "classical" else modes):
                times = np.concatenate([by_eval[(eval_mode, s)]["self_play"][f"{technique}__{train_mode}"]
                                        for s in range(seeds)]).astype(float)
                entry = _capture_summary(times)
                mean = entry["capture_time_s"]["mean"]
                entry["gap_to_classical_s"] = None if mean is None or classical_mean is None else mean - classical_mean
                summary[f"{technique}|trained:{train_mode}|evaluated:{eval_mode}"] = entry
    divergence = {}
    if len(modes) == 2:
        for technique in techniques:
            for train_mode in (["none"] if technique == "classical" else modes):
                key = f"{technique}__{train_mode}"
                means, maxima = [], []
                for s in range(seeds):
                    a = storage.read_npz(study / "jobs" / eval_name(modes[0], s) / "trajectories.npz")
                    b = storage.read_npz(study / "jobs" / eval_name(modes[1], s) / "trajectories.npz")
                    m, x = trajectory_divergence(a[key], a[f"{key}__plays"], b[key], b[f"{key}__plays"])
                    means.append(m)
                    maxima.append(x)
                divergence[f"{technique}|trained:{train_mode}"] = {
                    "mean_m": stats.mean_ci(np.concatenate(means)), "max_m": float(np.max(np.concatenate(maxima)))}
    cross = {}
    for eval_mode in modes:
        matrix = {}
        for pursuer in techniques:
            for evader in techniques:
                times = np.concatenate([by_eval[(eval_mode, s)]["cross_play"][f"{pursuer}__{evader}"]
                                        for s in range(seeds)]).astype(float)
                matrix[f"{pursuer}|{evader}"] = _capture_summary(times)
        cross[eval_mode] = matrix
    curves = {}
    for result in train_results:
        data = storage.read_npz(study / "jobs" / train_name(result["technique"], result["mode"], result["seed"]) / "curves.npz")
        for name in data:
            curves.setdefault(f"{result['technique']}|{result['mode']}|{name}", []).append(data[name].tolist())
    learning = {}
    for result in train_results:
        for stage, seconds in result["learning_time_s"].items():
            learning.setdefault(f"{stage}|{result['mode']}", []).append(seconds)
    return {"seeds": seeds, "modes": list(modes), "techniques": list(techniques), "starts": evaluation_starts().tolist(),
            "horizon_s": eval_results[0]["horizon_s"], "summary": summary, "divergence": divergence,
            "cross_play": cross, "learning_curves": curves,
            "learning_time_s": {k: stats.mean_ci(v) for k, v in learning.items()}}


def save_paths(study: Path, modes=MODES) -> None:
    """Paths from the paper's start (start 0) for seed 0, every pair, both evaluation modes."""
    paths = {}
    for eval_mode in modes:
        data = storage.read_npz(Path(study) / "jobs" / eval_name(eval_mode, 0) / "trajectories.npz")
        for key in data:
            if key.endswith("__plays"):
                continue
            length = int(data[f"{key}__plays"][0]) + 1
            paths[f"{key}__{eval_mode}"] = data[key][:length, 0]
    storage.write_npz(Path(study) / "paths.npz", **paths)


def run(out: Path, *, seeds: int = 5, scale: str = "quick", workers: int | None = None, horizon_s: float = 60.0,
        overrides: dict | None = None, quiet: bool = True, submit=None, modes=MODES, log=print,
        resume: bool = True, techniques=TECHNIQUES) -> dict:
    """The whole study: train, evaluate, aggregate, report. With resume (the default here) the
    finished jobs in `out` are kept; without, earlier jobs there are removed first."""
    if not isinstance(seeds, int) or seeds < 1:
        raise ValueError(f"seeds must be an integer >= 1, got {seeds!r}")
    config = study_config(scale, 0, "kinematic", overrides)
    horizon_plays = int(round(horizon_s / config.game.control_period))
    if horizon_plays < 1:
        raise ValueError(f"horizon must be at least one control period, got {horizon_s!r} s")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if not resume and (out / "jobs").is_dir():
        import shutil
        log(f"starting over: removing the earlier jobs in {out / 'jobs'} (pass --resume to keep them)")
        shutil.rmtree(out / "jobs")
    workers = job_runner.default_workers() if workers is None else workers
    threads = max(1, job_runner.default_workers() // max(1, workers))
    techniques = ["classical", *[t for t in LEARNED if t in techniques]]
    storage.write_json(out / "study.json", {"seeds": seeds, "scale": scale, "horizon_s": horizon_s, "modes": list(modes),
                                            "techniques": techniques,
                                            "overrides": overrides or {}, "config": config.to_dict()})
    train, evaluate = study_jobs(out, seeds, scale, horizon_plays, overrides, threads, modes=modes, techniques=techniques)
    train_results = job_runner.run_jobs(train, out, workers=workers, quiet=quiet, desc="compare: training", submit=submit)
    log(f"training done ({len(train)} jobs)")
    eval_results = job_runner.run_jobs(evaluate, out, workers=workers, quiet=quiet, desc="compare: evaluation", submit=submit)
    log(f"evaluation done ({len(evaluate)} jobs)")
    results = aggregate(out, seeds, train_results, eval_results, modes=modes, techniques=techniques)
    results.update(scale=scale, overrides=overrides or {})
    storage.write_json(out / "results.json", results)
    if len(modes) == 2:
        save_paths(out, modes)
    from . import compare_plots
    compare_plots.draw_all(out, results)
    storage.write_text(out / "report.md", compare_plots.report_markdown(results))
    return results


__all__ = ["aggregate", "evaluation_starts", "run", "trajectory_divergence"]
