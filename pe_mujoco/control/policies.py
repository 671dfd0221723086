"""Every way to steer, with one batched call: ``policy(observation) -> steering (B,)``.

A policy steers one robot (its `role`: 0 pursuer, 1 evader) in B games at once.
"""
from __future__ import annotations

import numpy as np

from ..core.config import EVADER, PURSUER, GameConfig, QLambdaConfig
from ..core.game import Observation
from .fuzzy import flc_output, parameter_bounds
from .tabular import state_indices, states_per_axis


class ClassicalPolicy:
    """The classical ("optimal") strategy u_i = sat(delta_i): turn toward the line of sight at the
    steering limit (pursuer), or turn to run away along it (evader)."""

    name = "classical"

    def __init__(self, role: int, game: GameConfig):
        self.role = role
        self.steer_limit = game.steer_limits[role]

    def __call__(self, obs: Observation) -> np.ndarray:
        return np.clip(obs.delta[:, self.role], -self.steer_limit, self.steer_limit)


class SharpTurnEvader:
    """Runs along the line of sight until the pursuer is closer than its minimum turning radius
    R_p / tan(u_p,max), then turns at full lock toward the side of the pursuer's heading it is on."""

    name = "sharp-turn"

    def __init__(self, game: GameConfig, turn_distance: float | None = None):
        self.role = EVADER
        self.steer_limit = game.evader_steer_limit
        self.turn_distance = game.pursuer_min_turn_radius if turn_distance is None else turn_distance

    def __call__(self, obs: Observation) -> np.ndarray:
        side = np.where(obs.delta[:, PURSUER] >= 0.0, 1.0, -1.0)
        run = np.clip(obs.delta[:, EVADER], -self.steer_limit, self.steer_limit)
        return np.where(obs.distance < self.turn_distance, side * self.steer_limit, run)


class LookupTablePolicy:
    """Plays a Q(lambda) lookup table: the greedy action of the discretised state (Q(lambda) only)."""

    name = "qlambda"

    def __init__(self, role: int, greedy_steering: np.ndarray, qlambda: QLambdaConfig):
        self.role = role
        self.greedy_steering = np.asarray(greedy_steering, dtype=float)
        self.qlambda = qlambda
        if self.greedy_steering.shape != (states_per_axis(qlambda) ** 2,):
            raise ValueError(f"greedy_steering must have one entry per state ({states_per_axis(qlambda) ** 2}), "
                             f"got shape {self.greedy_steering.shape}")

    def __call__(self, obs: Observation) -> np.ndarray:
        return self.greedy_steering[state_indices(obs.delta[:, self.role], obs.delta_rate[:, self.role], self.qlambda)]


class FuzzyPolicy:
    """A TSK fuzzy controller (eq. 24): params (21,) for one controller, or (B, 21), one per game."""

    name = "fuzzy"

    def __init__(self, role: int, params: np.ndarray, game: GameConfig):
        self.role = role
        self.params = np.asarray(params, dtype=float)
        self.steer_limit = game.steer_limits[role]

    def __call__(self, obs: Observation) -> np.ndarray:
        inputs = np.stack([obs.delta[:, self.role], obs.delta_rate[:, self.role]], axis=-1)
        return flc_output(self.params, inputs, self.steer_limit)


def random_fuzzy_players(game: GameConfig, size: int, seed: int = 1) -> list[FuzzyPolicy]:
    """[pursuer, evader]: `size` fuzzy controllers each, drawn uniformly within the parameter bounds
    of each robot's steering limit by default_rng(seed) (pursuer first); the benchmarks' populations."""
    rng = np.random.default_rng(seed)
    return [FuzzyPolicy(role, rng.uniform(*parameter_bounds(game.steer_limits[role]), (size, 21)), game)
            for role in (PURSUER, EVADER)]
