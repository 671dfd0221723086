"""The reward-based GA baseline (section V-A): controllers initialised at random and co-evolved
with the summed eq. (8) reward over a 600-play game as fitness, which both robots maximise."""
from __future__ import annotations

import numpy as np

from ..config import GAConfig, GameConfig
from ..fuzzy import parameter_bounds
from ..game import BatchedGame
from .coevolution import CoevolutionResult, coevolve, reward_fitness
from .ga import initial_population


def train(game_config: GameConfig, config: GAConfig, rng: np.random.Generator, *, mode: str = "kinematic",
          simulator_options: dict | None = None, quiet: bool = True) -> CoevolutionResult:
    populations = [initial_population(rng, *parameter_bounds(limit), config.population)
                   for limit in game_config.steer_limits]
    game = BatchedGame(game_config, config.population, mode, **(simulator_options or {}))
    try:
        return coevolve(game, populations, config, rng, reward_fitness, minimize=(False, False),
                        desc="reward-based GA", quiet=quiet)
    finally:
        game.close()
