"""`pe-mujoco bench`: each learning stage timed on this machine beside the paper's MATLAB times,
and the compiled fast paths measured against the plain batched-game loop in the same run.
The stages are trained and timed by the one driver (:func:`pe_mujoco.study.pipeline.driver.train`,
without checkpoints)."""
from __future__ import annotations

import dataclasses
import time

import numpy as np

from ...control.policies import random_fuzzy_players
from ...control.rollout import play_games
from ...core.config import PhysicsConfig, RunConfig, with_overrides
from ...core.game import BatchedGame
from ...learn import qlambda
from ..pipeline import driver
from ..pipeline import techniques as tech
from ..reports.reproduce import PAPER
from . import estimate
from .envs import env_rates, format_env_rates
from .teams import format_team_rates, team_rates
from .vector import format_vector_rates, vector_rates


def _timed(function, *args, **kwargs):
    start = time.perf_counter()
    value = function(*args, **kwargs)
    return value, time.perf_counter() - start


def warm_up(config: RunConfig) -> float:
    """Compile every numba kernel once (cached on disk afterwards); returns the seconds it took."""
    start = time.perf_counter()
    tiny = with_overrides(dataclasses.replace(config, mode="kinematic"), {
        "qlambda.episodes": 2, "qlambda.max_plays": 50, "stage1.iterations": 2, "stage1.population": 4,
        "stage2.iterations": 2, "stage2.population": 4, "stage2.plays": 50})
    driver.train("qlbgfc", tiny)
    qlambda.train(tiny.game, tiny.qlambda, np.random.default_rng(0), fused=False)
    return time.perf_counter() - start


def rollout_rates(config: RunConfig, population: int, plays: int, repeats: int = 3) -> dict:
    """Closed-loop game-plays per second for a population of fuzzy controllers, fused and plain."""
    game = BatchedGame(config.game, population, "kinematic", config.physics)
    pursuer, evader = random_fuzzy_players(config.game, population)
    rates = {}
    for name, fused in (("fused", True), ("plain", False)):
        total, seconds = 0, 0.0
        for _ in range(repeats):
            rollout, elapsed = _timed(play_games, game, pursuer, evader, config.game.eval_evader_start, plays, fused=fused)
            total += int(rollout.plays.sum()) if fused else population * int(rollout.plays.max())
            seconds += elapsed
        rates[name] = total / seconds
    return rates


def physics_rates(config: RunConfig, population: int = 100, plays: int = 40, rounds: int = 5) -> dict:
    """MuJoCo throughput of a population: the closed-loop batched game of fuzzy controllers, and the
    same worlds stepped open-loop by mujoco.batch with no controller, two ways (:mod:`.open_loop`): the
    closed loop's own servo targets replayed (the same MuJoCo work) and the model's resting state with
    its controls held (MuJoCo's limit at its easiest); medians of `rounds` alternating measurements."""
    from mujoco import batch as mujoco_batch

    from .open_loop import record_controls, replay_timer
    rates = {}
    game = BatchedGame(config.game, population, "physics", config.physics)
    substeps = game.simulator.substeps
    pursuer, evader = random_fuzzy_players(config.game, population)
    far = np.tile([1000.0, 0.0], (population, 1))                      # no capture: every world runs every play
    worlds = mujoco_batch.Batch(game.simulator.model, nsim=population, nthread=game.simulator.threads)
    play_games(game, pursuer, evader, far, 5)                         # warm-up
    worlds.step(nstep=substeps)
    replay = replay_timer(game.simulator, record_controls(game.simulator,
                                                          lambda: play_games(game, pursuer, evader, far, plays)))
    closed, opened, replayed = [], [], []
    for _ in range(rounds):                                           # alternate, so all see the same machine
        rollout, elapsed = _timed(play_games, game, pursuer, evader, far, plays)
        closed.append(int(rollout.plays.sum()) * substeps / elapsed)
        start = time.perf_counter()
        for _ in range(plays):
            worlds.step(nstep=substeps)
        opened.append(population * plays * substeps / (time.perf_counter() - start))
        replayed.append(population * plays * substeps / replay())
    rates["batched_mujoco_steps_per_s"] = float(np.median(closed))
    rates["batched_game_plays_per_s"] = rates["batched_mujoco_steps_per_s"] / substeps
    rates["open_loop_mujoco_steps_per_s"] = float(np.median(opened))
    rates["replayed_mujoco_steps_per_s"] = float(np.median(replayed))
    threads = game.simulator.threads
    game.close()
    rates["closed_over_open_loop"] = rates["batched_mujoco_steps_per_s"] / rates["open_loop_mujoco_steps_per_s"]
    rates["closed_over_replay"] = rates["batched_mujoco_steps_per_s"] / rates["replayed_mujoco_steps_per_s"]
    rates["population"], rates["threads"], rates["substeps"] = population, threads, substeps
    return rates


