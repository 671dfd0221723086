"""Compiled fast paths for simulators whose period is a numba kernel (``fused_kernels = True``:
the kinematic one).

A period here is the simulator's kernel followed by the period's rules of
:mod:`pe_mujoco.core.period` -- the very functions :meth:`pe_mujoco.core.game.BatchedGame.step`
calls -- without returning to Python every period; tests check that they agree with the plain
batched game bit for bit. Other simulators (physics) take the plain path. (The kernel is
imported, not passed as an argument: numba's on-disk cache of functions that take other compiled
functions as arguments breaks when several processes share it.)

Every game index passed to the scalar kernels is an int64 (not a literal, not prange's unsigned
index), so that each is compiled once, for the plain batched game and the fused paths alike.

``sim_params`` is the simulator's parameter array (it moves the cars), ``rules`` the game's
(:func:`pe_mujoco.core.period.game_rules`: T, capture radius, Delta D_max, reward kind). Each game
carries its previous eq. (8) value (0 at a start) for the period's rules, as the batched game does.
"""
from __future__ import annotations

import numpy as np
from numba import njit, prange

from ..core.kinematic import advance_game
from ..core.period import period_rules, start_rules
from .fuzzy import flc_scalar


@njit(cache=True)
def game_period(sim_params, rules, poses, b, steer_p, steer_e, delta_p, delta_e, distance, previous_reward, plays):
    """One control period of game b from the observation (delta_p, delta_e, distance) and the previous
    eq. (8) value after `plays` periods: the simulator's kernel, then :func:`period_rules`. Returns
    what period_rules returns: (delta_p, delta_e, rate_p, rate_e, distance, reward_p, eq8_p,
    captured, capture_time)."""
    fraction = advance_game(poses, b, steer_p, steer_e, sim_params)
    return period_rules(poses, b, delta_p, delta_e, distance, previous_reward, fraction, plays, rules)


@njit(cache=True, parallel=True)
def fuzzy_rollout(sim_params, rules, poses, params_p, params_e, limit_p, limit_e, max_plays,
                  delta, delta_rate, distance, captured, capture_time, reward_sum, plays):
    """B games of fuzzy controller params_p[b] against params_e[b] (each (B, 21)), from poses (B, 2, 3)
    (advanced in place), each to its end. Fills the end state -- delta, delta_rate (B, 2), distance,
    captured, capture_time (B,) (NaN = escape) -- and reward_sum (B,) (pursuer's) and plays (B,)."""
    for game in prange(poses.shape[0]):
        b = np.int64(game)                        # prange's index is unsigned: one kernel type (int64) for every caller
        dp, de, dist, caught = start_rules(poses, b, rules)
        rate_p = 0.0
        rate_e = 0.0
        time = 0.0 if caught else np.nan
        total = 0.0
        eq8 = 0.0                                 # the previous eq. (8) value: 0 at the start
        played = 0
        if not caught:
            for play in range(max_plays):
                steer_p = flc_scalar(params_p, b, dp, rate_p, limit_p)
                steer_e = flc_scalar(params_e, b, de, rate_e, limit_e)
                dp, de, rate_p, rate_e, dist, reward, eq8, caught, time = game_period(
                    sim_params, rules, poses, b, steer_p, steer_e, dp, de, dist, eq8, play)
                total += reward
                played = play + 1
                if caught:
                    break
        delta[b, 0], delta[b, 1] = dp, de
        delta_rate[b, 0], delta_rate[b, 1] = rate_p, rate_e
        distance[b] = dist
        captured[b] = caught
        capture_time[b] = time
        reward_sum[b] = total
        plays[b] = played
