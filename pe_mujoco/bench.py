"""`pe-mujoco bench`: each learning stage timed on this machine beside the paper's MATLAB times,
and the compiled fast paths measured against the plain batched-game loop in the same run."""
from __future__ import annotations

import time

import numpy as np

from .config import EVADER, PURSUER, RunConfig
from .fuzzy import parameter_bounds
from .game import BatchedGame
from .learn import qlambda, qlbgfc, reward_ga
from .policies import FuzzyPolicy
from .report import PAPER
from .rollout import play_games


def _timed(function, *args, **kwargs):
    start = time.perf_counter()
    value = function(*args, **kwargs)
    return value, time.perf_counter() - start


def warm_up(config: RunConfig) -> float:
    """Compile every numba kernel once (cached on disk afterwards); returns the seconds it took."""
    from dataclasses import replace
    start = time.perf_counter()
    rng = np.random.default_rng(0)
    tiny = replace(config.qlambda, episodes=2, max_plays=50)
    phase1 = qlambda.train(config.game, tiny, rng)
    qlambda.train(config.game, tiny, rng, fused=False)
    qlbgfc.train(config.game, tiny, replace(config.stage1, iterations=2, population=4),
                 replace(config.stage2, iterations=2, population=4, plays=50), rng, phase1=phase1)
    return time.perf_counter() - start


def rollout_rates(config: RunConfig, population: int, plays: int, repeats: int = 3) -> dict:
    """Closed-loop game-plays per second for a population of fuzzy controllers, fused and plain."""
    rng = np.random.default_rng(1)
    game = BatchedGame(config.game, population)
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


def run_bench(config: RunConfig, *, quiet: bool = True, print_fn=print) -> dict:
    compile_s = warm_up(config)
    rng = np.random.default_rng(config.seed)
    phase1, t_phase1 = _timed(qlambda.train, config.game, config.qlambda, rng, quiet=quiet)
    tables = [phase1.lookup_table(PURSUER), phase1.lookup_table(EVADER)]
    s1, t_stage1 = _timed(qlbgfc.stage1, tables, config.game, config.stage1, rng, quiet=quiet)
    _, t_stage2 = _timed(qlbgfc.stage2, s1, config.game, config.stage2, rng, quiet=quiet)
    _, t_reward = _timed(reward_ga.train, config.game, config.reward_ga, rng, quiet=quiet)

    # Q(lambda): plays per second, compiled loop against the plain loop over the batched game
    from dataclasses import replace
    sample = replace(config.qlambda, episodes=min(20, config.qlambda.episodes))
    fused_run, t_fused = _timed(qlambda.train, config.game, sample, np.random.default_rng(2))
    plain_run, t_plain = _timed(qlambda.train, config.game, sample, np.random.default_rng(2), fused=False)
    q_rates = {"fused": fused_run.episode_plays.sum() / t_fused, "plain": plain_run.episode_plays.sum() / t_plain}
    ga_rates = rollout_rates(config, config.stage2.population, config.stage2.plays)

    rows = [("phase 1: Q(lambda)", t_phase1, PAPER["learning_time_min"]["phase1"]),
            ("phase 2 stage 1: GA on MSE", t_stage1, PAPER["learning_time_min"]["stage1"]),
            ("phase 2 stage 2: closed-loop GA", t_stage2, PAPER["learning_time_min"]["stage2"]),
            ("QLBGFC total", t_phase1 + t_stage1 + t_stage2, PAPER["qlbgfc_total_min"]),
            ("reward-based GA", t_reward, PAPER["learning_time_min"]["reward_ga"])]
    print_fn(f"pe-mujoco bench: kinematic mode, scale {config.scale}, seed {config.seed} "
             f"(numba compile/warm-up {compile_s:.1f} s, not counted)")
    print_fn(f"{'stage':34s} {'this machine':>13s} {'paper (MATLAB)':>15s} {'speed-up':>9s}")
    for name, seconds, paper_min in rows:
        print_fn(f"{name:34s} {seconds:11.2f} s {paper_min:11.2f} min {paper_min * 60 / seconds:8.0f}x")
    print_fn(f"Q(lambda) plays/s: compiled {q_rates['fused']:,.0f}, plain batched-game loop {q_rates['plain']:,.0f} "
             f"(ratio {q_rates['fused'] / q_rates['plain']:.0f}x)")
    print_fn(f"closed-loop GA game-plays/s, population {config.stage2.population}: compiled {ga_rates['fused']:,.0f}, "
             f"plain loop {ga_rates['plain']:,.0f} (ratio {ga_rates['fused'] / ga_rates['plain']:.1f}x)")
    return {"compile_s": compile_s, "phase1_s": t_phase1, "stage1_s": t_stage1, "stage2_s": t_stage2,
            "reward_ga_s": t_reward, "qlambda_plays_per_s": q_rates, "ga_game_plays_per_s": ga_rates}
