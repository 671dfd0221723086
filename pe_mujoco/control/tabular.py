"""The Q(lambda) state and action grids (Algorithm 1), shared by the learner and the lookup-table policy.

    state   s = (delta, delta_rate), each clipped to [-limit, limit] and discretised by `state_step`
            (the paper: [-1, 1] by 0.2 -> 11 x 11 = 121 states)
    action  steering by `action_step` over the robot's range (the paper: 11 pursuer, 21 evader actions)
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..core.config import QLambdaConfig


def action_values(steer_limit: float, action_step: float) -> np.ndarray:
    """The discrete steering angles: -limit, -limit + step, ..., limit."""
    count = int(round(2 * steer_limit / action_step)) + 1
    return np.linspace(-steer_limit, steer_limit, count)


def states_per_axis(config: QLambdaConfig) -> int:
    return int(round(2 * config.state_limit / config.state_step)) + 1


def state_centers(config: QLambdaConfig) -> np.ndarray:
    """(S, 2) the (delta, delta_rate) value each state index stands for."""
    axis = np.linspace(-config.state_limit, config.state_limit, states_per_axis(config))
    return np.stack(np.meshgrid(axis, axis, indexing="ij"), axis=-1).reshape(-1, 2)


@njit(cache=True)
def state_index(delta, delta_rate, limit, step, per_axis):
    i = int(math.floor((min(max(delta, -limit), limit) + limit) / step + 0.5))
    j = int(math.floor((min(max(delta_rate, -limit), limit) + limit) / step + 0.5))
    return min(i, per_axis - 1) * per_axis + min(j, per_axis - 1)


def state_indices(delta: np.ndarray, delta_rate: np.ndarray, config: QLambdaConfig) -> np.ndarray:
    """Vectorised state_index for arrays (B,)."""
    per_axis = states_per_axis(config)
    limit, step = config.state_limit, config.state_step
    i = np.floor((np.clip(delta, -limit, limit) + limit) / step + 0.5).astype(np.int64)
    j = np.floor((np.clip(delta_rate, -limit, limit) + limit) / step + 0.5).astype(np.int64)
    return np.minimum(i, per_axis - 1) * per_axis + np.minimum(j, per_axis - 1)


def greedy_actions(q_table: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """Greedy action index per state (eq. 10); ties (unvisited states) go to the smallest |u|."""
    best = q_table.max(axis=1, keepdims=True)
    cost = np.where(q_table >= best, np.abs(actions)[None, :], np.inf)
    return np.argmin(cost, axis=1)


