"""The reward-based GA baseline (section V-A): controllers initialised at random and co-evolved
with the summed eq. (8) reward over a 600-play game as fitness, which both robots maximise; the
reported pair is chosen by config.select (see GAConfig), on the same fitness. In a team game a
chromosome is its team's shared controller and the fitness the team's summed reward."""
from __future__ import annotations

import numpy as np

from ..control.fuzzy import parameter_bounds
from ..core.config import GAConfig, GameConfig, PhysicsConfig
from .coevolution import CoevolutionResult, coevolve, population_game, reward_fitness, with_selection
from .ga import initial_population


def train(game_config: GameConfig, config: GAConfig, rng: np.random.Generator, *, mode: str = "kinematic",
          physics: PhysicsConfig | None = None, quiet: bool = True, resume: CoevolutionResult | None = None,
          on_checkpoint=None) -> CoevolutionResult:
    populations = None if resume is not None else [initial_population(rng, *parameter_bounds(limit), config.population)
                                                   for limit in game_config.steer_limits]
    game = population_game(game_config, config.population, mode, physics)
    try:
        result = coevolve(game, populations or resume.populations, config, rng, reward_fitness, minimize=(False, False),
                          desc="reward-based GA", quiet=quiet, resume=resume, on_checkpoint=on_checkpoint)
    finally:
        game.close()
    return with_selection(result, game_config, config, reward_fitness, (False, False), mode=mode, physics=physics)
