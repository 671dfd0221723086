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

Before any work the configuration, the video settings and `out` are validated (see
:mod:`pe_mujoco.study.runs.validation`); the run then holds out's lock (see
:mod:`pe_mujoco.study.runs.outdir`). A fresh run moves the earlier outputs of a run in `out` aside
into out/previous-<UTC time>/; resume=True continues the run of out/config.json and refuses a
`config` that differs from it (physics.threads aside), naming the parameters.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ...control.fuzzy import decision_table
from ...control.policies import ClassicalPolicy, SharpTurnEvader
from ...control.teams import TeamPlayers
from ...core import files as storage
from ...core.config import EVADER, PURSUER, ROLES, RunConfig
from ..metrics import mean_path_distance
from ..pipeline import driver
from ..pipeline import techniques as tech
from ..reports import figures
from ..reports import reproduce as report
from ..runs import outdir, validation
from . import play
from .play import evaluate_pair  # noqa: F401  (re-exported; called through `play` so a patched one is seen)

TECHNIQUES = tech.NAMES
__all__ = ["TECHNIQUES", "evaluate_pair", "resume_config", "run"]


def run(config: RunConfig, out: Path, *, quiet: bool = True, log=print, video: dict | None = None, resume: bool = False) -> dict:
    """Train (by :func:`driver.train`), evaluate and write everything into `out`; returns the results dict.

    resume=True continues the run whose checkpoints are in out/checkpoint (with its config.json,
    which `config` must equal, physics.threads aside); otherwise the earlier outputs in `out` are
    moved aside and the run starts over.
    """
    out = Path(out)
    validation.check_run_config(config, teams=True)          # a team game learns as a 1v1 one does
    if video is not None:
        video = validation.check_video(video)
    outdir.check_folder(out)
    if resume:
        resumed = resume_config(out)
        differing = outdir.config_differences(resumed, config)
        if differing:
            raise outdir.ResumeMismatch(f"--resume continues the run in {out} with its saved configuration, and "
                                        f"this run's differs in {', '.join(differing)}; drop those settings, or "
                                        "start over without --resume")
        config = RunConfig.from_dict({**resumed.to_dict(), "physics": config.to_dict()["physics"]})
    with outdir.door(out, "reproduce", settings=config.to_dict(), resume=resume, log=log):
        if not resume:
            storage.write_json(out / "config.json", config.to_dict())
        return _run(config, out, quiet=quiet, log=log, video=video, resume=resume)


def resume_config(out: Path) -> RunConfig:
    """The saved configuration of the run in `out` (ConfigError naming a bad key; FileNotFoundError
    when there is none)."""
    outdir.check_resume(out, "reproduce")                # a folder of another subcommand is refused
    saved = Path(out) / "config.json"
    if not saved.is_file():
        raise FileNotFoundError(f"nothing to resume in {out}: no config.json")
    return validation.check_run_config(outdir.load_run_config(saved), teams=True)


