"""`pe-mujoco teams`: what team size changes, over seeds, on held-out starts, ideal against physics.

For each team size (1v1, 2v1, 3v1, 2v2 by default), training mode and seed, each learned
technique is trained in team games of that size (:func:`pe_mujoco.study.pipeline.driver.train`,
one job per trainer x size x mode x seed: :func:`~pe_mujoco.study.studies.compare.train_job`).
Every size is then evaluated in every mode (physics twice: cars passing through each other, and
colliding) on held-out team starts drawn for that size from a stream of their own
(:func:`held_out_starts`), never the training's:

* the team-trained pursuers (each team sharing its role's controller) against the classical
  evader, the sharp-turn evader and their own co-trained learned evaders (`evaders`);
* the same techniques trained in 1v1 games and transferred: each robot runs its role's 1v1
  controller toward its assigned opponent (the learned evader being the 1v1-trained one);
* the classical team against the classical and the sharp-turn evaders.

A game is captured when the team's capture time is a number (every evader caught under game.end =
all); a failed game (a diverged world) is neither and is counted apart. For each setting the study
gives the capture rate and the team capture time with 95% t-intervals over seeds and each seed's
figure (:func:`aggregate`), and writes results.json, report.md and figures/ (:mod:`pe_mujoco.study.reports.teams`).
Jobs are files (:mod:`pe_mujoco.study.runs.jobs`): the study runs them in parallel, locally or on
Ray, and `resume` continues where it stopped.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ...control import policy_files
from ...control.policies import ClassicalPolicy, SharpTurnEvader
from ...control.teams import TeamPlayers, play_team_games
from ...core import files as storage
from ...core.config import EVADER, MODES, PURSUER, ROLES, GameConfig, RunConfig, with_overrides
from ...core.errors import ConfigError
from ...core.team_game import TeamGame
from .. import metrics as stats
from ..pipeline import techniques as tech
from ..runs import jobs as job_runner
from ..runs import outdir, validation
from . import compare

SIZES = ("1v1", "2v1", "3v1", "2v2")
EVADER_KINDS = ("classical", "sharp-turn", "learned")
LEARNED = tech.LEARNED
HELD_OUT_SEED = 23_2010               # the held-out team starts' own stream (training: the run's seed)
SETTINGS_FLAGS = {"sizes": "--sizes", "seeds": "--seeds", "scale": "--scale", "modes": "--modes",
                  "techniques": "--techniques", "evaders": "--evaders", "starts": "--starts", "horizon_s": "--horizon",
                  "overrides": "--set"}


def parse_size(size: str) -> tuple[int, int]:
    """"2v1" -> (2, 1), or a ConfigError naming --sizes."""
    try:
        pursuers, evaders = (int(part) for part in str(size).lower().split("v"))
        GameConfig(pursuers=pursuers, evaders=evaders)
    except (ValueError, ConfigError):
        raise ConfigError(f"--sizes takes team sizes like 1v1,2v1,3v1,2v2 (pursuers v evaders, 1 to "
                          f"{GameConfig.MAX_TEAM} each), got {size!r}") from None
    return pursuers, evaders


# The study's quick scale, so that its default run (4 sizes x 2 modes x 3 seeds, every technique;
# a physics play of 3-4 cars costs 100-200x a kinematic one) finishes in 10 minutes on 2 cores: the
# quick preset with Q(lambda)'s episodes, the GA runs and their validation round robins cut, and
# fewer held-out games, shorter; --set, --starts and --horizon override each of them.
QUICK_BUDGET = {"qlambda.episodes": 60,
                **{f"{ga}.{name}": value for ga in ("stage1", "stage2", "reward_ga")
                   for name, value in (("candidates", 4), ("validation_starts", 10))},
                **{f"{ga}.{name}": 16 for ga in ("stage2", "reward_ga") for name in ("iterations", "population")}}
DEFAULT_STARTS = {"quick": 10, "paper": 40}          # held-out team starts per size
DEFAULT_HORIZON_S = {"quick": 30.0, "paper": 60.0}    # seconds per evaluation game


def size_config(scale: str, seed: int, mode: str, size: str, overrides: dict | None = None, threads: int | None = None,
                horizon_plays: int | None = None) -> RunConfig:
    """One job's configuration: the scale's (at quick, with QUICK_BUDGET), the overrides, and the team size."""
    pursuers, evaders = parse_size(size)
    budget = QUICK_BUDGET if scale == "quick" else {}
    overrides = {**budget, **dict(overrides or {}), "game.pursuers": pursuers, "game.evaders": evaders}
    return compare.study_config(scale, seed, mode, overrides, threads, horizon_plays, teams=True)


def held_out_starts(game: GameConfig, count: int) -> np.ndarray:
    """(count, R, 3) team starts of the training distribution for this team size, from their own
    stream: the same for every seed, technique and mode. The stream depends on the number of
    evaders only, so that 1v1, 2v1 and 3v1 put the evader at the same places (but where one is
    drawn again for starting too near a pursuer of the larger formation): the sizes are compared
    on the same games."""
    return TeamGame(game, count).random_starts(np.random.default_rng([HELD_OUT_SEED, game.evaders]))


def train_name(trainer: str, size: str, mode: str, seed: int) -> str:
    return f"train_{trainer}_{size}_{mode}_s{seed}"


def eval_name(size: str, mode: str, collide: bool, seed: int) -> str:
    return f"eval_{size}_{mode}{'_collide' if collide else ''}_s{seed}"


def setting_key(mode: str, collide: bool) -> str:
    """An evaluation setting: "kinematic", "physics", or "physics+collide" (cars collide)."""
    return mode + ("+collide" if collide else "")


def _learned_pair(study: Path, technique: str, techniques, size: str, train_mode: str, seed: int, game: GameConfig):
    folder = Path(study) / "jobs" / train_name(tech.trainer_of(technique, techniques), size, train_mode, seed)
    return tuple(policy_files.load_policy(str(folder / f"{technique}_{ROLES[r]}.json"), r, game) for r in (PURSUER, EVADER))


def eval_job(folder: Path, *, study: str, config: dict, size: str, collide: bool, train_modes, techniques, evaders,
             starts: int) -> dict:
    """Every matchup of one team size in config.mode (collide: cars collide) on the held-out starts."""
    config = RunConfig.from_dict(config)
    game_config, plays = config.game, config.eval_plays
    physics = config.physics if not collide else with_overrides(config, {"physics.collide_cars": True}).physics
    positions = held_out_starts(game_config, starts)
    game = TeamGame(game_config, starts, config.mode, physics)
    games = {}

    def play(key, pursuer, evader):
        outcome = play_team_games(game, TeamPlayers(game_config, pursuer, evader), positions, plays)
        games[key] = {"team_time": outcome.team_time.tolist(), "failed": outcome.failed.tolist(),
                      "captured_count": outcome.captured_count.tolist()}

    opponents = {"classical": ClassicalPolicy(EVADER, game_config), "sharp-turn": SharpTurnEvader(game_config)}
    try:
        for kind in ("classical", "sharp-turn"):
            if kind in evaders:
                play(f"classical/vs_{kind}", ClassicalPolicy(PURSUER, game_config), opponents[kind])
        for train_mode in train_modes:
            for technique in techniques:
                if technique == "classical":
                    continue
                sources = {"team": size}
                if size != "1v1":
                    sources["1v1"] = "1v1"                 # the 1v1-trained pair, transferred
                for source, trained_size in sources.items():
                    pursuer, learned_evader = _learned_pair(Path(study), technique, techniques, trained_size, train_mode,
                                                            config.seed, game_config)
                    for kind in evaders:
                        evader = learned_evader if kind == "learned" else opponents[kind]
                        play(f"{tech.controller_key(technique, train_mode)}/{source}/vs_{kind}", pursuer, evader)
    finally:
        game.close()
    return {"size": size, "mode": config.mode, "collide": collide, "seed": config.seed, "starts": starts,
            "horizon_s": plays * game_config.control_period, "games": games}


EVAL_JOB = f"{__name__}:eval_job"


def matchups(modes, techniques, evaders) -> int:
    """The matchups of eval_job at most: the classical team against each stock evader, then every
    learned technique of every training mode, team-trained and 1v1-transferred, against each evader."""
    learned = [t for t in techniques if t != "classical"]
    return 2 + len(list(dict.fromkeys(modes))) * len(learned) * 2 * len(evaders)


def eval_work(config: RunConfig, kwargs: dict) -> dict[str, int]:
    """{"evaluation": game-plays} of eval_job at most: every matchup from every held-out start for
    config.eval_plays periods."""
    return {"evaluation": matchups(kwargs["train_modes"], kwargs["techniques"], kwargs["evaders"]) * kwargs["starts"]
            * config.eval_plays}


def job_work(function: str, kwargs: dict) -> tuple[str, dict]:
    """(kind, {stage: units}) of a team study's job: "train qlbgfc 2v1 in physics" (the work of
    compare's train_job) or "evaluate 2v1 in physics+collide"; the team size is in the kind, for a
    game of more cars costs more per play."""
    config = RunConfig.from_dict(kwargs["config"])
    size = f"{config.game.pursuers}v{config.game.evaders}"
    if function == compare.TRAIN_JOB:
        return f"train {kwargs['trainer']} {size} in {config.mode}", compare.job_work(function, kwargs)[1]
    if function == EVAL_JOB:
        return f"evaluate {size} in {setting_key(config.mode, kwargs['collide'])}", eval_work(config, kwargs)
    raise ValueError(f"function must be compare's train_job or this module's eval_job, got {function!r}")


def _job(name: str, function: str, kwargs: dict) -> job_runner.Job:
    kind, work = job_work(function, kwargs)
    return job_runner.Job(name, function, kwargs, fingerprint=compare.job_fingerprint(function, kwargs), kind=kind, work=work)


def study_jobs(study: Path, sizes, seeds: int, scale: str, horizon_plays: int, modes, techniques, evaders, starts: int,
               overrides: dict | None, threads: int) -> tuple[list, list]:
    """(training jobs, evaluation jobs): every trainer x size (1v1 too, for the transfer) x mode x seed;
    every size x evaluation setting x seed."""
    train_sizes = list(dict.fromkeys(["1v1", *sizes]))
    trainers = tech.trainers_for(techniques)
    train = [_job(train_name(trainer, size, mode, seed), compare.TRAIN_JOB,
                  dict(trainer=trainer, config=size_config(scale, seed, mode, size, overrides, threads).to_dict()))
             for seed in range(seeds) for size in train_sizes for mode in modes for trainer in trainers]
    evaluate = [_job(eval_name(size, mode, collide, seed), EVAL_JOB,
                     dict(study=str(study), config=size_config(scale, seed, mode, size, overrides, threads,
                                                                horizon_plays).to_dict(),
                          size=size, collide=collide, train_modes=list(modes), techniques=list(techniques),
                          evaders=list(evaders), starts=starts))
                for seed in range(seeds) for size in sizes for mode in modes
                for collide in ((False, True) if mode == "physics" else (False,))]
    return train, evaluate


def aggregate(eval_results: list[dict]) -> dict:
    """results[setting][matchup][size]: capture rate and team capture time, each a mean with its 95%
    t-interval over seeds ("rate", "time_s") and each seed's figure ("per_seed"), failed games apart."""
    results: dict = {}
    for result in eval_results:
        setting = setting_key(result["mode"], result["collide"])
        for key, played in result["games"].items():
            times = np.asarray(played["team_time"], dtype=float)
            failed = np.asarray(played["failed"], dtype=bool)
            rate = stats.capture_rate(times, failed)
            captured = times[np.isfinite(times) & ~failed]
            entry = results.setdefault(setting, {}).setdefault(key, {}).setdefault(result["size"], {"per_seed": []})
            entry["per_seed"].append({"seed": result["seed"], "rate": rate["rate"], "failed": int(failed.sum()),
                                      "time_s": float(captured.mean()) if captured.size else None})
    for setting in results.values():
        for matchup in setting.values():
            for entry in matchup.values():
                entry["per_seed"].sort(key=lambda e: e["seed"])
                entry["rate"] = stats.mean_ci([np.nan if e["rate"] is None else e["rate"] for e in entry["per_seed"]])
                entry["time_s"] = stats.mean_ci([np.nan if e["time_s"] is None else e["time_s"] for e in entry["per_seed"]])
                entry["failed"] = sum(e["failed"] for e in entry["per_seed"])
    return results


