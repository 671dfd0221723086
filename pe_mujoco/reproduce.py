"""`pe-mujoco reproduce`: train all four techniques and regenerate the paper's figures and tables.

Output folder layout (each file written atomically as soon as its phase finishes):
    config.json                 the full run configuration (seed, scale, mode, every parameter)
    results.json                capture times, learning times, Q statistics
    report.md, tables.md        the paper's figures beside this run's; Tables I-III
    policies/*.json             Q(lambda) lookup tables and fuzzy controllers, loadable by `play`
    history/*.npz               per-episode / per-iteration learning curves
    trajectories.npz            paths from the evaluation start, one (plays + 1, 2, 3) array per technique
    figures/*.png               Fig. 5-10
    qlbgfc_<mode>.mp4           QLBGFC's pursuer and evader from the evaluation start (first 60 s)
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from . import figures, report, storage
from .config import EVADER, PURSUER, ROLES, RunConfig
from .game import BatchedGame
from .learn import qlambda, qlbgfc, reward_ga
from .policies import ClassicalPolicy, FuzzyPolicy, LookupTablePolicy, SharpTurnEvader
from .rollout import play_games

TECHNIQUES = ("classical", "qlambda", "reward_ga", "qlbgfc")


def evaluate_pair(config: RunConfig, pursuer, evader, start, *, simulator_options: dict | None = None):
    """One recorded game from `start` (x, y): (capture time in s or None, poses (plays + 1, 2, 3))."""
    game = BatchedGame(config.game, 1, config.mode, **(simulator_options or {}))
    try:
        rollout = play_games(game, pursuer, evader, np.asarray(start, dtype=float)[None, :], config.eval_plays, record=True)
    finally:
        game.close()
    capture = rollout.capture_time[0]
    return (float(capture) if np.isfinite(capture) else None), rollout.trajectory[: rollout.plays[0] + 1, 0]


def run(config: RunConfig, out: Path, *, quiet: bool = True, simulator_options: dict | None = None,
        log=print, video: dict | None = None) -> dict:
    """Train, evaluate and write everything into `out`; returns the results dict."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    storage.write_json(out / "config.json", config.to_dict())
    rng = np.random.default_rng(config.seed)
    game = config.game
    options = dict(mode=config.mode, simulator_options=simulator_options, quiet=quiet)

    # Phase 1: Q(lambda) for both robots (Algorithm 1)
    start = time.perf_counter()
    phase1 = qlambda.train(game, config.qlambda, rng, **options)
    learning_time = {"phase1": time.perf_counter() - start}
    tables = [phase1.lookup_table(PURSUER), phase1.lookup_table(EVADER)]
    for role in (PURSUER, EVADER):
        storage.save_lookup_table(out / "policies" / f"qlambda_{ROLES[role]}.json", role, tables[role]["action"],
                                  phase1.q_tables[role], game, config.qlambda)
    storage.write_npz(out / "history" / "phase1.npz", q_norm=phase1.q_norm, q_min=phase1.q_min, q_max=phase1.q_max,
                      episode_plays=phase1.episode_plays, episode_captured=phase1.episode_captured,
                      visits_pursuer=phase1.visits[PURSUER], visits_evader=phase1.visits[EVADER])
    log(f"phase 1 (Q(lambda)) done in {learning_time['phase1']:.1f} s: {phase1.episode_captured.mean():.0%} of episodes ended in capture")

    # Phase 2: stage 1 and stage 2 (Algorithm 2)
    result = qlbgfc.train(game, config.qlambda, config.stage1, config.stage2, rng, phase1=phase1, **options)
    learning_time.update(result.learning_time_s)
    for role in (PURSUER, EVADER):
        storage.save_controller(out / "policies" / f"qlbgfc_{ROLES[role]}.json", role, result.controllers[role], game, "qlbgfc")
        storage.save_controller(out / "policies" / f"stage1_{ROLES[role]}.json", role, result.stage1.best[role], game, "qlbgfc-stage1")
    storage.write_npz(out / "history" / "stage1.npz", best_mse=result.stage1.best_mse)
    storage.write_npz(out / "history" / "stage2.npz", best_fitness=result.stage2.best_fitness,
                      mean_fitness=result.stage2.mean_fitness, starts=result.stage2.starts)
    log(f"phase 2 (QLBGFC stages 1, 2) done in {learning_time['stage1'] + learning_time['stage2']:.1f} s")

    # The reward-based GA baseline
    start = time.perf_counter()
    baseline = reward_ga.train(game, config.reward_ga, rng, **options)
    learning_time["reward_ga"] = time.perf_counter() - start
    for role in (PURSUER, EVADER):
        storage.save_controller(out / "policies" / f"reward_ga_{ROLES[role]}.json", role, baseline.best[role], game, "reward_ga")
    storage.write_npz(out / "history" / "reward_ga.npz", best_fitness=baseline.best_fitness,
                      mean_fitness=baseline.mean_fitness, starts=baseline.starts)
    log(f"reward-based GA done in {learning_time['reward_ga']:.1f} s")

    # Evaluation from the paper's start (Fig. 7, 8)
    players = {
        "classical": (ClassicalPolicy(PURSUER, game), ClassicalPolicy(EVADER, game)),
        "qlambda": tuple(LookupTablePolicy(r, tables[r]["action"], config.qlambda) for r in (PURSUER, EVADER)),
        "reward_ga": tuple(FuzzyPolicy(r, baseline.best[r], game) for r in (PURSUER, EVADER)),
        "qlbgfc": tuple(FuzzyPolicy(r, result.controllers[r], game) for r in (PURSUER, EVADER)),
    }
    eval_start = game.eval_evader_start
    capture_time, paths = {}, {}
    for name, (pursuer, evader) in players.items():
        capture_time[name], paths[name] = evaluate_pair(config, pursuer, evader, eval_start, simulator_options=simulator_options)
    sharp_time, paths["classical_vs_sharp_turn"] = evaluate_pair(config, ClassicalPolicy(PURSUER, game), SharpTurnEvader(game),
                                                                 eval_start, simulator_options=simulator_options)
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
        "stage1_mse_final": {ROLES[r]: float(result.stage1.best_mse[-1, r]) for r in (PURSUER, EVADER)},
        "path_gap_to_classical_m": {name: figures.path_gap(paths[name], paths["classical"]) for name in TECHNIQUES[1:]},
        "decision_tables": {ROLES[r]: report.decision_table_dict(result.controllers[r]) for r in (PURSUER, EVADER)},
    }
    if video is not None:
        from .render import write_chase_video
        seconds = video.pop("max_seconds", None) or 60.0
        name = f"qlbgfc_{config.mode}.mp4"
        write_chase_video(out / name, [(paths["qlbgfc"], capture_time["qlbgfc"], config.mode)], labels=("QLBGFC", "QLBGFC"),
                          game=game, max_seconds=seconds, **video)
        results["video"] = name
        log(f"wrote {out / name}")
    storage.write_json(out / "results.json", results)
    figures.draw_all(out, results, config)
    storage.write_text(out / "tables.md", report.tables_markdown(results, config, result.controllers))
    storage.write_text(out / "report.md", report.report_markdown(results, config))
    return results
