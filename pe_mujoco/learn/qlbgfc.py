"""Phase 2 of QLBGFC (Algorithm 2): a GA fits each robot's fuzzy controller to its Q(lambda)
lookup table (stage 1, MSE of eq. 20), then a GA fine-tunes both controllers in closed-loop
games with the capture time as fitness (stage 2)."""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..core.config import EVADER, PURSUER, GAConfig, GameConfig, PhysicsConfig, QLambdaConfig
from ..control.fuzzy import flc_on_points, parameter_bounds
from ..core.game import BatchedGame
from ..core.progress import progress_bar
from . import qlambda
from .coevolution import CoevolutionResult, capture_time_fitness, coevolve
from .ga import initial_population, next_generation, rank


@dataclass
class Stage1Result:
    populations: list[np.ndarray]     # [pursuer, evader] (P, 21), sorted by final MSE, best first
    best_mse: np.ndarray              # (iterations, 2)

    @property
    def best(self) -> list[np.ndarray]:
        return [self.populations[PURSUER][0], self.populations[EVADER][0]]


def lookup_mse(populations: np.ndarray, states: np.ndarray, targets: np.ndarray, steer_limit: float) -> np.ndarray:
    """eq. (20): MSE = 1/(2L) sum_l (u_d^l - u_flc^l)^2 for each chromosome of populations (P, 21)."""
    u = flc_on_points(populations, states, steer_limit)                  # (P, L)
    return 0.5 * np.mean((targets[None, :] - u) ** 2, axis=1)


def stage1(lookup_tables: list[dict], game: GameConfig, config: GAConfig, rng: np.random.Generator,
           *, quiet: bool = True) -> Stage1Result:
    """Algorithm 2 stage 1 for both robots: supervised fit to the visited states' greedy actions."""
    populations, history = [], np.zeros((config.iterations, 2))
    for role in (PURSUER, EVADER):
        table = lookup_tables[role]
        visited = np.asarray(table["visited"], dtype=bool)
        if not visited.any():
            visited = np.ones_like(visited)
        states, targets = np.asarray(table["states"])[visited], np.asarray(table["action"])[visited]   # step 1
        limit = game.steer_limits[role]
        low, high = parameter_bounds(limit)
        population = initial_population(rng, low, high, config.population)                        # step 2
        for iteration in progress_bar(range(config.iterations), desc=f"stage 1 ({'pursuer' if role == PURSUER else 'evader'})", quiet=quiet):
            mse = lookup_mse(population, states, targets, limit)                                   # step 3a
            history[iteration, role] = mse.min()
            population = next_generation(rng, population, mse, minimize=True, config=config, low=low, high=high)
        population = population[rank(lookup_mse(population, states, targets, limit), minimize=True)]
        populations.append(population)
    return Stage1Result(populations, history)


def stage2(stage1_result: Stage1Result, game_config: GameConfig, config: GAConfig, rng: np.random.Generator,
           *, mode: str = "kinematic", physics: PhysicsConfig | None = None, quiet: bool = True,
           resume: CoevolutionResult | None = None, on_checkpoint=None) -> CoevolutionResult:
    """Algorithm 2 stage 2: start from the best `population` controllers of stage 1 (step 1), then
    co-evolve on the capture time, ascending for the pursuer and descending for the evader."""
    populations = []
    for population in stage1_result.populations:
        take = np.arange(config.population) % population.shape[0]
        populations.append(population[take])
    game = BatchedGame(game_config, config.population, mode, physics)
    try:
        return coevolve(game, populations, config, rng, capture_time_fitness(config.plays * game_config.control_period),
                        minimize=(True, False), desc="stage 2: closed-loop GA", quiet=quiet, resume=resume,
                        on_checkpoint=on_checkpoint)
    finally:
        game.close()


@dataclass
class QLBGFCResult:
    phase1: qlambda.QLambdaResult
    stage1: Stage1Result
    stage2: CoevolutionResult
    learning_time_s: dict

    @property
    def controllers(self) -> list[np.ndarray]:
        return self.stage2.best


def train(game: GameConfig, qlambda_config: QLambdaConfig, stage1_config: GAConfig, stage2_config: GAConfig,
          rng: np.random.Generator, *, mode: str = "kinematic", physics: PhysicsConfig | None = None,
          quiet: bool = True, phase1: qlambda.QLambdaResult | None = None) -> QLBGFCResult:
    """The whole QLBGFC pipeline: phase 1, stage 1, stage 2, each timed."""
    times = {}
    start = time.perf_counter()
    if phase1 is None:
        phase1 = qlambda.train(game, qlambda_config, rng, mode=mode, physics=physics, quiet=quiet)
        times["phase1"] = time.perf_counter() - start
    start = time.perf_counter()
    s1 = stage1([phase1.lookup_table(PURSUER), phase1.lookup_table(EVADER)], game, stage1_config, rng, quiet=quiet)
    times["stage1"] = time.perf_counter() - start
    start = time.perf_counter()
    s2 = stage2(s1, game, stage2_config, rng, mode=mode, physics=physics, quiet=quiet)
    times["stage2"] = time.perf_counter() - start
    return QLBGFCResult(phase1, s1, s2, times)