def render_rates(frames: int = 60, width: int = 640, height: int = 480) -> dict:
    """Frames per second of a top-view chase at each quality, and of writing mp4."""
    import tempfile

    from ...envs.render import QUALITIES, ChaseRenderer, write_video
    trajectory = np.zeros((frames, 2, 3))
    trajectory[:, 0, 0] = np.linspace(0, 6, frames)
    trajectory[:, 1, 0] = np.linspace(8, 11, frames)
    rates = {}
    for quality in QUALITIES:
        with ChaseRenderer(width=width, height=height, quality=quality) as renderer:
            next(renderer.trajectory_frames(trajectory[:2]))               # warm-up
            start = time.perf_counter()
            rendered = list(renderer.trajectory_frames(trajectory))
            rates[f"{quality}_fps"] = len(rendered) / (time.perf_counter() - start)
    with tempfile.TemporaryDirectory() as folder:
        start = time.perf_counter()
        write_video(f"{folder}/bench.mp4", rendered, fps=10)
        rates["mp4_write_fps"] = len(rendered) / (time.perf_counter() - start)
    return rates


def physics_pipeline_time(config: RunConfig, *, quiet: bool = True) -> tuple[dict, dict]:
    """The QLBGFC pipeline (phase 1, stages 1 and 2) in physics mode at the config's scale: its
    learning_time_s, and MuJoCo's work in it (:meth:`StepCount.since`: the steps of one world at a
    time and of the batches, and the seconds spent in those calls)."""
    from ...core.physics import StepCount
    before = StepCount.now()
    times = driver.train("qlbgfc", dataclasses.replace(config, mode="physics"), quiet=quiet).learning_time_s
    return times, StepCount.since(before)


def physics_training_estimates(config: RunConfig) -> dict:
    """Estimated seconds of each trainer in physics mode at the config's scale, one job on every
    core (:mod:`pe_mujoco.study.bench.estimate`: its work counted from the config, at the rates of
    a tiny run of it), and their MuJoCo floors (the part of it inside MuJoCo's own calls)."""
    import os

    from ..studies.compare import TRAIN_JOB, study_job, train_name
    threads = config.physics.threads or os.cpu_count() or 1
    physics = with_overrides(config, {"mode": "physics", "physics.threads": threads})
    jobs = {trainer: study_job(train_name(trainer, "physics", config.seed), TRAIN_JOB,
                               {"trainer": trainer, "config": physics.to_dict()}) for trainer in ("qlbgfc", "reward_ga")}
    rates = estimate.calibrate(list(jobs.values()), threads=threads)
    return {"threads": threads, **{trainer: estimate.job_seconds(job, rates) for trainer, job in jobs.items()},
            "mujoco_floor": {trainer: estimate.floor_seconds([job], rates, cores=threads, threads=threads)
                             for trainer, job in jobs.items()}, "calibration_s": rates.seconds}


