"""The rules of one control period for teams: n pursuers against m evaders, written once.

Robots are ordered [pursuers..., evaders...] on the robot axis R = n + m. The rules work on
every pursuer-evader pair (i, j) and then give each robot the pair of its *assigned* opponent:

    pair observation  pair_delta[b, i, j] = (delta of pursuer i toward evader j, delta of evader j),
                      eq. (16) for that pair (:func:`~pe_mujoco.core.geometry.line_of_sight_errors`);
                      pair_rate: the wrapped change of each over the period / T (0 at a start),
                      always toward the same opponent, so a robot's rate never jumps when its
                      assignment switches; pair_distance D_ij (eq. 5), the capture radius at the
                      capture instant for the capturing pair
    assignment        target (B, R): the evader index each pursuer observes and is rewarded
                      against, the pursuer index each evader does; set at the start of each period
                      from the distances then (game.assignment):
                        nearest   each pursuer its nearest uncaught evader, each evader its nearest
                                  pursuer; ties go to the lower index
                        fixed     pursuer i evader i mod m (while it is uncaught, else its nearest
                                  uncaught one)
                        balanced  the pursuers split over the uncaught evaders, floor(n/k) or
                                  ceil(n/k) on each of the k, with the least summed distance (the
                                  first such split in index order)
                      an evader always takes its nearest pursuer
    reward            pursuer i: eq. (8) on its pair (i, target), Delta D_max = (V_i + V_j) T; evader
                      j: minus eq. (8) on (target, j); clipped to [-1, 1]. game.reward = "difference"
                      takes each robot's difference of successive values, as in 1v1. A captured
                      evader's reward is 0 from the period after its capture.
    capture           evader j is captured when any pursuer comes within the capture radius of it,
                      at any instant of the period (the simulator's exact pair test): the first
                      pursuer to do so caught it (the lower index on a tie), at (plays + f) T. It
                      stops where it was caught and leaves the game. game.end = "first": only
                      the period's earliest capture counts, and the game ends there.
    start             rates 0; an evader that starts within the capture radius of a pursuer is
                      captured at time 0.

At n = m = 1 every rule is :mod:`pe_mujoco.core.period`'s, operation for operation.

``rules`` is the float array (5,) ``[T, capture_radius, reward kind, end first, assignment kind]``
of :func:`team_rules`; ``speeds`` (R,) each robot's V.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from .config import GameConfig
from .geometry import line_of_sight_errors, wrap_angle
from .period import DIFFERENCE_REWARD, REWARDS

CONTROL_PERIOD, CAPTURE_RADIUS, REWARD_KIND, END_FIRST, ASSIGNMENT = 0, 1, 2, 3, 4     # the layout of `rules`
ASSIGNMENTS = GameConfig.ASSIGNMENTS
NEAREST, FIXED, BALANCED = (ASSIGNMENTS.index(name) for name in ("nearest", "fixed", "balanced"))
MAX_BALANCED_SPLITS = 70_000      # k^n splits a `balanced` assignment enumerates at most


def team_rules(config: GameConfig) -> np.ndarray:
    """``[T, capture_radius, reward kind, end first, assignment kind]`` of a configuration."""
    return np.array([config.control_period, config.capture_radius, float(REWARDS.index(config.reward)),
                     float(config.end == "first"), float(ASSIGNMENTS.index(config.assignment))])


def robot_speeds(config: GameConfig) -> np.ndarray:
    """(R,) V of each robot, [pursuers..., evaders...] (its role's, or its own: game.pursuer_speeds, ...)."""
    return np.array(config.robot_values("speed"), dtype=float)


def robot_wheelbases(config: GameConfig) -> np.ndarray:
    """(R,) R of eq. (1) of each robot."""
    return np.array(config.robot_values("wheelbase"), dtype=float)


def robot_steer_limits(config: GameConfig) -> np.ndarray:
    """(R,) each robot's steering limit."""
    return np.array(config.robot_values("steer_limit"), dtype=float)


@njit(cache=True)
def _pair_geometry(poses, b, n, m, alive, pair_delta, pair_distance):
    """pair_delta (B, n, m, 2) and pair_distance (B, n, m) of game b for the evaders alive."""
    for i in range(n):
        for j in range(m):
            if alive[b, j]:
                e = n + j
                dp, de, d = line_of_sight_errors(poses[b, i, 0], poses[b, i, 1], poses[b, i, 2],
                                                 poses[b, e, 0], poses[b, e, 1], poses[b, e, 2])
                pair_delta[b, i, j, 0], pair_delta[b, i, j, 1], pair_distance[b, i, j] = dp, de, d


@njit(cache=True)
def _nearest_evader(b, i, m, alive, pair_distance):
    best = -1
    for j in range(m):
        if alive[b, j] and (best < 0 or pair_distance[b, i, j] < pair_distance[b, i, best]):
            best = j
    return best


@njit(cache=True)
def _balanced(b, n, m, alive, pair_distance, target):
    """Pursuers' targets: the split of the n pursuers over the k uncaught evaders with
    floor(n/k) or ceil(n/k) each and the least summed distance (the first in index order)."""
    live = np.empty(m, dtype=np.int64)
    k = 0
    for j in range(m):
        if alive[b, j]:
            live[k] = j
            k += 1
    if k == 0:
        return
    low, high = n // k, (n + k - 1) // k
    digits = np.zeros(n, dtype=np.int64)
    counts = np.zeros(k, dtype=np.int64)
    best = math.inf
    total = k ** n
    for code in range(total):
        rest = code
        for i in range(n):                     # pursuer i takes live[digits[i]]; pursuer 0 the most significant
            digits[n - 1 - i] = rest % k
            rest //= k
        counts[:] = 0
        for i in range(n):
            counts[digits[i]] += 1
        ok = True
        for c in range(k):
            if counts[c] < low or counts[c] > high:
                ok = False
        if not ok:
            continue
        cost = 0.0
        for i in range(n):
            cost += pair_distance[b, i, live[digits[i]]]
        if cost < best:
            best = cost
            for i in range(n):
                target[b, i] = live[digits[i]]


@njit(cache=True)
def assign(b, n, m, alive, pair_distance, kind, target):
    """target[b] (R,) from game b's pair distances now (see the module's docstring)."""
    if kind == BALANCED:
        _balanced(b, n, m, alive, pair_distance, target)
    for i in range(n):
        if kind == FIXED and alive[b, i % m]:
            target[b, i] = i % m
        elif kind != BALANCED:
            j = _nearest_evader(b, i, m, alive, pair_distance)
            if j >= 0:                               # none left: the game is over, the target stays
                target[b, i] = j
    for j in range(m):                           # every evader: its nearest pursuer, whatever the rule
        best = 0
        for i in range(1, n):
            if pair_distance[b, i, j] < pair_distance[b, best, j]:
                best = i
        target[b, n + j] = best


@njit(cache=True)
def gather(b, n, m, alive, target, pair_delta, pair_rate, pair_distance, delta, delta_rate, distance):
    """Each robot's delta, delta_rate and distance (B, R) toward its target in game b; 0 for a
    captured evader (it is no longer observed)."""
    for i in range(n):
        j = target[b, i]
        delta[b, i], delta_rate[b, i], distance[b, i] = pair_delta[b, i, j, 0], pair_rate[b, i, j, 0], pair_distance[b, i, j]
    for j in range(m):
        e = n + j
        if alive[b, j]:
            i = target[b, e]
            delta[b, e], delta_rate[b, e], distance[b, e] = pair_delta[b, i, j, 1], pair_rate[b, i, j, 1], pair_distance[b, i, j]
        else:
            delta[b, e], delta_rate[b, e], distance[b, e] = 0.0, 0.0, 0.0


@njit(cache=True)
def start_team(poses, rows, n, m, rules, alive, pair_delta, pair_rate, pair_distance, target, previous_reward,
               capture_time, captured_by, delta, delta_rate, distance):
    """The start of the games `rows`: every pair's observation (rates 0), the start-of-game
    captures (time 0, the lowest-index pursuer within the radius; all of them, whatever
    game.end: they are simultaneous), the assignment and each robot's observation."""
    radius = rules[CAPTURE_RADIUS]
    for row in range(rows.shape[0]):
        b = np.int64(rows[row])
        for j in range(m):
            alive[b, j] = True
            capture_time[b, j] = math.nan
            captured_by[b, j] = -1
        _pair_geometry(poses, b, n, m, alive, pair_delta, pair_distance)
        for i in range(n):
            for j in range(m):
                pair_rate[b, i, j, 0] = 0.0
                pair_rate[b, i, j, 1] = 0.0
        for r in range(n + m):
            previous_reward[b, r] = 0.0
        for j in range(m):
            for i in range(n):
                if alive[b, j] and pair_distance[b, i, j] <= radius:
                    alive[b, j] = False
                    capture_time[b, j] = 0.0
                    captured_by[b, j] = i
        assign(b, n, m, alive, pair_distance, int(rules[ASSIGNMENT]), target)
        gather(b, n, m, alive, target, pair_delta, pair_rate, pair_distance, delta, delta_rate, distance)


@njit(cache=True)
def first_captures_game(b, pair_fraction, alive, end_first, fraction_now, capturer_now):
    """:func:`first_captures` for the active game b; returns True when it captured an evader."""
    n, m = pair_fraction.shape[1], pair_fraction.shape[2]
    earliest = math.inf
    for j in range(m):
        fraction_now[b, j] = -1.0
        capturer_now[b, j] = -1
        if not alive[b, j]:
            continue
        for i in range(n):
            f = pair_fraction[b, i, j]
            if f >= 0.0 and (capturer_now[b, j] < 0 or f < fraction_now[b, j]):
                fraction_now[b, j], capturer_now[b, j] = f, i
        if capturer_now[b, j] >= 0 and fraction_now[b, j] < earliest:
            earliest = fraction_now[b, j]
    if end_first and earliest < math.inf:
        for j in range(m):
            if capturer_now[b, j] >= 0 and fraction_now[b, j] > earliest:
                fraction_now[b, j], capturer_now[b, j] = -1.0, -1
    return earliest < math.inf


@njit(cache=True)
def first_captures(pair_fraction, active, alive, end_first, fraction_now, capturer_now):
    """Which evaders the period captured, from each pair's capture fraction (B, n, m) (-1: none):
    fraction_now (B, m) the earliest over the pursuers (-1: not captured), capturer_now (B, m)
    that pursuer (the lower index on a tie; -1). With end_first only the game's earliest capture(s)
    count. Returns True when any evader was captured."""
    any_capture = False
    for game in range(pair_fraction.shape[0]):
        b = np.int64(game)
        if active[b]:
            if first_captures_game(b, pair_fraction, alive, end_first, fraction_now, capturer_now):
                any_capture = True
        else:
            for j in range(pair_fraction.shape[2]):
                fraction_now[b, j], capturer_now[b, j] = -1.0, -1
    return any_capture


@njit(cache=True)
def period_team_game(b, poses, plays, n, m, rules, speeds, fraction_now, capturer_now, alive, pair_delta, pair_rate,
                     pair_distance, target, previous_reward, capture_time, captured_by, reward, delta, delta_rate,
                     distance):
    """:func:`period_team` for the active game b."""
    control_period, radius = rules[CONTROL_PERIOD], rules[CAPTURE_RADIUS]
    difference = rules[REWARD_KIND] == DIFFERENCE_REWARD
    for r in range(n, n + m):
        reward[b, r] = 0.0                          # a captured evader's (the live ones' are set below)
    for j in range(m):
        if not alive[b, j]:
            continue
        e = n + j
        for i in range(n):
            dp, de, d = line_of_sight_errors(poses[b, i, 0], poses[b, i, 1], poses[b, i, 2],
                                             poses[b, e, 0], poses[b, e, 1], poses[b, e, 2])
            if capturer_now[b, j] == i:
                d = radius                          # D at the capture instant
            # eq. (8) on the pair, Delta D_max = (V_i + V_j) T (eq. 7); clipped as in 1v1
            eq8 = min(max((pair_distance[b, i, j] - d) / ((speeds[i] + speeds[e]) * control_period), -1.0), 1.0)
            pair_rate[b, i, j, 0] = wrap_angle(dp - pair_delta[b, i, j, 0]) / control_period
            pair_rate[b, i, j, 1] = wrap_angle(de - pair_delta[b, i, j, 1]) / control_period
            pair_delta[b, i, j, 0], pair_delta[b, i, j, 1], pair_distance[b, i, j] = dp, de, d
            if target[b, i] == j:
                reward[b, i] = eq8 - previous_reward[b, i] if difference else eq8
                previous_reward[b, i] = eq8
            if target[b, e] == i:
                reward[b, e] = -(eq8 - previous_reward[b, e]) if difference else -eq8
                previous_reward[b, e] = eq8
    for j in range(m):
        if capturer_now[b, j] >= 0:
            alive[b, j] = False
            capture_time[b, j] = (plays[b] + fraction_now[b, j]) * control_period
            captured_by[b, j] = capturer_now[b, j]
    plays[b] += 1
    assign(b, n, m, alive, pair_distance, int(rules[ASSIGNMENT]), target)
    gather(b, n, m, alive, target, pair_delta, pair_rate, pair_distance, delta, delta_rate, distance)


@njit(cache=True)
def period_team(poses, active, plays, n, m, rules, speeds, fraction_now, capturer_now, alive, pair_delta, pair_rate,
                pair_distance, target, previous_reward, capture_time, captured_by, reward, delta, delta_rate, distance):
    """One period of every active game after the simulator moved its cars to poses (B, R, 3) (a
    captured evader to where it was caught): the pairs' observations and rates, each robot's
    reward (B, R) by its assignment of the period's start, the captures (alive, capture_time,
    captured_by), then the next period's assignment and observation. plays (B,): the periods each
    game played before this one; an active game's count is incremented."""
    for game in range(poses.shape[0]):
        b = np.int64(game)
        if not active[b]:
            for r in range(n + m):
                reward[b, r] = 0.0
            continue
        period_team_game(b, poses, plays, n, m, rules, speeds, fraction_now, capturer_now, alive, pair_delta, pair_rate,
                         pair_distance, target, previous_reward, capture_time, captured_by, reward, delta, delta_rate,
                         distance)
