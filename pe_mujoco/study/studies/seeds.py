"""`pe-mujoco reproduce --out DIR --seeds K`: the paper pipeline for seeds 0 ... K-1, as jobs
(in parallel, resumable, on the local pool or Ray, by :mod:`pe_mujoco.study.runs.jobs`), and the
figures over seeds.

    DIR/seed_N/          one `reproduce` run (:func:`pe_mujoco.study.studies.reproduce.run`), unchanged,
                         plus heldout.json (every held-out game's capture time)
    DIR/summary.json     per seed and over seeds (mean with a 95% Student-t interval)
    DIR/summary.md       the same in words and tables, the across-seeds figures first
                         (:mod:`pe_mujoco.study.reports.seeds`)
    DIR/seeds.json       the study's settings (scale, mode, overrides), for --resume
    DIR/jobs/seed_N/     each seed job's result.json (a finished job is skipped on --resume)

What is measured, per seed:
    capture_time_s       from the paper's start (6, 7), each technique's pursuer against its own
                         evader (None: the evader escaped within the horizon)
    heldout              on HELDOUT_STARTS fixed random starts (the training distribution: bearing
                         U[-pi, pi), distance U[game.train_start_distance], by default U[2, 10] m,
                         drawn from default_rng(HELDOUT_SEED), so the same for every seed and
                         technique and apart from the training's and
                         the GA validation's streams), for every pursuer technique against every
                         evader technique, classical included: key "<pursuer>_vs_<evader>", each
                         {capture_rate, capture_time_mean_s, captured, escaped, failed, games}. An
                         escape counts in the rate (as no capture); a failed game (diverged physics)
                         is neither and is left out of the rate. capture_time_mean_s is the mean
                         over the captures (None when there is none). Horizon: config.eval_plays.
                         Every pursuer also meets the FIXED_EVADERS (the sharp-turn evader, which no
                         technique trains against): key "<pursuer>_vs_sharp-turn".
    path_gap_to_classical_m   mean distance (m) of each learned technique's paths from the classical
                         strategy's (metrics.mean_path_distance): from (6, 7) and averaged over
                         the held-out starts
    selection            the GA stages' reported controllers under both GAConfig.select options,
                         on the same training run (selection does not change training): the
                         held-out figures of the QLBGFC and reward-based GA pairs under each
"""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from ...control.policies import FuzzyPolicy, SharpTurnEvader
from ...control.rollout import Rollout, play_games
from ...control.teams import TeamPlayers, play_team_games
from ...core import files as storage
from ...core.config import EVADER, PURSUER, RunConfig, preset, with_overrides
from ...core.errors import ConfigError
from ...core.game import BatchedGame
from ...core.team_game import TeamGame
from ...learn.coevolution import capture_time_fitness, parents_kept, reward_fitness, select_controllers
from .. import metrics as stats
from ..pipeline import driver
from ..pipeline import techniques as tech
from ..reports import reproduce as report
from ..reports.seeds import seed_name, summary_markdown
from ..runs import jobs as job_runner
from ..runs import outdir

HELDOUT_SEED = 2009_0611            # the held-out starts' own stream (training: seed / [seed, 1]; GA validation: its own)
HELDOUT_STARTS = 200
SELECT_OPTIONS = ("validation", "last")
STUDY_OUTPUTS = outdir.SEEDS_OUTPUTS     # what a seeds study writes (a fresh run moves every pe-mujoco output aside)
FIXED_EVADERS = {"sharp-turn": SharpTurnEvader}      # evaders every pursuer meets on the held-out starts
SELECTION_KEYS = ("qlbgfc_vs_classical", "classical_vs_qlbgfc", "reward_ga_vs_classical", "classical_vs_reward_ga",
                  "qlbgfc_vs_qlbgfc", "reward_ga_vs_reward_ga")


