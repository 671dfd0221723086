"""The rules of one control period, written once.

The simulator (kinematic or physics) only moves the cars and says when, within the period, the
distance first fell to the capture radius. Everything else a period means is here:

    observation   delta_i = atan2(y_e - y_p, x_e - x_p) - theta_i (eq. 16), wrapped to (-pi, pi];
                  delta_rate_i = wrap(delta_i(t+1) - delta_i(t)) / T; distance D (eq. 5)
    reward        eq. (8): r_p = (D(t) - D(t+1)) / Delta D_max, r_e = -r_p, clipped to [-1, 1]
                  (game.reward = "paper"); game.reward = "difference" (an ablation): the difference
                  of successive eq. (8) values, r'_{t+1} = r_{t+1} - r_t with r_0 = 0 at a start, in
                  [-2, 2] (each game carries its previous eq. (8) value); over a game it sums to the
                  last period's eq. (8) value
    capture       D is the capture radius at the capture instant; capture time = (plays + fraction) T
    start         delta_rate = 0 (no previous sample); a game that starts within the capture
                  radius is captured at time 0

:func:`start_rules` and :func:`period_rules` are the scalar kernels (one game). The batched game
calls them through :func:`start_batch` / :func:`period_batch`; the compiled fast paths
(:mod:`pe_mujoco.control.fused`, the fused Q(lambda) episode) call them directly. A change to the
rules is one edit here.

``rules`` is the float array (4,) ``[T, capture_radius, Delta D_max, reward kind]`` of
:func:`game_rules` (reward kind: the index of game.reward in ``GameConfig.REWARDS``, 0 = eq. (8)).

Caveat when editing: numba's on-disk cache (``cache=True``) checks only the file that defines a
kernel; :mod:`pe_mujoco.core.kernel_cache` drops the whole cache when any kernel file changes, so
the kernels of ``control/fused.py`` and ``learn/qlambda.py`` pick up an edit here.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from .config import GameConfig
from .geometry import closing_reward, line_of_sight_errors, wrap_angle

CONTROL_PERIOD, CAPTURE_RADIUS, MAX_CLOSING, REWARD_KIND = 0, 1, 2, 3   # the layout of `rules`
REWARDS = GameConfig.REWARDS                                          # game.reward's options, by index
PAPER_REWARD, DIFFERENCE_REWARD = REWARDS.index("paper"), REWARDS.index("difference")


def game_rules(config: GameConfig) -> np.ndarray:
    """``[T, capture_radius, Delta D_max (eq. 7), reward kind]`` of a configuration, for the kernels."""
    return np.array([config.control_period, config.capture_radius, config.max_closing_distance,
                     float(REWARDS.index(config.reward))])


@njit(cache=True)
def start_rules(poses, b, rules):
    """The observation of game b at the start: (delta_p, delta_e, distance, captured).

    delta_rate is 0 at the start, and so is the previous eq. (8) reward r_0 that the caller
    carries into :func:`period_rules`; `captured` (the start-of-game capture test) means the game
    is over at time 0.
    """
    delta_p, delta_e, distance = line_of_sight_errors(poses[b, 0, 0], poses[b, 0, 1], poses[b, 0, 2],
                                                      poses[b, 1, 0], poses[b, 1, 1], poses[b, 1, 2])
    return delta_p, delta_e, distance, distance <= rules[CAPTURE_RADIUS]


@njit(cache=True)
def period_rules(poses, b, delta_p, delta_e, distance, previous_reward, fraction, plays, rules):
    """One period of game b after the simulator moved its cars to poses[b].

    delta_p, delta_e, distance: the observation before the period; previous_reward: the pursuer's
    eq. (8) value of the period before (0.0 at a start); fraction: when within the period the evader
    was captured (-1.0: not captured); plays: periods played before this one.
    Returns (delta_p, delta_e, rate_p, rate_e, distance, reward_p, eq8_p, captured, capture_time):
    reward_p is the pursuer's reward by game.reward (the evader's is -reward_p), eq8_p this period's
    eq. (8) value (the next period's previous_reward), capture_time NaN when not captured.
    """
    control_period = rules[CONTROL_PERIOD]
    new_dp, new_de, new_distance = line_of_sight_errors(poses[b, 0, 0], poses[b, 0, 1], poses[b, 0, 2],
                                                        poses[b, 1, 0], poses[b, 1, 1], poses[b, 1, 2])
    captured = fraction >= 0.0
    capture_time = math.nan
    if captured:
        new_distance = rules[CAPTURE_RADIUS]                       # D at the capture instant
        capture_time = (plays + fraction) * control_period
    # eq. (8). Exact arcs keep |r| <= 1 (|Delta D| <= (V_p + V_e) T by the triangle inequality);
    # physics cars can pass their speed by a fraction of a percent: clip.
    eq8 = min(max(closing_reward(distance, new_distance, rules[MAX_CLOSING]), -1.0), 1.0)
    reward = eq8 - previous_reward if rules[REWARD_KIND] == DIFFERENCE_REWARD else eq8
    rate_p = wrap_angle(new_dp - delta_p) / control_period
    rate_e = wrap_angle(new_de - delta_e) / control_period
    return new_dp, new_de, rate_p, rate_e, new_distance, reward, eq8, captured, capture_time


@njit(cache=True)
def start_batch(poses, rules, delta, delta_rate, distance, previous_reward, captured, capture_time):
    """:func:`start_rules` for every game: fills delta (B, 2), delta_rate (B, 2) = 0, distance (B,),
    previous_reward (B,) = 0, captured (B,) and capture_time (B,) (0 where captured at the start,
    else NaN)."""
    for b in range(poses.shape[0]):
        delta[b, 0], delta[b, 1], distance[b], captured[b] = start_rules(poses, b, rules)
        delta_rate[b, 0] = 0.0
        delta_rate[b, 1] = 0.0
        previous_reward[b] = 0.0
        capture_time[b] = 0.0 if captured[b] else math.nan


@njit(cache=True)
def start_rows(poses, rows, rules, delta, delta_rate, distance, previous_reward, captured, capture_time):
    """:func:`start_batch` for the games `rows` (n,) only (a restart in place of some games)."""
    for i in range(rows.shape[0]):
        b = rows[i]
        delta[b, 0], delta[b, 1], distance[b], captured[b] = start_rules(poses, b, rules)
        delta_rate[b, 0] = 0.0
        delta_rate[b, 1] = 0.0
        previous_reward[b] = 0.0
        capture_time[b] = 0.0 if captured[b] else math.nan


@njit(cache=True)
def period_batch(poses, fraction, active, plays, rules, delta, delta_rate, distance, previous_reward,
                 reward, captured_now, capture_time):
    """:func:`period_rules` for every active game, in place: delta, delta_rate, distance,
    previous_reward (this period's eq. (8) value), and capture_time where captured; fills reward
    (B, 2) [pursuer, evader] (0 for inactive games) and captured_now (B,). plays (B,) int: the
    periods each game played before this one (since its own start); an active game's count is
    incremented."""
    for b in range(poses.shape[0]):
        if not active[b]:
            reward[b, 0] = 0.0
            reward[b, 1] = 0.0
            captured_now[b] = False
            continue
        (delta[b, 0], delta[b, 1], delta_rate[b, 0], delta_rate[b, 1], distance[b], r, previous_reward[b],
         caught, time) = period_rules(poses, b, delta[b, 0], delta[b, 1], distance[b], previous_reward[b],
                                      fraction[b], plays[b], rules)
        plays[b] += 1
        reward[b, 0] = r
        reward[b, 1] = -r
        captured_now[b] = caught
        if caught:
            capture_time[b] = time
