"""`pe-mujoco reproduce`: train all four techniques and regenerate the paper's figures and tables.

Output folder layout (each file written atomically as soon as its phase finishes):
    config.json                 the full run configuration (seed, scale, mode, every parameter)
    results.json                capture times, learning times, Q statistics
    report.md, tables.md        the paper's figures beside this run's; Tables I-III
    policies/*.json             Q(lambda) lookup tables and fuzzy controllers, loadable by `play`
    history/*.npz               per-episode / per-iteration learning curves
    trajectories.npz            paths from the evaluation start, one (plays + 1, 2, 3) array per technique
    figures/*.png               Fig. 5-10
    checkpoint/*.npz            each phase's state and random state, for --resume
    qlbgfc_<mode>.mp4           QLBGFC's pursuer and evader from the evaluation start (first 60 s)
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from . import figures, report
from ..control import policy_files
from ..core import files as storage
from ..core.config import EVADER, PURSUER, ROLES, RunConfig
from ..control.fuzzy import decision_table
from ..core.game import BatchedGame
from .checkpoint import Checkpoint
from ..learn import qlambda, qlbgfc, reward_ga
from ..learn.coevolution import CoevolutionResult
from ..control.policies import ClassicalPolicy, FuzzyPolicy, LookupTablePolicy, SharpTurnEvader
from ..control.rollout import play_games

TECHNIQUES = ("classical", "qlambda", "reward_ga", "qlbgfc")


def evaluate_pair(config: RunConfig, pursuer, evader, start):
    """One recorded game from `start` (x, y): (capture time in s or None, poses (plays + 1, 2, 3))."""
    game = BatchedGame(config.game, 1, config.mode, config.physics)
    try:
        rollout = play_games(game, pursuer, evader, np.asarray(start, dtype=float)[None, :], config.eval_plays, record=True)
    finally:
        game.close()
    capture = rollout.capture_time[0]
    return (float(capture) if np.isfinite(capture) else None), rollout.trajectory[: rollout.plays[0] + 1, 0]


def _resumable_stage(checkpoint: Checkpoint, name: str, rng, train, log) -> tuple[object, float]:
    """Run a GA stage that checkpoints every few iterations, or continue / reuse its checkpoint."""
    resume, seconds = None, 0.0
    if checkpoint.has(name):
        arrays, meta = checkpoint.load(name, rng)
        resume, seconds = CoevolutionResult.from_arrays(arrays, meta["iterations_done"]), meta["seconds"]
        if meta["done"]:
            return resume, seconds
        log(f"{name}: resuming at iteration {resume.iterations_done}")
    start = time.perf_counter()

    def save(result, done=False):
        checkpoint.save(name, rng, result.arrays(), iterations_done=result.iterations_done, done=done,
                        seconds=seconds + time.perf_counter() - start)
    result = train(resume, save)
    save(result, done=True)
    return result, seconds + time.perf_counter() - start


def train_all(config: RunConfig, out: Path, rng: np.random.Generator, options: dict, log) -> tuple:
    """The four techniques' training, checkpointed after each phase and every 10 GA iterations
    under out/checkpoint; a checkpoint found there is continued with its random state."""
    game, checkpoint = config.game, Checkpoint(out / "checkpoint")
    times = {}
    if checkpoint.has("phase1"):                                               # Algorithm 1
        arrays, meta = checkpoint.load("phase1", rng)
        phase1, times["phase1"] = qlambda.QLambdaResult.from_arrays(arrays, config.qlambda, game), meta["seconds"]
    else:
        start = time.perf_counter()
        phase1 = qlambda.train(game, config.qlambda, rng, **options)
        times["phase1"] = time.perf_counter() - start
        checkpoint.save("phase1", rng, phase1.arrays(), seconds=times["phase1"])
    log(f"phase 1 (Q(lambda)) done in {times['phase1']:.1f} s: {phase1.episode_captured.mean():.0%} of episodes ended in capture")
    if checkpoint.has("stage1"):                                               # Algorithm 2, stage 1
        arrays, meta = checkpoint.load("stage1", rng)
        stage1, times["stage1"] = qlbgfc.Stage1Result([arrays["pursuer"], arrays["evader"]], arrays["best_mse"]), meta["seconds"]
    else:
        start = time.perf_counter()
        stage1 = qlbgfc.stage1([phase1.lookup_table(PURSUER), phase1.lookup_table(EVADER)], game, config.stage1, rng,
                               quiet=options["quiet"])
        times["stage1"] = time.perf_counter() - start
        checkpoint.save("stage1", rng, {"pursuer": stage1.populations[PURSUER], "evader": stage1.populations[EVADER],
                                        "best_mse": stage1.best_mse}, seconds=times["stage1"])
    stage2, times["stage2"] = _resumable_stage(checkpoint, "stage2", rng, lambda resume, save: qlbgfc.stage2(
        stage1, game, config.stage2, rng, resume=resume, on_checkpoint=save, **options), log)
    log(f"phase 2 (QLBGFC stages 1, 2) done in {times['stage1'] + times['stage2']:.1f} s")
    baseline, times["reward_ga"] = _resumable_stage(checkpoint, "reward_ga", rng, lambda resume, save: reward_ga.train(
        game, config.reward_ga, rng, resume=resume, on_checkpoint=save, **options), log)
    log(f"reward-based GA done in {times['reward_ga']:.1f} s")
    return phase1, stage1, stage2, baseline, times


def run(config: RunConfig, out: Path, *, quiet: bool = True, log=print, video: dict | None = None, resume: bool = False) -> dict:
    """Train, evaluate and write everything into `out`; returns the results dict.

    resume=True continues the run whose checkpoints are in out/checkpoint (with its config.json);
    otherwise any earlier checkpoint there is discarded and the run starts over.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if resume:
        saved = out / "config.json"
        if not saved.is_file():
            raise FileNotFoundError(f"nothing to resume in {out}: no config.json")
        config = RunConfig.from_dict(storage.read_json(saved))
    else:
        Checkpoint(out / "checkpoint").clear()
        storage.write_json(out / "config.json", config.to_dict())
    rng = np.random.default_rng(config.seed)
    game = config.game
    options = dict(mode=config.mode, physics=config.physics, quiet=quiet)
    phase1, stage1, stage2, baseline, learning_time = train_all(config, out, rng, options, log)
    tables = [phase1.lookup_table(PURSUER), phase1.lookup_table(EVADER)]
    controllers = stage2.best
    for role in (PURSUER, EVADER):
        name = ROLES[role]
        policy_files.save_lookup_table(out / "policies" / f"qlambda_{name}.json", role, tables[role]["action"],
                                  phase1.q_tables[role], game, config.qlambda)
        policy_files.save_controller(out / "policies" / f"qlbgfc_{name}.json", role, controllers[role], game, "qlbgfc")
        policy_files.save_controller(out / "policies" / f"stage1_{name}.json", role, stage1.best[role], game, "qlbgfc-stage1")
        policy_files.save_controller(out / "policies" / f"reward_ga_{name}.json", role, baseline.best[role], game, "reward_ga")
    storage.write_npz(out / "history" / "phase1.npz", q_norm=phase1.q_norm, q_min=phase1.q_min, q_max=phase1.q_max,
                      episode_plays=phase1.episode_plays, episode_captured=phase1.episode_captured,
                      visits_pursuer=phase1.visits[PURSUER], visits_evader=phase1.visits[EVADER])
    storage.write_npz(out / "history" / "stage1.npz", best_mse=stage1.best_mse)
    for name, result in (("stage2", stage2), ("reward_ga", baseline)):
        storage.write_npz(out / "history" / f"{name}.npz", best_fitness=result.best_fitness,
                          mean_fitness=result.mean_fitness, starts=result.starts)

    # Evaluation from the paper's start (Fig. 7, 8)
    players = {
        "classical": (ClassicalPolicy(PURSUER, game), ClassicalPolicy(EVADER, game)),
        "qlambda": tuple(LookupTablePolicy(r, tables[r]["action"], config.qlambda) for r in (PURSUER, EVADER)),
        "reward_ga": tuple(FuzzyPolicy(r, baseline.best[r], game) for r in (PURSUER, EVADER)),
        "qlbgfc": tuple(FuzzyPolicy(r, controllers[r], game) for r in (PURSUER, EVADER)),
    }
    eval_start = game.eval_evader_start
    capture_time, paths = {}, {}
    for name, (pursuer, evader) in players.items():
        capture_time[name], paths[name] = evaluate_pair(config, pursuer, evader, eval_start)
    sharp_time, paths["classical_vs_sharp_turn"] = evaluate_pair(config, ClassicalPolicy(PURSUER, game), SharpTurnEvader(game),
                                                                 eval_start)
    storage.write_npz(out / "trajectories.npz", **paths)

    results = {
        "mode": config.mode, "scale": config.scale, "seed": config.seed,
        "eval_start": list(eval_start), "eval_horizon_s": config.eval_plays * game.control_period,
        "capture_time_s": capture_time,
        "baselines": {"classical_vs_sharp_turn_s": sharp_time},
        "learning_time_s": learning_time,
        "q_norm_final": {ROLES[r]: float(phase1.q_norm[-1, r]) for r in (PURSUER, EVADER)},
        "q_range": {ROLES[r]: [float(phase1.q_min[:, r].min()), float(phase1.q_max[:, r].max())] for r in (PURSUER, EVADER)},
        "q_range_final": {ROLES[r]: [float(phase1.q_min[-1, r]), float(phase1.q_max[-1, r])] for r in (PURSUER, EVADER)},
        "phase1_capture_rate": float(phase1.episode_captured.mean()),
        "stage1_mse_final": {ROLES[r]: float(stage1.best_mse[-1, r]) for r in (PURSUER, EVADER)},
        "path_gap_to_classical_m": {name: figures.path_gap(paths[name], paths["classical"]) for name in TECHNIQUES[1:]},
        "decision_tables": {ROLES[r]: decision_table(controllers[r]) for r in (PURSUER, EVADER)},
    }
    if video is not None:
        from ..envs.render import write_chase_video
        seconds = video.pop("max_seconds", None) or 60.0
        name = f"qlbgfc_{config.mode}.mp4"
        write_chase_video(out / name, [(paths["qlbgfc"], capture_time["qlbgfc"], config.mode)], labels=("QLBGFC", "QLBGFC"),
                          game=game, max_seconds=seconds, **video)
        results["video"] = name
        log(f"wrote {out / name}")
    storage.write_json(out / "results.json", results)
    figures.draw_all(out, results)
    storage.write_text(out / "tables.md", report.tables_markdown(results, config, controllers))
    storage.write_text(out / "report.md", report.report_markdown(results, config))
    return results