def heldout_starts(game_config, count: int = HELDOUT_STARTS) -> np.ndarray:
    """(count, 2) evader starts of the training distribution, fixed by HELDOUT_SEED; for a team
    game (count, R, 3) team starts drawn for its size (:meth:`TeamGame.random_starts`)."""
    if game_config.is_team:
        return TeamGame(game_config, count).random_starts(np.random.default_rng(HELDOUT_SEED), count)
    game = BatchedGame(game_config, 1)
    try:
        return game.random_evader_starts(np.random.default_rng(HELDOUT_SEED), count)
    finally:
        game.close()


# --- one seed -------------------------------------------------------------------------------------
def outcome(capture_time, failed=None) -> dict:
    """Capture rate and mean capture time of a batch of games: NaN = escape; failed games are
    neither a capture nor an escape."""
    times = np.asarray(capture_time, dtype=float)
    failed = np.zeros(times.shape, dtype=bool) if failed is None else np.asarray(failed, dtype=bool)
    counts = stats.capture_rate(times, failed)
    captured = np.isfinite(times) & ~failed
    return {"capture_rate": counts["rate"],
            "capture_time_mean_s": float(times[captured].mean()) if captured.any() else None,
            "captured": counts["captured"], "escaped": counts["escaped"], "failed": counts["failed"],
            "failed_games": np.flatnonzero(failed).tolist(), "games": counts["games"]}


class HeldoutGames:
    """Games from the held-out starts in config.mode, one batched game reused for every matchup."""

    def __init__(self, config: RunConfig, starts: np.ndarray):
        self.config, self.starts = config, np.asarray(starts, dtype=float)
        game = TeamGame if config.game.is_team else BatchedGame
        self.game = game(config.game, len(self.starts), config.mode, config.physics)

    def play(self, pursuer, evader, *, record: bool = False):
        """The games' rollout (its `failed` (B,) marks the games that failed). A team game's: each
        team sharing its role's policy, the capture time the team's, the rewards each team's sum."""
        if not self.config.game.is_team:
            return play_games(self.game, pursuer, evader, self.starts, self.config.eval_plays, record=record)
        game_config, n = self.config.game, self.config.game.pursuers
        played = play_team_games(self.game, TeamPlayers(game_config, pursuer, evader), self.starts, self.config.eval_plays,
                                 record=record)
        reward = np.stack([played.reward_sum[:, :n].sum(axis=1), played.reward_sum[:, n:].sum(axis=1)], axis=1)
        return Rollout(played.team_time, reward, played.plays, played.trajectories, played.failed,
                       self.game.failure_reason.copy())

    def close(self) -> None:
        self.game.close()


def evaluate_heldout(config: RunConfig, players: dict, starts: np.ndarray,
                     fixed_evaders: dict | None = None) -> tuple[dict, dict, dict]:
    """(heldout {matchup: outcome}, capture times {matchup: list}, path gap {technique: m}) of
    every pursuer against every evader of `players` {technique: (pursuer, evader)}, then against
    each evader policy of `fixed_evaders` {name: policy}."""
    fixed_evaders = fixed_evaders or {}
    games = HeldoutGames(config, starts)
    heldout, times, gaps = {}, {}, {}
    try:
        recorded = {}
        for name in players:                      # self-play recorded, for the path gaps
            rollout = games.play(*players[name], record=True)
            recorded[name] = rollout
            key = tech.matchup_key(name, name)
            heldout[key], times[key] = outcome(rollout.capture_time, rollout.failed), rollout.capture_time.tolist()
        if "classical" in recorded:
            gaps = {name: stats.mean_path_distance_over_games(recorded[name], recorded["classical"])
                    for name in players if name != "classical"}
        recorded.clear()
        for pursuer in players:
            for evader in players:
                key = tech.matchup_key(pursuer, evader)
                if key not in heldout:
                    rollout = games.play(players[pursuer][PURSUER], players[evader][EVADER])
                    heldout[key], times[key] = outcome(rollout.capture_time, rollout.failed), rollout.capture_time.tolist()
            for name, evader in fixed_evaders.items():
                key = tech.matchup_key(pursuer, name)
                rollout = games.play(players[pursuer][PURSUER], evader)
                heldout[key], times[key] = outcome(rollout.capture_time, rollout.failed), rollout.capture_time.tolist()
    finally:
        games.close()
    order = [tech.matchup_key(p, e) for p in players for e in (*players, *fixed_evaders)]
    return {k: heldout[k] for k in order}, {k: times[k] for k in order}, gaps


