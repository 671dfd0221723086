"""Co-evolution of a pursuer and an evader population in closed-loop games (Algorithm 2 stage 2,
and the reward-based GA): chromosome j of the pursuer population plays chromosome j of the
evader population, all P games of an iteration in one batched rollout, from one new random
evader start per iteration."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..config import EVADER, PURSUER, GAConfig
from ..fuzzy import parameter_bounds
from ..game import BatchedGame
from ..policies import FuzzyPolicy
from ..progress import progress_bar
from ..rollout import Rollout, play_games
from .ga import next_generation

# A fitness maps the iteration's rollout to (pursuer fitness (P,), evader fitness (P,)).
Fitness = Callable[[Rollout], tuple[np.ndarray, np.ndarray]]


@dataclass
class CoevolutionResult:
    populations: list[np.ndarray]     # [pursuer, evader] (P, 21), parents first, best at index 0
    best_fitness: np.ndarray          # (iterations, 2) best of each population per iteration
    mean_fitness: np.ndarray          # (iterations, 2)
    starts: np.ndarray                # (iterations, 2) the evader start of each iteration

    @property
    def best(self) -> list[np.ndarray]:
        return [self.populations[PURSUER][0], self.populations[EVADER][0]]


def coevolve(game: BatchedGame, populations: list[np.ndarray], config: GAConfig, rng: np.random.Generator,
             fitness: Fitness, minimize: tuple[bool, bool], *, desc: str, quiet: bool = True) -> CoevolutionResult:
    if game.batch_size != config.population or any(p.shape[0] != config.population for p in populations):
        raise ValueError(f"game batch and both populations must have ga.population = {config.population} rows")
    bounds = [parameter_bounds(limit) for limit in game.config.steer_limits]
    populations = [p.copy() for p in populations]
    best = np.zeros((config.iterations, 2))
    mean = np.zeros((config.iterations, 2))
    starts = np.zeros((config.iterations, 2))
    for iteration in progress_bar(range(config.iterations), desc=desc, quiet=quiet):
        starts[iteration] = game.random_evader_starts(rng, 1)[0]                       # step 2a
        rollout = play_games(game, FuzzyPolicy(PURSUER, populations[PURSUER], game.config),
                             FuzzyPolicy(EVADER, populations[EVADER], game.config),
                             starts[iteration], config.plays)                           # steps 2b i-vi
        scores = fitness(rollout)
        for role in (PURSUER, EVADER):
            score = np.asarray(scores[role], dtype=float)
            best[iteration, role] = score.min() if minimize[role] else score.max()
            mean[iteration, role] = score.mean()
            low, high = bounds[role]
            populations[role] = next_generation(rng, populations[role], score, minimize=minimize[role],
                                                config=config, low=low, high=high)     # steps 2d-f
    return CoevolutionResult(populations, best, mean, starts)


def capture_time_fitness(horizon_s: float) -> Fitness:
    """Stage 2: the capture time, an escape counting as the whole horizon (both populations score it;
    the pursuer's is sorted ascending, the evader's descending)."""
    def fitness(rollout: Rollout):
        time = np.where(rollout.captured, rollout.capture_time, horizon_s)
        return time, time
    return fitness


def reward_fitness(rollout: Rollout):
    """Reward-based GA: each robot's summed eq. (8) reward over the game, which both maximise."""
    return rollout.reward_sum[:, PURSUER], rollout.reward_sum[:, EVADER]
