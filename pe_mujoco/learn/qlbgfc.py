"""Phase 2 of QLBGFC (Algorithm 2): a GA fits each robot's fuzzy controller to its Q(lambda)
lookup table (stage 1, MSE of eq. 20), then a GA fine-tunes both controllers in closed-loop
games with the capture time as fitness (stage 2). Phase 1 is :mod:`pe_mujoco.learn.qlambda`; the
whole pipeline (phase 1, stage 1, stage 2, timed and checkpointed) is run by
:func:`pe_mujoco.study.driver.train`."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..control.fuzzy import flc_on_points, parameter_bounds
from ..core.config import EVADER, PURSUER, GAConfig, GameConfig, PhysicsConfig
from ..core.game import BatchedGame
from ..core.progress import progress_bar
from .coevolution import CoevolutionResult, capture_time_fitness, coevolve, select_controllers, with_selection
from .ga import initial_population, next_generation, rank


@dataclass
class Stage1Result:
    populations: list[np.ndarray]     # [pursuer, evader] (P, 21), sorted by final MSE, best first
    best_mse: np.ndarray              # (iterations, 2)
    chosen: np.ndarray | None = None  # (2,) the reported row of each population (None: row 0, the least MSE)
    validation_scores: np.ndarray | None = None   # (2, candidates) mean validation capture time (s)

    @property
    def best(self) -> list[np.ndarray]:
        """The reported [pursuer, evader] controllers: stage1.select = "last" keeps the least MSE,
        "validation" the best closed-loop candidate among the least-MSE ones (see GAConfig)."""
        chosen = self.chosen if self.chosen is not None else (0, 0)
        return [self.populations[PURSUER][int(chosen[PURSUER])], self.populations[EVADER][int(chosen[EVADER])]]


def lookup_mse(populations: np.ndarray, states: np.ndarray, targets: np.ndarray, steer_limit: float) -> np.ndarray:
    """eq. (20): MSE = 1/(2L) sum_l (u_d^l - u_flc^l)^2 for each chromosome of populations (P, 21)."""
    u = flc_on_points(populations, states, steer_limit)                  # (P, L)
    return 0.5 * np.mean((targets[None, :] - u) ** 2, axis=1)


def stage1(lookup_tables: list[dict], game: GameConfig, config: GAConfig, rng: np.random.Generator,
           *, quiet: bool = True, mode: str = "kinematic", physics: PhysicsConfig | None = None) -> Stage1Result:
    """Algorithm 2 stage 1 for both robots: supervised fit to the visited states' greedy actions;
    then the reported pair is chosen by config.select (closed-loop capture time on validation
    starts, in `mode`; it does not draw from `rng`)."""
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
        desc = f"stage 1 ({'pursuer' if role == PURSUER else 'evader'})"
        for iteration in progress_bar(range(config.iterations), desc=desc, quiet=quiet):
            mse = lookup_mse(population, states, targets, limit)                                   # step 3a
            history[iteration, role] = mse.min()
            population = next_generation(rng, population, mse, minimize=True, config=config, low=low, high=high)
        population = population[rank(lookup_mse(population, states, targets, limit), minimize=True)]
        populations.append(population)
    chosen, scores = select_controllers(populations, game, config, capture_time_fitness(config.plays * game.control_period),
                                        (True, False), mode=mode, physics=physics)
    return Stage1Result(populations, history, chosen, scores)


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
    fitness = capture_time_fitness(config.plays * game_config.control_period)
    try:
        result = coevolve(game, populations, config, rng, fitness, minimize=(True, False),
                          desc="stage 2: closed-loop GA", quiet=quiet, resume=resume, on_checkpoint=on_checkpoint)
    finally:
        game.close()
    return with_selection(result, game_config, config, fitness, (True, False), mode=mode, physics=physics)