def selected_controllers(result, stage: str, config: RunConfig, option: str) -> list[np.ndarray]:
    """[pursuer, evader] fuzzy parameters of a finished GA stage ("stage2" or "reward_ga") under
    select = option, from its final populations (the same training run)."""
    ga = getattr(config, stage)
    if option == ga.select:
        return result.best
    if option == "last":
        return result.last
    fitness = capture_time_fitness(ga.plays * config.game.control_period) if stage == "stage2" else reward_fitness
    minimize = (True, False) if stage == "stage2" else (False, False)
    chosen, _ = select_controllers(result.populations, config.game, dataclasses.replace(ga, select="validation"),
                                   fitness, minimize, mode=config.mode, physics=config.physics,
                                   ranked_rows=parents_kept(ga))
    return [result.populations[PURSUER][chosen[PURSUER]], result.populations[EVADER][chosen[EVADER]]]


def evaluate_selection(config: RunConfig, trained: dict, starts: np.ndarray, heldout: dict) -> dict:
    """{option: {key: outcome}} for SELECTION_KEYS under both select options; the configured option's
    figures are those of `heldout`, the other's are played here."""
    default = config.stage2.select
    if config.reward_ga.select != default:
        default = None                            # mixed settings: play both options
    classical = driver.policies_of("classical", trained, config)
    games = HeldoutGames(config, starts)
    results = {}
    try:
        for option in SELECT_OPTIONS:
            if option == default:
                results[option] = {key: heldout[key] for key in SELECTION_KEYS}
                continue
            pairs = {"classical": classical}
            for name, (run, stage) in (("qlbgfc", (trained["qlbgfc"].stage2, "stage2")),
                                       ("reward_ga", (trained["reward_ga"].reward_ga, "reward_ga"))):
                params = selected_controllers(run, stage, config, option)
                pairs[name] = tuple(FuzzyPolicy(r, params[r], config.game) for r in (PURSUER, EVADER))
            entry = {}
            for key in SELECTION_KEYS:
                pursuer, evader = tech.parse_matchup_key(key)
                rollout = games.play(pairs[pursuer][PURSUER], pairs[evader][EVADER])
                entry[key] = outcome(rollout.capture_time, rollout.failed)
            results[option] = entry
    finally:
        games.close()
    return results


def seed_job(folder: Path, *, config: dict, out: str, resume: bool = False, video: dict | None = None,
             quiet: bool = True) -> dict:
    """One seed: the whole `reproduce` run into `out` (continued from its checkpoints when resume),
    then the held-out evaluation. Returns the seed's summary entry."""
    from . import reproduce
    config = RunConfig.from_dict(config)
    out = Path(out)
    resume = resume and (out / "config.json").is_file()
    results = reproduce.run(config, out, quiet=quiet, log=lambda *a: None, video=dict(video) if video else None,
                            resume=resume)
    config = RunConfig.from_dict(storage.read_json(out / "config.json"))
    trained = driver.train_all(tech.LEARNED, config, out / "checkpoint", resume=True)   # reloads the checkpoints
    players = {name: driver.policies_of(name, trained, config) for name in tech.NAMES}
    starts = heldout_starts(config.game)
    heldout, times, gaps = evaluate_heldout(config, players, starts,
                                            {name: policy(config.game) for name, policy in FIXED_EVADERS.items()})
    selection = evaluate_selection(config, trained, starts, heldout)
    chosen = {"stage1": trained["qlbgfc"].stage1.chosen, "stage2": trained["qlbgfc"].stage2.chosen,
              "reward_ga": trained["reward_ga"].reward_ga.chosen}
    storage.write_json(out / "heldout.json", {"seed": config.seed, "mode": config.mode, "starts": starts.tolist(),
                                              "horizon_s": config.eval_plays * config.game.control_period,
                                              "capture_time_s": times,      # null: an escape, or a failed game
                                              "failed_games": {k: v["failed_games"] for k, v in heldout.items()}})
    return {"seed": config.seed, "capture_time_s": results["capture_time_s"], "outcome": results.get("outcome", {}),
            "heldout": heldout,
            "path_gap_to_classical_m": {"eval_start": results["path_gap_to_classical_m"], "heldout": gaps},
            "selection": {"select": {s: getattr(config, s).select for s in ("stage1", "stage2", "reward_ga")},
                          "chosen": {k: (None if v is None else [int(i) for i in v]) for k, v in chosen.items()},
                          "heldout": selection},
            "learning_time_s": results["learning_time_s"],
            "q": {"q_norm_final": results["q_norm_final"], "q_range": results["q_range"],
                  "q_range_final": results["q_range_final"]}}