def save_paths(out: Path, settings: dict, threads: int) -> dict:
    """paths.npz: one team game of the largest size, seed 0, the first learned technique (QLBGFC
    when studied) trained in the first mode, from the first held-out start, played in every
    evaluation setting; returns what was played."""
    from .play import evaluate_team
    size = max(settings["sizes"], key=lambda s: sum(parse_size(s)))
    technique = "qlbgfc" if "qlbgfc" in settings["techniques"] else [t for t in settings["techniques"] if t != "classical"][0]
    train_mode = settings["modes"][0]
    period = size_config(settings["scale"], 0, train_mode, size, settings["overrides"]).game.control_period
    horizon_plays = validation.check_horizon(settings["horizon_s"], period)
    played, paths = {}, {}
    for mode in settings["modes"]:
        for collide in ((False, True) if mode == "physics" else (False,)):
            config = size_config(settings["scale"], 0, mode, size, settings["overrides"], threads, horizon_plays)
            if collide:
                config = with_overrides(config, {"physics.collide_cars": True})
            pursuer, evader = _learned_pair(out, technique, settings["techniques"], size, train_mode, 0, config.game)
            game = evaluate_team(config, TeamPlayers(config.game, pursuer, evader), held_out_starts(config.game, 1)[0])
            key = setting_key(mode, collide)
            paths[key] = game.path
            played[key] = {"capture_time_s": game.capture_times_s, "captured_by": game.captured_by, "failure": game.failure}
    storage.write_npz(Path(out) / "paths.npz", **paths)
    return {"size": size, "technique": technique, "trained_in": train_mode, "seed": 0, "start": 0,
            "pursuers": parse_size(size)[0], "games": played}


