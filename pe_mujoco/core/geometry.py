"""Geometry shared by both simulation modes: line of sight, delta (eq. 16), the reward of
eq. (5-8) and capture between samples. The rules of a whole period use these (``period.py``).

Scalar kernels are numba-compiled so that batched simulators and the fused Q(lambda) loop
call the very same code. Shapes: ``poses (B, 2, 3)`` is (game, robot [pursuer, evader], x/y/theta).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

TWO_PI = 2.0 * math.pi


@njit(cache=True)
def wrap_angle(angle):
    """Wrap an angle to (-pi, pi]."""
    wrapped = angle - TWO_PI * math.floor((angle + math.pi) / TWO_PI)   # [-pi, pi)
    if wrapped <= -math.pi:
        wrapped += TWO_PI
    return wrapped


@njit(cache=True)
def line_of_sight_errors(xp, yp, thp, xe, ye, the):
    """delta_p, delta_e and distance D (eq. 5, 16): delta_i = atan2(y_e - y_p, x_e - x_p) - theta_i."""
    dx = xe - xp
    dy = ye - yp
    bearing = math.atan2(dy, dx)
    return wrap_angle(bearing - thp), wrap_angle(bearing - the), math.sqrt(dx * dx + dy * dy)


@njit(cache=True)
def segment_first_hit(rx0, ry0, rx1, ry1, radius):
    """Smallest s in [0, 1] with |r0 + s (r1 - r0)| <= radius, or -1.0 if the segment stays outside."""
    c = rx0 * rx0 + ry0 * ry0 - radius * radius
    if c <= 0.0:
        return 0.0
    dx = rx1 - rx0
    dy = ry1 - ry0
    a = dx * dx + dy * dy
    b = 2.0 * (rx0 * dx + ry0 * dy)
    if a <= 0.0 or b >= 0.0:
        return -1.0
    disc = b * b - 4.0 * a * c
    if disc < 0.0:
        return -1.0
    s = (-b - math.sqrt(disc)) / (2.0 * a)
    if s <= 1.0:
        return s
    return -1.0


@njit(cache=True)
def closing_reward(previous_distance, distance, max_closing_distance):
    """Pursuer's reward of eq. (8), unclipped: Delta D / Delta D_max with Delta D = D(t) - D(t+1)
    (eq. 6, 7); floats or float arrays. The evader's reward is its negative.

    The period's rules (:func:`pe_mujoco.core.period.period_rules`) clip it to [-1, 1].
    """
    return (previous_distance - distance) / max_closing_distance


def line_of_sight(poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """delta (B, 2) and distance (B,) for poses (B, 2, 3), vectorised numpy (for tests and tools)."""
    poses = np.asarray(poses, dtype=float)
    dx = poses[:, 1, 0] - poses[:, 0, 0]
    dy = poses[:, 1, 1] - poses[:, 0, 1]
    bearing = np.arctan2(dy, dx)
    delta = np.mod(bearing[:, None] - poses[:, :, 2] + np.pi, TWO_PI) - np.pi   # [-pi, pi)
    delta[delta <= -np.pi] += TWO_PI                                           # (-pi, pi]
    return delta, np.hypot(dx, dy)


@njit(cache=True)
def first_hit_along(relative, radius, active, fraction):
    """Capture fraction of a period from relative positions (B, K + 1, 2) sampled at K + 1 evenly
    spaced instants (segment by segment), -1.0 where the distance stays above `radius`."""
    segments = relative.shape[1] - 1
    for b in range(relative.shape[0]):
        fraction[b] = -1.0
        if not active[b]:
            continue
        for k in range(segments):
            s = segment_first_hit(relative[b, k, 0], relative[b, k, 1], relative[b, k + 1, 0], relative[b, k + 1, 1], radius)
            if s >= 0.0:
                fraction[b] = (k + s) / segments
                break


def fitted_circle(xy: np.ndarray) -> tuple[float, float, float]:
    """(centre x, centre y, radius) of the least-squares circle (Kasa fit) through points (N, 2).
    The fit's r^2 is the mean squared distance from the fitted centre, never negative but for
    rounding: a track that does not move (all points equal) gives 0, not a math domain error.
    The project's one circle fit (:func:`pe_mujoco.study.metrics.fitted_circle_radius` is its radius)."""
    xy = np.asarray(xy, dtype=float)
    a = np.c_[2 * xy[:, 0], 2 * xy[:, 1], np.ones(len(xy))]
    cx, cy, k = np.linalg.lstsq(a, (xy ** 2).sum(axis=1), rcond=None)[0]
    return float(cx), float(cy), float(math.sqrt(max(k + cx * cx + cy * cy, 0.0)))
