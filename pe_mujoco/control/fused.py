"""Compiled fast paths for simulators whose period is a numba kernel (``fused_kernels = True``:
the kinematic one).

They run the very semantics of :meth:`pe_mujoco.core.game.BatchedGame.step` (observation, eq. 8
reward, capture between samples) without returning to Python every period; tests check that
they agree with the plain batched game bit for bit. Other simulators (physics) take the plain
path. (The kernel is imported, not passed as an argument: numba's on-disk cache of functions
that take other compiled functions as arguments breaks when several processes share it.)
"""
from __future__ import annotations

import numpy as np
from numba import njit, prange

from .fuzzy import flc_scalar
from ..core.geometry import line_of_sight_errors, wrap_angle
from ..core.kinematic import advance_game


@njit(cache=True)
def game_period(sim_params, poses, b, steer_p, steer_e, delta_p, delta_e, distance,
                control_period, capture_radius, max_closing):
    """One control period of game b. Returns (delta_p, delta_e, rate_p, rate_e, distance, reward, fraction)
    with fraction >= 0 when the evader is captured during the period (distance is then the capture radius)."""
    fraction = advance_game(poses, b, steer_p, steer_e, sim_params)
    new_dp, new_de, new_distance = line_of_sight_errors(poses[b, 0, 0], poses[b, 0, 1], poses[b, 0, 2],
                                                        poses[b, 1, 0], poses[b, 1, 1], poses[b, 1, 2])
    if fraction >= 0.0:
        new_distance = capture_radius
    reward = min(max((distance - new_distance) / max_closing, -1.0), 1.0)              # eq. (8), as BatchedGame
    rate_p = wrap_angle(new_dp - delta_p) / control_period
    rate_e = wrap_angle(new_de - delta_e) / control_period
    return new_dp, new_de, rate_p, rate_e, new_distance, reward, fraction


@njit(cache=True, parallel=True)
def fuzzy_rollout(sim_params, poses, params_p, params_e, limit_p, limit_e, max_plays,
                  control_period, capture_radius, max_closing, capture_time, reward_sum, plays):
    """B games of fuzzy controller params_p[b] against params_e[b] (each (B, 21)), from poses (B, 2, 3)
    (advanced in place). Fills capture_time (B,) (NaN = escape), reward_sum (B,) (pursuer's) and plays (B,)."""
    for b in prange(poses.shape[0]):
        dp, de, distance = line_of_sight_errors(poses[b, 0, 0], poses[b, 0, 1], poses[b, 0, 2],
                                                poses[b, 1, 0], poses[b, 1, 1], poses[b, 1, 2])
        rate_p = 0.0
        rate_e = 0.0
        capture_time[b] = np.nan
        reward_sum[b] = 0.0
        plays[b] = 0
        if distance <= capture_radius:
            capture_time[b] = 0.0
            continue
        for play in range(max_plays):
            steer_p = flc_scalar(params_p, b, dp, rate_p, limit_p)
            steer_e = flc_scalar(params_e, b, de, rate_e, limit_e)
            dp, de, rate_p, rate_e, distance, reward, fraction = game_period(
                sim_params, poses, b, steer_p, steer_e, dp, de, distance,
                control_period, capture_radius, max_closing)
            reward_sum[b] += reward
            plays[b] = play + 1
            if fraction >= 0.0:
                capture_time[b] = (play + fraction) * control_period
                break
