"""The ideal model for teams: every robot's eq. (1) integrated exactly over each control period.

Each robot moves on its exact arc (:func:`~pe_mujoco.core.kinematic.arc_pose`); each
pursuer-evader pair is tested for capture at any instant of the period by the 1v1 game's own
test (:func:`~pe_mujoco.core.kinematic.pair_capture_fraction`). Robots are ideal points: they
pass through each other (physics mode's cars collide). A captured evader stands still.

``poses (B, R, 3)``: (game, robot [pursuers..., evaders...], x/y/theta).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from .config import GameConfig
from .kinematic import FAR, arc_pose, pair_capture_fraction
from .team_rules import robot_speeds, robot_wheelbases


@njit(cache=True)
def advance_team_game(b, poses, steering, alive, speeds, wheelbases, n, dt, radius, start, turn_rates, moving,
                      pair_fraction):
    """:func:`advance_team` for the active game b."""
    robots = poses.shape[1]
    m = robots - n
    for r in range(robots):
        speed = speeds[r] if (r < n or alive[b, r - n]) else 0.0
        omega = speed * math.tan(steering[b, r]) / wheelbases[r]     # eq. (1): theta' = V tan(u) / R
        start[b, r, 0], start[b, r, 1], start[b, r, 2] = poses[b, r, 0], poses[b, r, 1], poses[b, r, 2]
        turn_rates[b, r], moving[b, r] = omega, speed
        poses[b, r, 0], poses[b, r, 1], poses[b, r, 2] = arc_pose(poses[b, r, 0], poses[b, r, 1], poses[b, r, 2],
                                                                  speed, omega, dt)
    for i in range(n):
        for j in range(m):
            e = n + j
            if not alive[b, j]:
                pair_fraction[b, i, j] = -1.0
                continue
            pair_fraction[b, i, j] = pair_capture_fraction(
                start[b, i, 0], start[b, i, 1], start[b, i, 2], moving[b, i], turn_rates[b, i],
                poses[b, i, 0], poses[b, i, 1],
                start[b, e, 0], start[b, e, 1], start[b, e, 2], moving[b, e], turn_rates[b, e],
                poses[b, e, 0], poses[b, e, 1], dt, radius)


@njit(cache=True)
def stop_evader(b, e, fraction, dt, poses, start, turn_rates, moving):
    """Put robot e (a captured evader) of game b where it was caught: on its arc at fraction * dt."""
    poses[b, e, 0], poses[b, e, 1], poses[b, e, 2] = arc_pose(start[b, e, 0], start[b, e, 1], start[b, e, 2],
                                                              moving[b, e], turn_rates[b, e], fraction * dt)


@njit(cache=True)
def advance_team(poses, steering, active, alive, speeds, wheelbases, n, dt, radius, start, turn_rates, moving,
                 pair_fraction):
    """Advance every active game of poses (B, R, 3) by one period at steering (B, R), in place.
    alive (B, m): the evaders still in the game (a captured one stands still). Fills start (B, R, 3)
    (the poses before), turn_rates and moving (B, R) (each robot's omega and V over the period) and
    pair_fraction (B, n, m): when within the period pursuer i first came within `radius` of
    evader j, -1.0 if it did not (or the evader was already captured)."""
    for game in range(poses.shape[0]):
        b = np.int64(game)
        if active[b]:
            advance_team_game(b, poses, steering, alive, speeds, wheelbases, n, dt, radius, start, turn_rates, moving,
                              pair_fraction)
        else:
            for i in range(n):
                for j in range(poses.shape[1] - n):
                    pair_fraction[b, i, j] = -1.0


@njit(cache=True)
def mark_far_team(poses, failed):
    """failed (B,) = some robot's position (B, R, 3) is beyond FAR or not finite."""
    for b in range(poses.shape[0]):
        ok = True
        for r in range(poses.shape[1]):
            if not (abs(poses[b, r, 0]) <= FAR and abs(poses[b, r, 1]) <= FAR):
                ok = False
        failed[b] = not ok


class TeamKinematicSimulator:
    """B independent team games of eq. (1), advanced one control period at a time."""

    mode = "kinematic"

    def __init__(self, config: GameConfig, batch_size: int):
        self.config = config
        self.batch_size = batch_size
        self.pursuers, self.evaders = config.pursuers, config.evaders
        robots = config.robots
        self.speeds, self.wheelbases = robot_speeds(config), robot_wheelbases(config)
        self.poses = np.zeros((batch_size, robots, 3))
        self.failed = np.zeros(batch_size, dtype=bool)
        self._start = np.zeros((batch_size, robots, 3))
        self._turn_rates = np.zeros((batch_size, robots))
        self._moving = np.zeros((batch_size, robots))
        self._pair_fraction = np.full((batch_size, self.pursuers, self.evaders), -1.0)

    def set_poses(self, poses: np.ndarray) -> None:
        self.poses[:] = poses
        mark_far_team(self.poses, self.failed)

    def set_poses_at(self, rows: np.ndarray, poses: np.ndarray) -> None:
        self.poses[rows] = poses
        failed = np.zeros(len(rows), dtype=bool)
        mark_far_team(np.ascontiguousarray(self.poses[rows]), failed)      # a start beyond FAR fails, as set_poses
        self.failed[rows] = failed

    def advance(self, steering: np.ndarray, active: np.ndarray, alive: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """steering (B, R) held for one period; returns poses (B, R, 3) and the pairs' capture
        fractions (B, n, m), -1 = none."""
        advance_team(self.poses, steering, active, alive, self.speeds, self.wheelbases, self.pursuers,
                     self.config.control_period, self.config.capture_radius, self._start, self._turn_rates,
                     self._moving, self._pair_fraction)
        mark_far_team(self.poses, self.failed)
        return self.poses, self._pair_fraction

    def stop_evaders(self, fraction: np.ndarray) -> None:
        """Put each evader captured in the last period (fraction (B, m) >= 0) where it was caught:
        on its exact arc at that instant. It stands still from then on."""
        dt, n = self.config.control_period, self.pursuers
        for b, j in zip(*np.nonzero(fraction >= 0.0)):
            stop_evader(np.int64(b), np.int64(n + j), fraction[b, j], dt, self.poses, self._start, self._turn_rates,
                        self._moving)

    def close(self) -> None:
        pass