# --- over seeds -----------------------------------------------------------------------------------
def _over_seeds(values) -> dict:
    """mean_ci of the seeds' values (None skipped), with min and max."""
    finite = [float(v) for v in values if v is not None and math.isfinite(v)]
    entry = stats.mean_ci(finite)
    entry.update(min=min(finite) if finite else None, max=max(finite) if finite else None)
    return entry


def aggregate(per_seed: list[dict]) -> dict:
    """The same figures over seeds: each a mean with a 95% interval (and min, max)."""
    names = list(per_seed[0]["capture_time_s"])
    capture = {}
    for name in names:
        values = [entry["capture_time_s"][name] for entry in per_seed]
        outcomes = [entry.get("outcome", {}).get(name, "escaped" if v is None else "captured")
                    for entry, v in zip(per_seed, values)]
        capture[name] = {**_over_seeds(values), "escapes": outcomes.count("escaped"), "failed": outcomes.count("failed")}
    heldout = {}
    for key in per_seed[0]["heldout"]:
        heldout[key] = {field: _over_seeds([entry["heldout"][key][field] for entry in per_seed])
                        for field in ("capture_rate", "capture_time_mean_s")}
        heldout[key]["failed"] = sum(entry["heldout"][key]["failed"] for entry in per_seed)
    gaps = {where: {name: _over_seeds([entry["path_gap_to_classical_m"][where].get(name) for entry in per_seed])
                    for name in per_seed[0]["path_gap_to_classical_m"][where]}
            for where in ("eval_start", "heldout")}
    selection = {option: {key: {field: _over_seeds([entry["selection"]["heldout"][option][key][field] for entry in per_seed])
                                for field in ("capture_rate", "capture_time_mean_s")}
                          for key in SELECTION_KEYS}
                 for option in SELECT_OPTIONS}
    return {"capture_time_s": capture, "heldout": heldout, "path_gap_to_classical_m": gaps, "selection": selection}


def summarize(per_seed: list[dict], settings: dict, horizon_s: float, starts: int = HELDOUT_STARTS) -> dict:
    per_seed = sorted(per_seed, key=lambda entry: entry["seed"])
    keep = ("seed", "capture_time_s", "outcome", "heldout", "path_gap_to_classical_m", "selection", "learning_time_s", "q",
            "wall_time_s")
    return {"seeds": [entry["seed"] for entry in per_seed], "mode": settings["mode"], "scale": settings["scale"],
            "overrides": settings.get("overrides", {}), "heldout_starts": starts, "heldout_seed": HELDOUT_SEED,
            "horizon_s": horizon_s, "per_seed": [{k: entry[k] for k in keep if k in entry} for entry in per_seed],
            "aggregate": aggregate(per_seed)}