def _run(config: RunConfig, out: Path, *, quiet: bool, log, video: dict | None, resume: bool) -> dict:
    game = config.game
    trained = driver.train_all(tech.LEARNED, config, out / "checkpoint", quiet=quiet, log=log, resume=resume)
    learning_time = {}
    for result in trained.values():
        learning_time.update(result.learning_time_s)
        result.save_policies(out / "policies", config)
    qlbgfc_run, reward_run = trained["qlbgfc"], trained["reward_ga"]
    phase1, stage1, stage2, baseline = qlbgfc_run.phase1, qlbgfc_run.stage1, qlbgfc_run.stage2, reward_run.reward_ga
    controllers = stage2.best
    columns = phase1.role_columns()            # [pursuer, evader]: a team's shared tables (member 0's, one per robot)
    q_norm, q_min, q_max = phase1.q_norm[:, columns], phase1.q_min[:, columns], phase1.q_max[:, columns]
    storage.write_npz(out / "history" / "phase1.npz", q_norm=q_norm, q_min=q_min, q_max=q_max,
                      episode_plays=phase1.episode_plays, episode_captured=phase1.episode_captured,
                      visits_pursuer=phase1.visits[columns[PURSUER]], visits_evader=phase1.visits[columns[EVADER]])
    storage.write_npz(out / "history" / "stage1.npz", best_mse=stage1.best_mse)
    for name, result in (("stage2", stage2), ("reward_ga", baseline)):
        storage.write_npz(out / "history" / f"{name}.npz", best_fitness=result.best_fitness,
                          mean_fitness=result.mean_fitness, starts=result.starts)

    # Evaluation from the paper's start (Fig. 7, 8)
    players = {name: driver.policies_of(name, trained, config) for name in tech.NAMES}
    sharp_key = tech.matchup_key("classical", "sharp_turn")
    players[sharp_key] = (ClassicalPolicy(PURSUER, game), SharpTurnEvader(game))
    eval_start = game.eval_evader_start
    capture_time, paths, failures, team = {}, {}, {}, {}
    for name, (pursuer, evader) in players.items():
        if game.is_team:                   # each team shares its role's controller, toward its assigned opponents
            played = play.evaluate_team(config, TeamPlayers(game, pursuer, evader))
            capture_time[name], paths[name], failure = played.team_time_s, played.path, played.failure
            team[name] = {"capture_time_s": played.capture_times_s, "captured_by": played.captured_by}
        else:
            capture_time[name], paths[name], failure = play.evaluate_pair(config, pursuer, evader, eval_start)
        if failure:
            failures[name] = failure
    sharp_time = capture_time.pop(sharp_key)
    if failures:
        log(f"warning: {len(failures)} evaluation game(s) failed (diverged physics), reported as failures: {sorted(failures)}")
    storage.write_npz(out / "trajectories.npz", **paths)

    results = {
        "mode": config.mode, "scale": config.scale, "seed": config.seed,
        "eval_start": list(eval_start), "eval_horizon_s": config.eval_plays * game.control_period,
        "capture_time_s": capture_time,       # null: the evader escaped, or the game failed (see outcome)
        "outcome": {name: "failed" if name in failures else "captured" if capture_time[name] is not None else "escaped"
                    for name in capture_time},
        "failures": failures,                 # technique (or matchup) -> why its game failed
        "baselines": {f"{sharp_key}_s": sharp_time},
        "learning_time_s": learning_time,
        "q_norm_final": {ROLES[r]: float(q_norm[-1, r]) for r in (PURSUER, EVADER)},
        "q_range": {ROLES[r]: [float(q_min[:, r].min()), float(q_max[:, r].max())] for r in (PURSUER, EVADER)},
        "q_range_final": {ROLES[r]: [float(q_min[-1, r]), float(q_max[-1, r])] for r in (PURSUER, EVADER)},
        # the episodes (1-based) where the training range's min and max were reached, and the range after episode 1
        "q_range_episode": {ROLES[r]: [int(q_min[:, r].argmin()) + 1, int(q_max[:, r].argmax()) + 1]
                            for r in (PURSUER, EVADER)},
        "q_range_after_episode1": {ROLES[r]: ([float(q_min[1:, r].min()), float(q_max[1:, r].max())]
                                              if len(q_min) > 1 else None) for r in (PURSUER, EVADER)},
        "phase1_capture_rate": phase1.capture_rate,             # failed episodes (physics) apart
        "phase1_failed_episodes": int(phase1.episode_failed.sum()),
        "stage1_mse_final": {ROLES[r]: float(stage1.best_mse[-1, r]) for r in (PURSUER, EVADER)},
        # a failed game has no path to compare: no gap (None) where it or the classical game failed
        "path_gap_to_classical_m": {name: None if name in failures or "classical" in failures
                                    else mean_path_distance(paths[name], paths["classical"]) for name in tech.LEARNED},
        "decision_tables": {ROLES[r]: decision_table(controllers[r]) for r in (PURSUER, EVADER)},
    }
    if game.is_team:                       # each evader's capture time and captor, and the team's sizes and rules
        results["team"] = {"pursuers": game.pursuers, "evaders": game.evaders, "end": game.end,
                           "assignment": game.assignment, "sharing": config.qlambda.sharing,
                           "starts": [list(pose) for pose in game.start_poses()], "games": team}
    if video is not None:
        from ...envs import render
        seconds = video.pop("max_seconds", None) or 60.0
        name = f"qlbgfc_{config.mode}.mp4"
        with play.writing_video(out / name):
            caught = ([np.nan if t is None else t for t in team["qlbgfc"]["capture_time_s"]] if game.is_team
                      else capture_time["qlbgfc"])
            render.write_chase_video(out / name, [(paths["qlbgfc"], caught, config.mode)],
                                     labels=("QLBGFC", "QLBGFC"), game=game, physics=config.physics, max_seconds=seconds,
                                     **video)
        results["video"] = name
        log(f"wrote {out / name}")
    storage.write_json(out / "results.json", results)
    figures.draw_all(out, results)
    storage.write_text(out / "tables.md", report.tables_markdown(results, config, controllers))
    storage.write_text(out / "report.md", report.report_markdown(results, config))
    return results
