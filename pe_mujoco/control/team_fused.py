"""The compiled fast path of team games: B kinematic team games of the classical or fuzzy
controllers, each to its end, in one call.

A period here is the team simulator's kernel (:func:`~pe_mujoco.core.team_kinematic.advance_team_game`)
and the team rules (:mod:`pe_mujoco.core.team_rules`), the very functions
:meth:`~pe_mujoco.core.team_game.TeamGame.step` calls, without returning to Python; the tests
check it against the plain loop bit for bit. Each role's controller is shared by its team: the
classical rule u = sat(delta) or a fuzzy controller (eq. 24) on each robot's (delta, delta_rate)
toward its assigned opponent, one controller per game (params (B, 21)).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ..core.kinematic import FAR
from ..core.team_kinematic import advance_team_game, stop_evader
from ..core.team_rules import END_FIRST, first_captures_game, period_team_game
from .fuzzy import flc_scalar

CLASSICAL, FUZZY = 0, 1           # a role's controller kind


@njit(cache=True, parallel=True)
def team_rollout(poses, n, kinds, params_p, params_e, role_limits, limits, speeds, wheelbases, rules, max_plays, alive, pair_delta,
                 pair_rate, pair_distance, target, previous_reward, capture_time, captured_by, delta, delta_rate, distance,
                 plays, done, failed, reward_sum, start, turn_rates, moving, pair_fraction, fraction_now, capturer_now,
                 reward, steering):
    """Play every game not yet `done` of the started team games to its end, in place: the team
    game's own arrays (see :class:`~pe_mujoco.core.team_game.TeamGame`). kinds (2,): the pursuers'
    and the evaders' controller (CLASSICAL or FUZZY, params_p / params_e (B, 21)); role_limits (2,)
    the steering limit a role's fuzzy controller outputs within (its policy's), limits (R,) each
    robot's own, to which every steering is clipped (as the game clips a policy's). reward_sum
    (B, R) adds each robot's rewards; failed (B,): a position beyond kinematic.FAR or not finite
    (the game ends, its period without reward or capture)."""
    robots = poses.shape[1]
    m = robots - n
    dt, radius = rules[0], rules[1]
    end_first = rules[END_FIRST] == 1.0
    for game in prange(poses.shape[0]):
        b = np.int64(game)
        if done[b]:
            continue
        for _ in range(max_plays):
            for r in range(robots):
                if r >= n and not alive[b, r - n]:
                    steering[b, r] = 0.0
                    continue
                kind = kinds[0] if r < n else kinds[1]
                if kind == CLASSICAL:
                    u = delta[b, r]
                elif r < n:
                    u = flc_scalar(params_p, b, delta[b, r], delta_rate[b, r], role_limits[0])
                else:
                    u = flc_scalar(params_e, b, delta[b, r], delta_rate[b, r], role_limits[1])
                steering[b, r] = min(max(u, -limits[r]), limits[r])
            advance_team_game(b, poses, steering, alive, speeds, wheelbases, n, dt, radius, start, turn_rates, moving,
                              pair_fraction)
            bad = False
            for r in range(robots):
                if not (abs(poses[b, r, 0]) <= FAR and abs(poses[b, r, 1]) <= FAR and math.isfinite(poses[b, r, 2])):
                    bad = True
            if bad:
                failed[b] = True
                done[b] = True
                plays[b] += 1
                break
            if first_captures_game(b, pair_fraction, alive, end_first, fraction_now, capturer_now):
                for j in range(m):
                    if capturer_now[b, j] >= 0:
                        stop_evader(b, n + j, fraction_now[b, j], dt, poses, start, turn_rates, moving)
            period_team_game(b, poses, plays, n, m, rules, speeds, fraction_now, capturer_now, alive, pair_delta,
                             pair_rate, pair_distance, target, previous_reward, capture_time, captured_by, reward, delta,
                             delta_rate, distance)
            for r in range(robots):
                reward_sum[b, r] += reward[b, r]
            caught = 0
            for j in range(m):
                if not alive[b, j]:
                    caught += 1
            if (end_first and caught > 0) or caught == m or plays[b] >= max_plays:
                done[b] = True
                break
