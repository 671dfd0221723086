"""The paper's ideal model: eq. (1) integrated exactly over each control period.

With the steering held constant for a period T, each robot moves on a circular arc of radius
R / tan(u) (a straight line when u = 0). Capture is detected at any instant of the period,
not only at the samples (see :func:`advance_game`).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from .config import GameConfig
from .geometry import segment_first_hit, wrap_angle

REFINE_SUBSTEPS = 16        # exact sub-arcs of a period whose chord comes near the capture circle


@njit(cache=True)
def arc_pose(x, y, heading, speed, turn_rate, duration):
    """Exact solution of eq. (1) after `duration` seconds at constant turn rate V tan(u) / R."""
    omega = turn_rate
    half_turn = 0.5 * omega * duration
    if abs(half_turn) < 1e-8:
        chord_over_path = 1.0 - half_turn * half_turn / 6.0
    else:
        chord_over_path = math.sin(half_turn) / half_turn
    chord = speed * duration * chord_over_path
    chord_heading = heading + half_turn
    return (x + chord * math.cos(chord_heading), y + chord * math.sin(chord_heading),
            wrap_angle(heading + 2.0 * half_turn))


@njit(cache=True)
def advance_game(poses, b, steer_p, steer_e, params):
    """Advance game b of poses (B, 2, 3) by one period in place; return the capture fraction.
    params (6,): [V_p, V_e, R_p, R_e, T, capture_radius].

    The fraction in [0, 1] is when, within the period, the distance first falls to the capture
    radius; -1.0 if it does not (see :func:`pair_capture_fraction`).
    """
    vp, ve, lp, le, dt, radius = params[0], params[1], params[2], params[3], params[4], params[5]
    xp0, yp0, tp0 = poses[b, 0, 0], poses[b, 0, 1], poses[b, 0, 2]
    xe0, ye0, te0 = poses[b, 1, 0], poses[b, 1, 1], poses[b, 1, 2]
    omega_p = vp * math.tan(steer_p) / lp                     # eq. (1): theta' = V tan(u) / R
    omega_e = ve * math.tan(steer_e) / le
    xp1, yp1, tp1 = arc_pose(xp0, yp0, tp0, vp, omega_p, dt)
    xe1, ye1, te1 = arc_pose(xe0, ye0, te0, ve, omega_e, dt)
    poses[b, 0, 0], poses[b, 0, 1], poses[b, 0, 2] = xp1, yp1, tp1
    poses[b, 1, 0], poses[b, 1, 1], poses[b, 1, 2] = xe1, ye1, te1
    return pair_capture_fraction(xp0, yp0, tp0, vp, omega_p, xp1, yp1, xe0, ye0, te0, ve, omega_e, xe1, ye1,
                                 dt, radius)


@njit(cache=True)
def pair_capture_fraction(xp0, yp0, tp0, vp, omega_p, xp1, yp1, xe0, ye0, te0, ve, omega_e, xe1, ye1, dt, radius):
    """When, within a period of duration dt, a pursuer's and an evader's exact arcs (each from its
    start pose at speed V and turn rate omega, to its end position) first come within `radius`:
    a fraction in [0, 1], or -1.0 if they do not. The relative position is checked on its chord
    first: each arc departs from its chord (interpolated in time) by at most V |omega| T^2 / 8, so
    only periods whose chord comes within that margin of the capture circle are refined on 16
    exact sub-arcs. One pair's test: the 1v1 game's, and each pursuer-evader pair's of a team game.
    """
    margin = 0.25 * dt * dt * (vp * abs(omega_p) + ve * abs(omega_e)) + 1e-12     # 2x the bound
    if segment_first_hit(xe0 - xp0, ye0 - yp0, xe1 - xp1, ye1 - yp1, radius + margin) < 0.0:
        return -1.0
    rx0, ry0 = xe0 - xp0, ye0 - yp0
    for k in range(1, REFINE_SUBSTEPS + 1):
        sub = dt * k / REFINE_SUBSTEPS
        xps, yps, _ = arc_pose(xp0, yp0, tp0, vp, omega_p, sub)
        xes, yes, _ = arc_pose(xe0, ye0, te0, ve, omega_e, sub)
        rx1, ry1 = xes - xps, yes - yps
        s = segment_first_hit(rx0, ry0, rx1, ry1, radius)
        if s >= 0.0:
            return (k - 1 + s) / REFINE_SUBSTEPS
        rx0, ry0 = rx1, ry1
    return -1.0


@njit(cache=True)
def advance_batch(poses, steering, active, params, capture_fraction):
    for b in range(poses.shape[0]):
        if active[b]:
            capture_fraction[b] = advance_game(poses, b, steering[b, 0], steering[b, 1], params)
        else:
            capture_fraction[b] = -1.0


FAR = 1e12    # m: beyond this a position's distance loses the capture radius (and near 1e154 its square overflows)


@njit(cache=True)
def mark_far(poses, failed):
    """failed (B,) = some car's position (B, 2, 3) is beyond FAR or not finite (NaN compares False)."""
    for b in range(poses.shape[0]):
        failed[b] = not (abs(poses[b, 0, 0]) <= FAR and abs(poses[b, 0, 1]) <= FAR
                         and abs(poses[b, 1, 0]) <= FAR and abs(poses[b, 1, 1]) <= FAR)


class KinematicSimulator:
    """B independent games of eq. (1), advanced one control period at a time.

    ``poses (B, 2, 3)``: (game, robot [pursuer, evader], x/y/theta).
    """

    mode = "kinematic"

    def __init__(self, config: GameConfig, batch_size: int):
        self.config = config
        self.batch_size = batch_size
        self.params = np.array([config.pursuer_speed, config.evader_speed, config.pursuer_wheelbase,
                                config.evader_wheelbase, config.control_period, config.capture_radius])
        self.poses = np.zeros((batch_size, 2, 3))
        self._fraction = np.empty(batch_size)
        self.failed = np.zeros(batch_size, dtype=bool)    # (B,) a position beyond FAR (or not finite): a failure

    def set_poses(self, poses: np.ndarray) -> None:
        self.poses[:] = poses
        self._check()

    def set_poses_at(self, rows: np.ndarray, poses: np.ndarray) -> None:
        """Start the games `rows` (n,) anew at poses (n, 2, 3); the others are not touched."""
        self.poses[rows] = poses

    def advance(self, steering: np.ndarray, active: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """steering (B, 2) held for one period; returns poses (B, 2, 3) and capture fraction (B,), -1 = none."""
        advance_batch(self.poses, steering, active, self.params, self._fraction)
        self._check()
        return self.poses, self._fraction

    def _check(self) -> None:
        """failed: the games whose positions left the range where the distance is a number (beyond FAR
        its square overflows or loses the capture radius), or are not finite: as physics mode, a failure."""
        mark_far(self.poses, self.failed)              # one compiled pass: on the hot path of every period

    # advance_game is a numba kernel: the compiled fast paths (pe_mujoco.control.fused, Q(lambda)'s fused
    # loop) may run this simulator's periods without returning to Python.
    fused_kernels = True

    def close(self) -> None:
        pass