# --- the study ------------------------------------------------------------------------------------
def seed_jobs(out: Path, settings: dict, seeds: int, *, resume: bool, video: dict | None, threads: int | None) -> list:
    jobs = []
    for seed in range(seeds):
        config = with_overrides(preset(settings["scale"], seed=seed, mode=settings["mode"]), settings.get("overrides", {}))
        if threads and "physics.threads" not in settings.get("overrides", {}):
            config = with_overrides(config, {"physics.threads": threads})
        folder = Path(out) / seed_name(seed)
        jobs.append(job_runner.Job(seed_name(seed), "pe_mujoco.study.studies.seeds:seed_job",
                                   dict(config=config.to_dict(), out=str(folder), resume=bool(resume), video=video),
                                   fingerprint=outdir.config_fingerprint(config)))
    return jobs


def run(out: Path, *, seeds: int, scale: str = "paper", mode: str = "kinematic", overrides: dict | None = None,
        backend: str = "local", address: str | None = None, workers: int | None = None, video: dict | None = None,
        quiet: bool = True, log=print, resume: bool = False) -> dict:
    """Every seed's reproduce run as a job, then summary.json and summary.md; returns the summary.

    resume=True keeps the finished seed jobs, continues an unfinished one from its checkpoints, and
    uses the scale, mode and overrides saved in out/seeds.json (seeds may grow); otherwise the
    earlier outputs (jobs, seed folders, summaries) are moved aside into out/previous-<time>/ and
    every seed starts over. The study holds out's lock while it runs (see outdir)."""
    if not isinstance(seeds, int) or isinstance(seeds, bool) or seeds < 1:
        raise ConfigError(f"--seeds must be an integer >= 1, got {seeds!r}")
    job_runner.check_backend(backend, address)
    workers = job_runner.default_workers() if workers is None else workers
    if not isinstance(workers, int) or isinstance(workers, bool) or workers < 1:
        raise ConfigError(f"--jobs must be an integer >= 1, got {workers!r}")
    out = Path(out)
    settings = {"scale": scale, "mode": mode, "overrides": dict(overrides or {})}
    saved = out / "seeds.json"
    if resume:
        outdir.check_resume(out, "reproduce --seeds")   # a folder of another subcommand is refused
        if not saved.is_file():
            raise FileNotFoundError(f"nothing to resume in {out}: no seeds.json")
        settings = {key: storage.read_json(saved)[key] for key in ("scale", "mode", "overrides")}
    config = with_overrides(preset(settings["scale"], seed=0, mode=settings["mode"]), settings["overrides"])   # validates
    threads = max(1, job_runner.default_workers() // max(1, min(workers, seeds)))
    jobs = seed_jobs(out, settings, seeds, resume=resume, video=video, threads=threads)
    with outdir.door(out, "reproduce --seeds", settings=settings, resume=resume, log=log):
        storage.write_json(saved, {**settings, "seeds": seeds, "backend": backend})
        submit = job_runner.submitter(backend, address, quiet=quiet)
        try:
            per_seed = job_runner.run_jobs(jobs, out, workers=workers, quiet=quiet, desc=f"reproduce: {seeds} seeds",
                                           submit=submit)
        finally:
            job_runner.shutdown(backend, address)
        summary = summarize(per_seed, settings, config.eval_plays * config.game.control_period)
        storage.write_json(out / "summary.json", summary)
        storage.write_text(out / "summary.md", summary_markdown(summary, config.game))
        rewrite_seed_reports(out, summary)
    log(f"wrote {out / 'summary.json'}, {out / 'summary.md'}")
    return summary


def rewrite_seed_reports(out: Path, summary: dict) -> None:
    """Each seed's report.md again, led by the figures over all seeds."""
    for seed in summary["seeds"]:
        folder = Path(out) / seed_name(seed)
        results = storage.read_json(folder / "results.json")
        config = RunConfig.from_dict(storage.read_json(folder / "config.json"))
        storage.write_text(folder / "report.md", report.report_markdown(results, config, across_seeds=summary))


__all__ = ["HELDOUT_SEED", "HELDOUT_STARTS", "aggregate", "evaluate_heldout", "heldout_starts", "outcome", "run",
           "seed_job", "summarize"]
