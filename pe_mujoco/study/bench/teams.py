"""Team games' speed, measured in one run: game-plays/s (and per robot) for 1v1 against 3v1 in both
modes, the physics batch's closed loop against open-loop ``mujoco.batch`` on the same scene, and
paper-scale QLBGFC for 2v1 next to 1v1.

    pe-mujoco bench --teams
"""
from __future__ import annotations

import time

import numpy as np

from ...control.fuzzy import parameter_bounds
from ...control.policies import FuzzyPolicy
from ...control.teams import TeamPlayers, play_team_games
from ...core.config import EVADER, PURSUER, GameConfig, PhysicsConfig
from ...core.team_game import TeamGame

SIZES = ((1, 1), (3, 1))


def _players(game: GameConfig, population: int, seed: int = 1) -> TeamPlayers:
    """A population of fuzzy controllers for each role (one per game), shared by each team."""
    rng = np.random.default_rng(seed)
    return TeamPlayers(game, FuzzyPolicy(PURSUER, rng.uniform(*parameter_bounds(game.pursuer_steer_limit), (population, 21)), game),
                       FuzzyPolicy(EVADER, rng.uniform(*parameter_bounds(game.evader_steer_limit), (population, 21)), game))


def _far_starts(game: GameConfig, population: int) -> np.ndarray:
    """Starts with the evaders 1 km away: no capture, every game runs every period."""
    starts = np.array(game.start_poses())
    starts[game.pursuers:, 0] += 1000.0
    return np.broadcast_to(starts, (population, game.robots, 3))


def kinematic_team_rates(population: int = 100, plays: int = 600, repeats: int = 3) -> dict:
    """Compiled game-plays/s of B kinematic team games of fuzzy controllers, for each size."""
    rates = {}
    for pursuers, evaders in SIZES:
        game = GameConfig(pursuers=pursuers, evaders=evaders)
        team = TeamGame(game, population)
        players = _players(game, population)
        starts = _far_starts(game, population)
        play_team_games(team, players, starts, 5)                         # compile / warm up
        seconds, total = 0.0, 0
        for _ in range(repeats):
            started = time.perf_counter()
            outcome = play_team_games(team, players, starts, plays)
            seconds += time.perf_counter() - started
            total += int(outcome.plays.sum())
        rates[f"{pursuers}v{evaders}"] = {"game_plays_per_s": total / seconds,
                                          "robot_plays_per_s": total * game.robots / seconds}
    return rates


def physics_team_rates(physics: PhysicsConfig | None = None, population: int = 100, plays: int = 40,
                       rounds: int = 5) -> dict:
    """For each size: closed-loop game-plays/s of B physics team games (fuzzy controllers) and the
    same worlds stepped open-loop by mujoco.batch (no controller: the limit), medians of `rounds`
    alternating measurements, and their ratio."""
    from mujoco import batch as mujoco_batch
    physics = PhysicsConfig.coerce(physics)
    rates = {}
    for pursuers, evaders in SIZES:
        game = GameConfig(pursuers=pursuers, evaders=evaders)
        team = TeamGame(game, population, "physics", physics)
        simulator = team.simulator
        players = _players(game, population)
        starts = _far_starts(game, population)
        worlds = mujoco_batch.Batch(simulator.model, nsim=population, nthread=simulator.threads)
        play_team_games(team, players, starts, 3)                         # warm up
        worlds.step(nstep=simulator.substeps)
        closed, opened = [], []
        for _ in range(rounds):
            started = time.perf_counter()
            outcome = play_team_games(team, players, starts, plays)
            closed.append(int(outcome.plays.sum()) * simulator.substeps / (time.perf_counter() - started))
            started = time.perf_counter()
            for _ in range(plays):
                worlds.step(nstep=simulator.substeps)
            opened.append(population * plays * simulator.substeps / (time.perf_counter() - started))
        team.close()
        steps, limit = float(np.median(closed)), float(np.median(opened))
        rates[f"{pursuers}v{evaders}"] = {"game_plays_per_s": steps / simulator.substeps,
                                          "robot_plays_per_s": steps / simulator.substeps * game.robots,
                                          "mujoco_steps_per_s": steps, "open_loop_mujoco_steps_per_s": limit,
                                          "closed_over_open_loop": steps / limit}
    rates["population"] = population
    return rates


def team_training(scale: str = "paper") -> dict:
    """QLBGFC at `scale` in kinematic mode for 1v1 and 2v1, in one run: each one's wall time, its
    phase-1 game-plays and robot-plays, and 2v1 over 1v1 (a 2v1 game-play moves three robots)."""
    from ...core.config import preset, with_overrides
    from ..pipeline import driver
    from ..pipeline import techniques as tech
    times = {}
    for pursuers in (1, 2):
        config = with_overrides(preset(scale), {"game.pursuers": pursuers})
        driver.train("qlbgfc", with_overrides(config, {"qlambda.episodes": 2, "stage1.iterations": 1, "stage2.iterations": 1}))
        trained = driver.train("qlbgfc", config)                                       # (compiled above)
        plays = int(trained.phase1.episode_plays.sum())
        times[f"{pursuers}v1"] = {"wall_s": tech.qlbgfc_wall_s(trained.learning_time_s), "phase1_game_plays": plays,
                                  "phase1_robot_plays": plays * (pursuers + 1)}
    times["ratio_2v1_over_1v1"] = times["2v1"]["wall_s"] / times["1v1"]["wall_s"]
    times["scale"] = scale
    return times


def team_rates(physics: PhysicsConfig | None = None, *, scale: str = "paper", training: bool = True) -> dict:
    rates = {"kinematic": kinematic_team_rates(), "physics": physics_team_rates(physics)}
    if training:
        rates["training"] = team_training(scale)
    return rates


def format_team_rates(rates: dict) -> str:
    kinematic, physics = rates["kinematic"], rates["physics"]
    lines = [f"team games, population {physics['population']} of fuzzy controllers (game-plays/s; per robot in brackets):"]
    for size in ("1v1", "3v1"):
        k, p = kinematic[size], physics[size]
        lines.append(f"  {size}: kinematic compiled {k['game_plays_per_s']:,.0f} ({k['robot_plays_per_s']:,.0f}); "
                     f"physics {p['game_plays_per_s']:,.0f} ({p['robot_plays_per_s']:,.0f}), closed loop "
                     f"{p['mujoco_steps_per_s']:,.0f} against open-loop mujoco.batch {p['open_loop_mujoco_steps_per_s']:,.0f} "
                     f"MuJoCo steps/s: {p['closed_over_open_loop']:.0%}")
    training = rates.get("training")
    if training:
        one, two = training["1v1"], training["2v1"]
        lines.append(f"  QLBGFC at the {training['scale']} scale, kinematic: 1v1 {one['wall_s']:.2f} s, 2v1 {two['wall_s']:.2f} s "
                     f"({training['ratio_2v1_over_1v1']:.2f}x; phase 1 {one['phase1_game_plays']:,} and "
                     f"{two['phase1_game_plays']:,} game-plays)")
    return "\n".join(lines)
