"""`pe-mujoco bench`: each learning stage timed on this machine beside the paper's MATLAB times,
and the compiled fast paths measured against the plain batched-game loop in the same run.
The stages are trained and timed by the one driver (:func:`pe_mujoco.study.driver.train`,
without checkpoints)."""
from __future__ import annotations

import dataclasses
import time

import numpy as np

from ..control.fuzzy import parameter_bounds
from ..control.policies import FuzzyPolicy
from ..control.rollout import play_games
from ..core.config import EVADER, PURSUER, RunConfig, with_overrides
from ..core.game import BatchedGame
from ..learn import qlambda
from . import driver
from .report import PAPER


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
    rng = np.random.default_rng(1)
    game = BatchedGame(config.game, population, "kinematic", config.physics)
    pursuer = FuzzyPolicy(PURSUER, rng.uniform(*parameter_bounds(config.game.pursuer_steer_limit), (population, 21)), config.game)
    evader = FuzzyPolicy(EVADER, rng.uniform(*parameter_bounds(config.game.evader_steer_limit), (population, 21)), config.game)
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
    """MuJoCo throughput: the dm_control env (one game), the closed-loop batched game of a fuzzy
    population, and the same worlds stepped open-loop by mujoco.batch (no controller: the limit);
    the two batched figures are medians of `rounds` alternating measurements."""
    from mujoco import batch as mujoco_batch

    from ..envs.chase import load as load_chase
    rates = {}
    for mode in ("kinematic", "physics"):
        env = load_chase(mode=mode, evader_start=(6.0, 7.0, 0.0), time_limit=1e9, physics=config.physics)
        step = env.reset()
        start = time.perf_counter()
        for _ in range(plays):
            step = env.step([np.clip(step.observation[0]["delta"], -0.5, 0.5), np.clip(step.observation[1]["delta"], -1, 1)])
        rates[f"env_{mode}_steps_per_s"] = plays / (time.perf_counter() - start)
        env.close()
    rng = np.random.default_rng(1)
    game = BatchedGame(config.game, population, "physics", config.physics)
    substeps = game.simulator.substeps
    pursuer = FuzzyPolicy(PURSUER, rng.uniform(*parameter_bounds(config.game.pursuer_steer_limit), (population, 21)), config.game)
    evader = FuzzyPolicy(EVADER, rng.uniform(*parameter_bounds(config.game.evader_steer_limit), (population, 21)), config.game)
    far = game.random_evader_starts(rng) * 0 + [1000.0, 0.0]          # no capture: every world runs every play
    worlds = mujoco_batch.Batch(game.simulator.model, nsim=population, nthread=game.simulator.threads)
    play_games(game, pursuer, evader, far, 5)                         # warm-up
    worlds.step(nstep=substeps)
    closed, opened = [], []
    for _ in range(rounds):                                           # alternate, so both see the same machine
        rollout, elapsed = _timed(play_games, game, pursuer, evader, far, plays)
        closed.append(int(rollout.plays.sum()) * substeps / elapsed)
        start = time.perf_counter()
        for _ in range(plays):
            worlds.step(nstep=substeps)
        opened.append(population * plays * substeps / (time.perf_counter() - start))
    rates["batched_mujoco_steps_per_s"] = float(np.median(closed))
    rates["batched_game_plays_per_s"] = rates["batched_mujoco_steps_per_s"] / substeps
    rates["open_loop_mujoco_steps_per_s"] = float(np.median(opened))
    threads = game.simulator.threads
    game.close()
    rates["closed_over_open_loop"] = rates["batched_mujoco_steps_per_s"] / rates["open_loop_mujoco_steps_per_s"]
    rates["population"], rates["threads"], rates["substeps"] = population, threads, substeps
    return rates


def render_rates(frames: int = 60, width: int = 640, height: int = 480) -> dict:
    """Frames per second of a top-view chase at each quality, and of writing mp4."""
    import tempfile

    from ..envs.render import QUALITIES, ChaseRenderer, write_video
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


def physics_pipeline_time(config: RunConfig, *, quiet: bool = True) -> dict:
    """The QLBGFC pipeline (phase 1, stages 1 and 2) in physics mode at the config's scale."""
    return driver.train("qlbgfc", dataclasses.replace(config, mode="physics"), quiet=quiet).learning_time_s


