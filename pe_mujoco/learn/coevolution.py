"""Co-evolution of a pursuer and an evader population in closed-loop games (Algorithm 2 stage 2,
and the reward-based GA): chromosome j of the pursuer population plays chromosome j of the
evader population, all P games of an iteration in one batched rollout, from one new random
evader start per iteration."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..core.config import EVADER, PURSUER, GAConfig
from ..control.fuzzy import parameter_bounds
from ..core.game import BatchedGame
from ..control.policies import FuzzyPolicy
from ..core.progress import progress_bar
from ..control.rollout import Rollout, play_games
from .ga import next_generation

# A fitness maps the iteration's rollout to (pursuer fitness (P,), evader fitness (P,)).
Fitness = Callable[[Rollout], tuple[np.ndarray, np.ndarray]]


@dataclass
class CoevolutionResult:
    populations: list[np.ndarray]     # [pursuer, evader] (P, 21), parents first, best at index 0
    best_fitness: np.ndarray          # (iterations, 2) best of each population per iteration
    mean_fitness: np.ndarray          # (iterations, 2)
    starts: np.ndarray                # (iterations, 2) the evader start of each iteration
    iterations_done: int = 0          # < iterations while the run is unfinished (a checkpoint)

    def arrays(self) -> dict:
        return {"pursuer": self.populations[PURSUER], "evader": self.populations[EVADER],
                "best_fitness": self.best_fitness, "mean_fitness": self.mean_fitness, "starts": self.starts}

    @classmethod
    def from_arrays(cls, arrays: dict, iterations_done: int) -> "CoevolutionResult":
        return cls([arrays["pursuer"], arrays["evader"]], arrays["best_fitness"], arrays["mean_fitness"],
                   arrays["starts"], iterations_done)

    @property
    def best(self) -> list[np.ndarray]:
        return [self.populations[PURSUER][0], self.populations[EVADER][0]]


def coevolve(game: BatchedGame, populations: list[np.ndarray], config: GAConfig, rng: np.random.Generator,
             fitness: Fitness, minimize: tuple[bool, bool], *, desc: str, quiet: bool = True,
             resume: CoevolutionResult | None = None, on_checkpoint=None, checkpoint_every: int = 10) -> CoevolutionResult:
    """Run the GA's iterations; `resume` continues a checkpoint (with `rng` restored to its state),
    and `on_checkpoint(result)` is called every `checkpoint_every` iterations."""
    if game.batch_size != config.population or any(p.shape[0] != config.population for p in populations):
        raise ValueError(f"game batch and both populations must have ga.population = {config.population} rows")
    bounds = [parameter_bounds(limit) for limit in game.config.steer_limits]
    if resume is None:
        populations = [p.copy() for p in populations]
        best, mean, starts = (np.zeros((config.iterations, 2)) for _ in range(3))
        first = 0
    else:
        populations = [p.copy() for p in resume.populations]
        best, mean, starts = resume.best_fitness.copy(), resume.mean_fitness.copy(), resume.starts.copy()
        first = resume.iterations_done
    for iteration in progress_bar(range(first, config.iterations), desc=desc, quiet=quiet,
                                  total=config.iterations - first):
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
        done = iteration + 1
        if on_checkpoint is not None and done < config.iterations and done % checkpoint_every == 0:
            on_checkpoint(CoevolutionResult(populations, best, mean, starts, done))
    return CoevolutionResult(populations, best, mean, starts, config.iterations)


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