@dataclass(frozen=True)
class Plan:
    """A team study's validated settings and jobs, before anything is touched (what
    :func:`pe_mujoco.study.bench.estimate.study_estimate` reads, as of compare.Plan)."""

    out: Path
    settings: dict
    config: RunConfig
    backend: str
    address: str | None
    workers: int
    threads: int
    train: list
    evaluate: list


def plan(out: Path, *, sizes=SIZES, seeds: int = 3, scale: str = "quick", modes=MODES, techniques=LEARNED,
         evaders=EVADER_KINDS, starts: int | None = None, horizon_s: float | None = None, backend: str = "local",
         address: str | None = None, workers: int | None = None, overrides: dict | None = None) -> Plan:
    """Check every argument of the study (as :func:`run` does, creating nothing) and list its jobs.
    starts, horizon_s: None takes the scale's (DEFAULT_STARTS, DEFAULT_HORIZON_S)."""
    sizes = list(dict.fromkeys(sizes))
    if not sizes:
        raise ConfigError("--sizes needs at least one team size, e.g. 1v1,2v1")
    for size in sizes:
        parse_size(size)
    config = size_config(scale, 0, "kinematic", sizes[0], overrides)       # the scale and --set, checked first
    starts = DEFAULT_STARTS[scale] if starts is None else starts
    horizon_s = DEFAULT_HORIZON_S[scale] if horizon_s is None else horizon_s
    validation.check_seeds(seeds)
    validation.check_int("--starts", starts, 1, validation.MAX_STARTS)
    job_runner.check_backend(backend, address)
    workers = validation.check_jobs(min(job_runner.default_workers(), validation.max_jobs()) if workers is None else workers)
    modes = list(dict.fromkeys(modes))
    if not modes or any(m not in MODES for m in modes):
        raise ConfigError(f"--modes must be some of {list(MODES)}, got {modes}")
    learned = [t for t in tech.check(techniques) if t != "classical"]
    if not learned:
        raise ConfigError(f"--techniques needs at least one learned technique of {list(LEARNED)}")
    techniques = ["classical", *[t for t in LEARNED if t in learned]]
    evaders = list(dict.fromkeys(evaders))
    if not evaders or any(e not in EVADER_KINDS for e in evaders):
        raise ConfigError(f"--evaders must be some of {list(EVADER_KINDS)}, got {evaders}")
    horizon_plays = validation.check_horizon(horizon_s, config.game.control_period)
    if "physics" in modes:                               # the physics jobs' timestep, before any work
        config.physics.substeps(config.game.control_period)
    out = outdir.check_folder(out)
    threads = max(1, job_runner.default_workers() // max(1, workers))
    settings = {"sizes": sizes, "seeds": seeds, "scale": scale, "modes": modes, "techniques": techniques,
                "evaders": evaders, "starts": starts, "horizon_s": horizon_s, "overrides": overrides or {}}
    train, evaluate = study_jobs(out, sizes, seeds, scale, horizon_plays, modes, techniques, evaders, starts, overrides,
                                 threads)
    return Plan(out, settings, config, backend, address, workers, threads, train, evaluate)


def dry_run(out: Path, *, resume: bool = False, **arguments) -> Plan:
    """`teams --dry-run`: every argument checked as by a real run (and, with resume, the study in
    `out` and its finished jobs); returns the plan, whose estimate the CLI prints. Nothing is run,
    created or written, and no lock is taken."""
    study = plan(out, **arguments)
    if resume:
        outdir.check_resume(study.out, "teams")
        outdir.check_saved_settings(study.out / "study.json", study.settings, SETTINGS_FLAGS, what="study")
        job_runner.check_results(study.train + study.evaluate, study.out)
    return study


def run(out: Path, *, quiet: bool = True, resume: bool | None = None, log=print, **arguments) -> dict:
    """The whole study (see the module's docstring; the arguments are :func:`plan`'s); every
    argument is checked before anything is touched."""
    study = plan(out, **arguments)
    out, settings, backend, address, workers = study.out, study.settings, study.backend, study.address, study.workers
    train, evaluate = study.train, study.evaluate
    if resume:
        outdir.check_resume(out, "teams")
    with outdir.door(out, "teams", settings=settings, resume=resume, log=log):
        if resume is not False:
            outdir.check_saved_settings(out / "study.json", settings, SETTINGS_FLAGS, what="study")
            job_runner.check_results(train + evaluate, out)
        storage.write_json(out / "study.json", {**settings, "backend": backend, "config": study.config.to_dict()})
        submit = job_runner.submitter(backend, address, quiet=quiet)
        try:
            job_runner.run_jobs(train, out, workers=workers, quiet=quiet, desc="teams: training", submit=submit, log=log)
            log(f"training done ({len(train)} jobs)")
            eval_results = job_runner.run_jobs(evaluate, out, workers=workers, quiet=quiet, desc="teams: evaluation",
                                               submit=submit, log=log)
            log(f"evaluation done ({len(evaluate)} jobs)")
        finally:
            job_runner.shutdown(backend, address)
        results = {"settings": settings, "results": aggregate(eval_results)}
        results["paths"] = save_paths(out, settings, study.threads)
        storage.write_json(out / "results.json", results)
        from ..reports import teams as report
        report.draw_all(out, results)
        storage.write_text(out / "report.md", report.report_markdown(results))
    return results


__all__ = ["EVADER_KINDS", "SIZES", "Plan", "aggregate", "dry_run", "eval_job", "eval_work", "held_out_starts", "job_work",
           "matchups", "parse_size", "plan", "run", "size_config", "study_jobs"]