def open_loop_seconds(single: float, batched: float, physics: dict) -> float:
    """Seconds of `single` MuJoCo steps of one world (on one core) and `batched` ones (on
    physics["threads"]) at the open-loop rate :func:`physics_rates` measured: a run's MuJoCo floor
    had its learners steered as cheaply as a constant steering."""
    rate = physics["open_loop_mujoco_steps_per_s"]
    return single * max(1, physics["threads"]) / rate + batched / rate


def run_bench(config: RunConfig, *, quiet: bool = True, print_fn=print) -> dict:
    compile_s = warm_up(config)
    kinematic = dataclasses.replace(config, mode="kinematic")
    times = driver.train("qlbgfc", kinematic, quiet=quiet).learning_time_s
    t_phase1, t_stage1, t_stage2 = times["phase1"], times["stage1"], times["stage2"]
    t_choice = times.get("stage1_validation", 0.0)     # not in the paper: the validation choice of stage 1's pair
    t_reward = driver.train("reward_ga", kinematic, quiet=quiet).learning_time_s["reward_ga"]

    # Q(lambda): plays per second, compiled loop against the plain loop over the batched game
    sample = dataclasses.replace(config.qlambda, episodes=min(20, config.qlambda.episodes))
    fused_run, t_fused = _timed(qlambda.train, config.game, sample, np.random.default_rng(2))
    plain_run, t_plain = _timed(qlambda.train, config.game, sample, np.random.default_rng(2), fused=False)
    q_rates = {"fused": fused_run.episode_plays.sum() / t_fused, "plain": plain_run.episode_plays.sum() / t_plain}
    ga_rates = rollout_rates(config, config.stage2.population, config.stage2.plays)

    rows = [("phase 1: Q(lambda)", t_phase1, PAPER["learning_time_min"]["phase1"]),
            ("phase 2 stage 1: GA on MSE", t_stage1, PAPER["learning_time_min"]["stage1"]),
            ("  stage 1's validation choice", t_choice, None),
            ("phase 2 stage 2: closed-loop GA", t_stage2, PAPER["learning_time_min"]["stage2"]),
            ("QLBGFC total (wall time)", tech.qlbgfc_wall_s(times), PAPER["qlbgfc_total_min"]),
            ("reward-based GA", t_reward, PAPER["learning_time_min"]["reward_ga"])]
    print_fn(f"pe-mujoco bench: learning stages in kinematic mode, scale {config.scale}, seed {config.seed} "
             f"(numba compile/warm-up {compile_s:.1f} s, not counted)")
    print_fn(f"{'stage':34s} {'this machine':>13s} {'paper (MATLAB)':>15s} {'speed-up':>9s}")
    for name, seconds, paper_min in rows:
        if paper_min is None:
            print_fn(f"{name:34s} {seconds:11.2f} s {'(not in the paper)':>15s}")
            continue
        print_fn(f"{name:34s} {seconds:11.2f} s {paper_min:11.2f} min {paper_min * 60 / seconds:8.0f}x")
    print_fn(f"Q(lambda) plays/s: compiled {q_rates['fused']:,.0f}, plain batched-game loop {q_rates['plain']:,.0f} "
             f"(ratio {q_rates['fused'] / q_rates['plain']:.0f}x)")
    print_fn(f"closed-loop GA game-plays/s, population {config.stage2.population}: compiled {ga_rates['fused']:,.0f}, "
             f"plain loop {ga_rates['plain']:,.0f} (ratio {ga_rates['fused'] / ga_rates['plain']:.1f}x)")
    envs = {"default": env_rates(config.physics)}
    print_fn("single environments (dm_control, Gymnasium, PettingZoo), medians of alternating rounds:")
    print_fn(format_env_rates(envs["default"]))
    exact = PhysicsConfig.preset("exact")
    if exact != config.physics:                          # the exact model's 10 substeps a period
        envs["exact"] = env_rates(exact, modes=("physics",))
        print_fn("with physics.preset=exact (10 substeps a period):")
        print_fn(format_env_rates(envs["exact"]))
    physics = physics_rates(config)
    print_fn(f"physics, population {physics['population']} on {physics['threads']} threads: closed loop "
             f"{physics['batched_game_plays_per_s']:,.0f} game-plays/s = {physics['batched_mujoco_steps_per_s']:,.0f} "
             f"MuJoCo steps/s; open loop (mujoco.batch, no controller): its own servo targets replayed "
             f"{physics['replayed_mujoco_steps_per_s']:,.0f} steps/s (closed/replay {physics['closed_over_replay']:.0%}), "
             f"the resting cars {physics['open_loop_mujoco_steps_per_s']:,.0f} steps/s "
             f"(closed/open {physics['closed_over_open_loop']:.0%})")
    try:
        from ...envs import gl
        backend = gl.configure("auto")
        render = render_rates()
        print_fn(f"rendering 640x480 top view ({backend}): " + ", ".join(
            f"{q} {render[f'{q}_fps']:.0f} frames/s" for q in ("fast", "default", "high"))
            + f"; mp4 writing {render['mp4_write_fps']:.0f} frames/s")
    except RuntimeError as error:          # no GL back-end here: say so, keep the other figures
        render = {"error": str(error)}
        print_fn(f"rendering: not measured ({error})")
    vector = vector_rates(physics=config.physics)
    print_fn(format_vector_rates(vector))
    teams = team_rates(config.physics, scale=config.scale)
    print_fn(format_team_rates(teams))
    figures = {"compile_s": compile_s, "render": render, "vector": vector, "teams": teams, "phase1_s": t_phase1, "stage1_s": t_stage1,
               "stage1_validation_s": t_choice, "stage2_s": t_stage2, "reward_ga_s": t_reward,
               "qlambda_plays_per_s": q_rates, "ga_game_plays_per_s": ga_rates, "physics": physics, "envs": envs}
    if config.mode == "physics":
        estimates = physics_training_estimates(config)
        floors = {k: estimate.format_duration(v) for k, v in estimates["mujoco_floor"].items()}
        print_fn(f"physics training at scale {config.scale}, estimated from a tiny run of each on "
                 f"{estimates['threads']} thread(s) (pe_mujoco.study.bench.estimate, {estimates['calibration_s']:.0f} s): "
                 f"QLBGFC {estimate.format_duration(estimates['qlbgfc'])} (target <= 8 min at the paper's scale), "
                 f"reward-based GA {estimate.format_duration(estimates['reward_ga'])} (target <= 30 min); of which inside "
                 f"MuJoCo's own calls (their MuJoCo floor) {floors['qlbgfc']} and {floors['reward_ga']}")
        figures["physics_training_estimate_s"] = estimates
        times, steps = physics_pipeline_time(config, quiet=quiet)
        choice = times.get("stage1_validation", 0.0)
        total = tech.qlbgfc_wall_s(times)
        floor = open_loop_seconds(steps["single"], steps["batched"], physics)                  # its own steps
        in_mujoco = steps["single_s"] + steps["batched_s"]
        print_fn(f"QLBGFC in physics mode, scale {config.scale}: phase 1 {times['phase1']:.1f} s, stage 1 "
                 f"{times['stage1']:.1f} s (+ {choice:.1f} s validation choice), stage 2 {times['stage2']:.1f} s, "
                 f"total {total / 60:.1f} min (target <= 8 min at the paper's scale); its "
                 f"{(steps['single'] + steps['batched']) / 1e6:.1f} M MuJoCo steps ({steps['single'] / 1e6:.1f} M of one "
                 f"world) took {estimate.format_duration(in_mujoco)} in MuJoCo's calls ({in_mujoco / max(total, 1e-9):.0%} "
                 f"of the run; one world {estimate.format_duration(steps['single_s'])}, the batches "
                 f"{estimate.format_duration(steps['batched_s'])}), and would take {estimate.format_duration(floor)} at "
                 f"the open-loop rate")
        figures["physics_pipeline_s"] = times
        figures["physics_pipeline_mujoco_steps"] = {**steps, "floor_s": floor}
    return figures