def run_bench(config: RunConfig, *, quiet: bool = True, print_fn=print) -> dict:
    compile_s = warm_up(config)
    kinematic = dataclasses.replace(config, mode="kinematic")
    times = driver.train("qlbgfc", kinematic, quiet=quiet).learning_time_s
    t_phase1, t_stage1, t_stage2 = times["phase1"], times["stage1"], times["stage2"]
    t_reward = driver.train("reward_ga", kinematic, quiet=quiet).learning_time_s["reward_ga"]

    # Q(lambda): plays per second, compiled loop against the plain loop over the batched game
    sample = dataclasses.replace(config.qlambda, episodes=min(20, config.qlambda.episodes))
    fused_run, t_fused = _timed(qlambda.train, config.game, sample, np.random.default_rng(2))
    plain_run, t_plain = _timed(qlambda.train, config.game, sample, np.random.default_rng(2), fused=False)
    q_rates = {"fused": fused_run.episode_plays.sum() / t_fused, "plain": plain_run.episode_plays.sum() / t_plain}
    ga_rates = rollout_rates(config, config.stage2.population, config.stage2.plays)

    rows = [("phase 1: Q(lambda)", t_phase1, PAPER["learning_time_min"]["phase1"]),
            ("phase 2 stage 1: GA on MSE", t_stage1, PAPER["learning_time_min"]["stage1"]),
            ("phase 2 stage 2: closed-loop GA", t_stage2, PAPER["learning_time_min"]["stage2"]),
            ("QLBGFC total", t_phase1 + t_stage1 + t_stage2, PAPER["qlbgfc_total_min"]),
            ("reward-based GA", t_reward, PAPER["learning_time_min"]["reward_ga"])]
    print_fn(f"pe-mujoco bench: learning stages in kinematic mode, scale {config.scale}, seed {config.seed} "
             f"(numba compile/warm-up {compile_s:.1f} s, not counted)")
    print_fn(f"{'stage':34s} {'this machine':>13s} {'paper (MATLAB)':>15s} {'speed-up':>9s}")
    for name, seconds, paper_min in rows:
        print_fn(f"{name:34s} {seconds:11.2f} s {paper_min:11.2f} min {paper_min * 60 / seconds:8.0f}x")
    print_fn(f"Q(lambda) plays/s: compiled {q_rates['fused']:,.0f}, plain batched-game loop {q_rates['plain']:,.0f} "
             f"(ratio {q_rates['fused'] / q_rates['plain']:.0f}x)")
    print_fn(f"closed-loop GA game-plays/s, population {config.stage2.population}: compiled {ga_rates['fused']:,.0f}, "
             f"plain loop {ga_rates['plain']:,.0f} (ratio {ga_rates['fused'] / ga_rates['plain']:.1f}x)")
    physics = physics_rates(config)
    print_fn(f"dm_control env steps/s, one game: kinematic {physics['env_kinematic_steps_per_s']:,.0f}, "
             f"physics {physics['env_physics_steps_per_s']:,.0f}")
    print_fn(f"physics, population {physics['population']} on {physics['threads']} threads: closed loop "
             f"{physics['batched_game_plays_per_s']:,.0f} game-plays/s = {physics['batched_mujoco_steps_per_s']:,.0f} "
             f"MuJoCo steps/s; open loop (mujoco.batch, no controller) {physics['open_loop_mujoco_steps_per_s']:,.0f} "
             f"steps/s; closed/open {physics['closed_over_open_loop']:.0%}")
    try:
        from ..envs import gl
        backend = gl.configure("auto")
        render = render_rates()
        print_fn(f"rendering 640x480 top view ({backend}): " + ", ".join(
            f"{q} {render[f'{q}_fps']:.0f} frames/s" for q in ("fast", "default", "high"))
            + f"; mp4 writing {render['mp4_write_fps']:.0f} frames/s")
    except RuntimeError as error:          # no GL back-end here: say so, keep the other figures
        render = {"error": str(error)}
        print_fn(f"rendering: not measured ({error})")
    figures = {"compile_s": compile_s, "render": render, "phase1_s": t_phase1, "stage1_s": t_stage1, "stage2_s": t_stage2,
               "reward_ga_s": t_reward, "qlambda_plays_per_s": q_rates, "ga_game_plays_per_s": ga_rates,
               "physics": physics}
    if config.mode == "physics":
        times = physics_pipeline_time(config, quiet=quiet)
        total = times["phase1"] + times["stage1"] + times["stage2"]
        print_fn(f"QLBGFC in physics mode, scale {config.scale}: phase 1 {times['phase1']:.1f} s, stage 1 "
                 f"{times['stage1']:.1f} s, stage 2 {times['stage2']:.1f} s, total {total / 60:.1f} min")
        figures["physics_pipeline_s"] = times
    return figures
