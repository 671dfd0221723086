"""The batched team game: B independent games of n pursuers against m evaders, one mode.

The team form of :class:`~pe_mujoco.core.game.BatchedGame`: the simulator (kinematic or
physics) moves the cars and tests each pursuer-evader pair for capture; the rules of a period
are :mod:`pe_mujoco.core.team_rules`. At n = m = 1 it plays the 1v1 game (the tests compare the
two period by period); the 1v1 learners keep their own compiled paths on BatchedGame.

Shapes (batch axis first; robots [pursuers..., evaders...], R = n + m):
    poses          (B, R, 3)   x / y / theta of each robot's reference point
    delta          (B, R)      eq. (16) toward the robot's assigned opponent, (-pi, pi]
    delta_rate     (B, R)      the change of that pair's delta over the period / T
    distance       (B, R)      eq. (5) to the assigned opponent
    target         (B, R)      the assigned opponent: an evader index for a pursuer, a pursuer index for an evader
    alive          (B, m)      the evaders not yet captured
    reward         (B, R)      eq. (8) on each robot's pair (0 for a captured evader)
    capture_time   (B, m)      s, NaN while free; captured_by (B, m) the pursuer, -1 while free
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config import MODES, ConfigError, GameConfig, PhysicsConfig
from .game import game_rows
from .team_rules import ASSIGNMENTS, BALANCED, MAX_BALANCED_SPLITS, first_captures, period_team, robot_steer_limits, start_team, team_rules


@dataclass
class TeamObservation:
    poses: np.ndarray          # (B, R, 3)
    delta: np.ndarray          # (B, R)
    delta_rate: np.ndarray     # (B, R)
    distance: np.ndarray       # (B, R)
    target: np.ndarray         # (B, R) int
    alive: np.ndarray          # (B, m) bool
    pursuers: int              # n

    def pair_view(self, robot: int):
        """The 1v1 :class:`~pe_mujoco.core.game.Observation` of `robot` and its assigned opponent,
        [pursuer, evader]: a 1v1 policy of the robot's role steers it from this (its own column is
        its delta and delta_rate toward the opponent; the other column the opponent's delta toward
        it, with rate 0: the 1v1 policies read only their own rate)."""
        from .game import Observation
        from .geometry import line_of_sight
        n = self.pursuers
        rows = np.arange(self.poses.shape[0])
        other = self.target[:, robot] + (n if robot < n else 0)
        pair = np.empty((self.poses.shape[0], 2, 3))
        own, opponent = (0, 1) if robot < n else (1, 0)
        pair[:, own] = self.poses[:, robot]
        pair[:, opponent] = self.poses[rows, other]
        delta, _ = line_of_sight(pair)
        delta[:, own] = self.delta[:, robot]
        rate = np.zeros((self.poses.shape[0], 2))
        rate[:, own] = self.delta_rate[:, robot]
        return Observation(pair, delta, rate, self.distance[:, robot].copy())


@dataclass
class TeamStepResult:
    observation: TeamObservation
    reward: np.ndarray         # (B, R)
    captured: np.ndarray       # (B, m) bool, captured during this step
    done: np.ndarray           # (B,) bool, game over
    failed: np.ndarray         # (B,) bool, failed during this step


def make_team_simulator(mode: str, config: GameConfig, batch_size: int, physics: PhysicsConfig | dict | None = None):
    """The team simulator of `mode` for B games."""
    if mode == "kinematic":
        from .team_kinematic import TeamKinematicSimulator
        return TeamKinematicSimulator(config, batch_size)
    if mode == "physics":
        from .team_physics import TeamPhysicsSimulator
        return TeamPhysicsSimulator(config, batch_size, physics)
    raise ConfigError(f"mode must be one of {list(MODES)}, got {mode!r}")


RESAMPLE_TRIES = 100          # redraws of a crowded evader start


class TeamGame:
    """B independent team games of one mode. Steering beyond a robot's limit is clipped."""

    def __init__(self, config: GameConfig, batch_size: int, mode: str = "kinematic",
                 physics: PhysicsConfig | dict | None = None, *, simulator=None):
        if not isinstance(batch_size, int) or isinstance(batch_size, bool) or batch_size < 1:
            raise ConfigError(f"batch_size must be an integer >= 1, got {batch_size!r}")
        n, m = config.pursuers, config.evaders
        if config.assignment == ASSIGNMENTS[BALANCED] and m ** n > MAX_BALANCED_SPLITS:
            raise ConfigError(f"game.assignment = 'balanced' enumerates {m}^{n} splits, more than "
                              f"{MAX_BALANCED_SPLITS:,}: use 'nearest' or 'fixed' for this team size")
        self.config, self.batch_size, self.mode = config, batch_size, mode
        self.pursuers, self.evaders, self.robots = n, m, n + m
        self.simulator = simulator if simulator is not None else make_team_simulator(mode, config, batch_size, physics)
        self.rules = team_rules(config)
        self.steer_limits = robot_steer_limits(config)
        self.speeds = np.array(self.simulator.speeds, dtype=float)
        b, r = batch_size, n + m
        self.delta, self.delta_rate, self.distance = np.zeros((b, r)), np.zeros((b, r)), np.zeros((b, r))
        self.target = np.zeros((b, r), dtype=np.int64)
        self.alive = np.ones((b, m), dtype=bool)
        self.pair_delta, self.pair_rate = np.zeros((b, n, m, 2)), np.zeros((b, n, m, 2))
        self.pair_distance = np.zeros((b, n, m))
        self.previous_reward = np.zeros((b, r))
        self.capture_time = np.full((b, m), np.nan)
        self.captured_by = np.full((b, m), -1, dtype=np.int64)
        self.game_plays = np.zeros(b, dtype=np.int64)
        self.max_plays = 0
        self.done = np.ones(b, dtype=bool)
        self.failed = np.zeros(b, dtype=bool)
        self.failure_reason = np.full(b, "", dtype=object)
        self._steering = np.zeros((b, r))
        self._ignored = np.zeros((b, r), dtype=bool)
        self._reward = np.zeros((b, r))
        self._fraction_now = np.full((b, m), -1.0)
        self._capturer_now = np.full((b, m), -1, dtype=np.int64)

    # -- starts ---------------------------------------------------------------------------
    def start_poses(self, starts=None, count: int | None = None) -> np.ndarray:
        """Poses (count, R, 3) from `starts`: None (the configuration's evaluation start,
        :meth:`GameConfig.start_poses`), one start (R, 3) for every game, or (count, R, 3)."""
        count = self.batch_size if count is None else count
        if starts is None:
            starts = self.config.start_poses()
        poses = np.asarray(starts, dtype=float)
        if poses.shape == (self.robots, 3):
            poses = np.broadcast_to(poses, (count, self.robots, 3))
        if poses.shape != (count, self.robots, 3):
            raise ValueError(f"starts must be poses of shape ({self.robots}, 3) or ({count}, {self.robots}, 3) "
                             f"[pursuers..., evaders...], got shape {poses.shape}")
        if not np.isfinite(poses).all():
            raise ValueError("starts must be finite (no NaN or inf)")
        return np.array(poses)

    def random_starts(self, rng: np.random.Generator, count: int | None = None) -> np.ndarray:
        """Training starts (count, R, 3): the pursuers in their formation around game.pursuer_start,
        each evader at bearing ~ U[-pi, pi) and distance ~ U[lo, hi] (game.train_start_distance)
        from the formation's centre, heading game.evader_heading (the 1v1 rule, per evader); an
        evader nearer than lo to a pursuer or to another evader is drawn again (at most
        RESAMPLE_TRIES times), so that no game starts with cars on top of each other."""
        count = self.batch_size if count is None else count
        config, n, m = self.config, self.pursuers, self.evaders
        poses = np.empty((count, self.robots, 3))
        poses[:] = np.array(config.start_poses())
        low, high = config.train_start_distance
        bearing = rng.uniform(-np.pi, np.pi, (count, m))
        radius = rng.uniform(low, high, (count, m))
        centre = poses[:, :n, :2].mean(axis=1)
        poses[:, n:, 0] = centre[:, None, 0] + radius * np.cos(bearing)
        poses[:, n:, 1] = centre[:, None, 1] + radius * np.sin(bearing)
        poses[:, n:, 2] = config.evader_heading
        if config.is_team:       # (1v1: the one evader is at least `low` from the one pursuer by construction)
            for _ in range(RESAMPLE_TRIES):
                crowded = self._crowded(poses, low)
                if not crowded.any():
                    break
                games, evaders = np.nonzero(crowded)
                bearing = rng.uniform(-np.pi, np.pi, games.size)
                radius = rng.uniform(low, high, games.size)
                poses[games, n + evaders, 0] = centre[games, 0] + radius * np.cos(bearing)
                poses[games, n + evaders, 1] = centre[games, 1] + radius * np.sin(bearing)
        return poses

    def _crowded(self, poses: np.ndarray, low: float) -> np.ndarray:
        """(count, m) the evaders nearer than `low` to a pursuer or to an evader before them."""
        n = self.pursuers
        evaders = poses[:, n:, None, :2]
        to_pursuers = np.linalg.norm(evaders - poses[:, None, :n, :2], axis=-1).min(axis=2)
        between = np.linalg.norm(evaders - poses[:, None, n:, :2], axis=-1)        # (count, m, m)
        earlier = np.tril(np.ones((self.evaders, self.evaders), dtype=bool), k=-1)
        to_evaders = np.where(earlier, between, np.inf).min(axis=2)
        return (to_pursuers < low) | (to_evaders < low)

    # -- the game -------------------------------------------------------------------------
    def reset(self, starts=None, max_plays: int = 6000) -> TeamObservation:
        if not isinstance(max_plays, (int, np.integer)) or isinstance(max_plays, bool) or max_plays < 1:
            raise ConfigError(f"max_plays must be an integer >= 1, got {max_plays!r}")
        poses = self.start_poses(starts)
        self.simulator.set_poses(poses)
        self.max_plays = int(max_plays)
        self.game_plays[:] = 0
        self._reward[:] = 0.0
        self._start(np.arange(self.batch_size))
        return self.observation()

    def reset_games(self, rows, starts=None) -> None:
        """Start the games `rows` (n,) anew from `starts` ((R, 3) or (len(rows), R, 3)), in place."""
        if self.max_plays == 0:
            raise RuntimeError("call reset() before reset_games()")
        rows = game_rows(rows, self.batch_size)
        if rows.size == 0:
            return
        self.simulator.set_poses_at(rows, self.start_poses(starts, count=rows.size))
        self.game_plays[rows] = 0
        self._reward[rows] = 0.0
        self._start(rows)

    def _start(self, rows: np.ndarray) -> None:
        start_team(self.simulator.poses, rows.astype(np.int64), self.pursuers, self.evaders, self.rules, self.alive,
                   self.pair_delta, self.pair_rate, self.pair_distance, self.target, self.previous_reward,
                   self.capture_time, self.captured_by, self.delta, self.delta_rate, self.distance)
        self.failed[rows] = False
        self.failure_reason[rows] = ""
        self.done[rows] = self._over()[rows]

    def _over(self) -> np.ndarray:
        """(B,) the games whose end rule is met (every evader captured, or one under end = first)."""
        caught = ~self.alive
        return caught.any(axis=1) if self.config.end == "first" else caught.all(axis=1)

    def observation(self) -> TeamObservation:
        return TeamObservation(self.simulator.poses.copy(), self.delta.copy(), self.delta_rate.copy(),
                               self.distance.copy(), self.target.copy(), self.alive.copy(), self.pursuers)

    def step(self, steering) -> TeamStepResult:
        """Hold each robot's steering (B, R) [pursuers..., evaders...] for one period. Finished
        games stay frozen; a captured evader's steering is ignored."""
        if self.max_plays == 0:
            raise RuntimeError("call reset() before step()")
        self._check_steering(steering)
        captured_now, failed_now = self.advance_checked(self._steering)
        return TeamStepResult(self.observation(), self._reward.copy(), captured_now, self.done.copy(), failed_now)

    def _check_steering(self, steering) -> None:
        """self._steering (B, R) from a policy's or a user's steering: its shape and finite values
        checked (a finished game's and a captured evader's are ignored, as 0), clipped to each
        robot's limit; or a ValueError naming what is wrong."""
        b, r = self.batch_size, self.robots
        try:
            array = np.asarray(steering, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"steering must be a numeric array of shape ({b}, {r}), got {type(steering).__name__}") from None
        if array.shape != (b, r):
            raise ValueError(f"steering must have shape ({b}, {r}) [pursuers..., evaders...], got {array.shape}")
        ignore = self._ignored
        ignore[:, self.pursuers:] = ~self.alive
        ignore |= self.done[:, None]
        out = self._steering
        np.copyto(out, array)
        out[ignore] = 0.0
        if not np.isfinite(out).all():
            bad = np.flatnonzero(~np.isfinite(out).all(axis=0))
            raise ValueError(f"steering must be finite (no NaN or inf): robot column(s) {bad.tolist()}")
        np.clip(out, -self.steer_limits, self.steer_limits, out=out)
        ignore[:, :self.pursuers] = False

    def play_step(self, steering) -> None:
        """:meth:`step` without building its result: the game's own arrays hold the period's
        outcome (for loops that read them, as :func:`~pe_mujoco.control.teams.play_team_games`)."""
        if self.max_plays == 0:
            raise RuntimeError("call reset() before step()")
        self._check_steering(steering)
        self.advance_checked(self._steering)

    def live_observation(self) -> TeamObservation:
        """The observation as live views of the game's arrays (no copies: read it before the next step)."""
        return TeamObservation(self.simulator.poses, self.delta, self.delta_rate, self.distance, self.target, self.alive,
                               self.pursuers)

    def advance_checked(self, steering: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`step` without its checks: steering (B, R) finite and within the limits. Returns
        the evaders captured in the period (B, m) and the games that failed in it (B,)."""
        active = ~self.done
        poses, pair_fraction = self.simulator.advance(steering, active, self.alive)
        failed_now = active & ~self.failed & (np.asarray(self.simulator.failed, dtype=bool)
                                              | ~np.isfinite(poses).all(axis=(1, 2)))
        pair_fraction[failed_now] = -1.0                 # a failure is an outcome of its own: no capture
        fraction, capturer = self._fraction_now, self._capturer_now
        if first_captures(pair_fraction, active, self.alive, self.config.end == "first", fraction, capturer):
            self.simulator.stop_evaders(fraction)
        captured_now = capturer >= 0
        period_team(poses, active, self.game_plays, self.pursuers, self.evaders, self.rules, self.speeds, fraction,
                    capturer, self.alive, self.pair_delta, self.pair_rate, self.pair_distance, self.target,
                    self.previous_reward, self.capture_time, self.captured_by, self._reward, self.delta,
                    self.delta_rate, self.distance)
        if failed_now.any():
            self.failed |= failed_now
            self.failure_reason[failed_now] = f"the {self.mode} world diverged (MuJoCo warning or non-finite state)"
            self._reward[failed_now] = 0.0
        self.done |= active & (self._over() | self.failed | (self.game_plays >= self.max_plays))
        return captured_now, failed_now

    # -- results ------------------------------------------------------------------------------
    @property
    def captured_count(self) -> np.ndarray:
        """(B,) evaders captured."""
        return (~self.alive).sum(axis=1) * ~self.failed

    @property
    def team_time(self) -> np.ndarray:
        """(B,) the team's capture time: the last capture under game.end = "all" (NaN unless every
        evader was caught), the first under "first" (NaN if none was); NaN for a failed game."""
        times = np.where(self.failed[:, None], np.nan, self.capture_time)
        if self.config.end == "first":
            caught = np.isfinite(times).any(axis=1)
            return np.where(caught, np.nanmin(np.where(np.isfinite(times), times, np.inf), axis=1), np.nan)
        caught = np.isfinite(times).all(axis=1)
        return np.where(caught, np.where(np.isfinite(times), times, -np.inf).max(axis=1), np.nan)

    @property
    def last_reward(self) -> np.ndarray:
        return self._reward

    def close(self) -> None:
        self.simulator.close()
