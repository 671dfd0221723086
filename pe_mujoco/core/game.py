"""The batched game: B independent pursuit-evasion games advanced one control period T at a time.

This is the one interface every learner, policy, experiment and the dm_control task talk to.
The simulator underneath (kinematic or physics) only moves the cars; observation, reward and
capture bookkeeping are the period's rules of :mod:`pe_mujoco.core.period`, identical in both
modes and in the compiled fast paths.

Shapes (batch axis first):
    poses       (B, 2, 3)  game, robot [pursuer, evader], x / y / theta
    delta       (B, 2)     eq. (16), wrapped to (-pi, pi]
    delta_rate  (B, 2)     wrapped difference of successive deltas / T
    distance    (B,)       eq. (5)
    reward      (B, 2)     eq. (8) (or its difference, game.reward): [pursuer, evader], zero-sum
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from .config import MODES, ConfigError, GameConfig, PhysicsConfig
from .period import game_rules, period_batch, start_batch, start_rows


@dataclass
class Observation:
    poses: np.ndarray
    delta: np.ndarray
    delta_rate: np.ndarray
    distance: np.ndarray


@dataclass
class StepResult:
    observation: Observation
    reward: np.ndarray        # (B, 2)
    captured: np.ndarray      # (B,) bool, captured during this step
    done: np.ndarray          # (B,) bool, game over (captured, failed, or out of plays)
    failed: np.ndarray | None = None   # (B,) bool, failed during this step (a diverged or invalid world)


def make_simulator(mode: str, config: GameConfig, batch_size: int, physics: PhysicsConfig | dict | None = None):
    """The simulator of `mode` for B games; the only place a mode name is looked at.
    `physics` (MuJoCo options) shapes physics mode; kinematic mode has none to take."""
    physics = PhysicsConfig.coerce(physics)
    if mode == "kinematic":
        from .kinematic import KinematicSimulator
        return KinematicSimulator(config, batch_size)
    if mode == "physics":
        from .physics import PhysicsSimulator, SingleWorldSimulator
        if batch_size == 1:          # one game (Q(lambda), a played game): one MjData stepped in place, no thread pool
            return SingleWorldSimulator(config, physics, consistent=False)     # its data is read by nobody else
        return PhysicsSimulator(config, batch_size, physics)
    raise ConfigError(f"mode must be one of {list(MODES)}, got {mode!r}")


def check_steering(name: str, value, batch_size: int, ignore: np.ndarray | None = None) -> np.ndarray:
    """A (B,) float array of finite steering angles, or a ValueError naming the parameter.
    Rows where `ignore` (B,) is True are not checked and become 0."""
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a numeric array of shape ({batch_size},), got {type(value).__name__}") from None
    if array.shape != (batch_size,):
        if array.size == batch_size and array.ndim <= 2:
            array = array.reshape(batch_size)
        else:
            raise ValueError(f"{name} must have shape ({batch_size},), got {array.shape}")
    if ignore is not None and ignore.any():
        array = np.where(ignore, 0.0, array)
    if not np.isfinite(array).all():
        raise ValueError(f"{name} must be finite (no NaN or inf)")
    return array


def steering_action(name: str, value, shape: tuple[int, ...], row_name: str = "row") -> np.ndarray:
    """A user's steering action as a float64 array of exactly `shape` (a lone number where `shape`
    holds one value), or a ValueError naming `name` and what is allowed. Stricter than
    :func:`check_steering`, which takes a policy's output: strings, booleans and complex numbers are
    refused rather than converted, and so is any other shape (a (1, 1) action for a (1,) one). A
    non-finite action names its rows (`row_name`, e.g. "sub-environment")."""
    if isinstance(value, (str, bytes)):
        raise ValueError(f"{name} must be a steering angle in rad (a real number), got the string {value!r}")
    try:
        array = np.asarray(value)
    except (TypeError, ValueError):
        array = np.asarray(None)
    if array.dtype.kind not in "iuf":
        got = {"b": "booleans", "c": "complex numbers", "U": "strings", "S": "strings"}.get(
            array.dtype.kind, type(value).__name__)
        raise ValueError(f"{name} must be steering angles in rad (real numbers) of shape {shape}, got {got}")
    if array.shape != shape and not (array.ndim == 0 and math.prod(shape) == 1):
        raise ValueError(f"{name} must have shape {shape}, got {array.shape}")
    array = array.astype(np.float64).reshape(shape)
    if not np.isfinite(array).all():
        rows = np.flatnonzero(~np.isfinite(array.reshape(shape[0], -1)).all(axis=1)) if len(shape) > 1 or shape[0] > 1 else []
        where = f": {row_name}(s) {rows[:8].tolist()}" + (" ..." if len(rows) > 8 else "") if len(rows) else ""
        raise ValueError(f"{name} must be finite (no NaN or inf){where}")
    return array


def game_rows(rows, batch_size: int) -> np.ndarray:
    """`rows` as distinct game indices (n,) in [0, batch_size), or a ValueError saying so."""
    rows = np.asarray(rows, dtype=np.intp).reshape(-1)
    if rows.size and (rows.min() < 0 or rows.max() >= batch_size or np.unique(rows).size != rows.size):
        raise ValueError(f"rows must be distinct game indices in [0, {batch_size}), got {rows.tolist()}")
    return rows


@njit(cache=True)
def _close_period(poses, fraction, active, plays, max_plays, rules, delta, delta_rate, distance, previous_reward, reward,
                  captured_now, capture_time, simulator_failed, failed, captured, done):
    """:func:`~pe_mujoco.core.period.period_batch` for the period the simulator just played
    (`plays` (B,): each game's periods, incremented for the active ones), then, unless an active
    game may have failed in it (its simulator says so, or its poses are not finite), the period's
    captures into `captured` and `done`, and `done` for the active games that reached `max_plays`.
    Returns True when a game may have failed: then captured and done are left for the caller's
    full bookkeeping."""
    period_batch(poses, fraction, active, plays, rules, delta, delta_rate, distance, previous_reward, reward,
                 captured_now, capture_time)
    for b in range(poses.shape[0]):
        if active[b] and not failed[b]:
            if simulator_failed[b]:
                return True
            for r in range(2):
                for k in range(3):
                    if not math.isfinite(poses[b, r, k]):
                        return True
    for b in range(poses.shape[0]):
        if captured_now[b]:
            captured[b] = True
            done[b] = True
        if active[b] and plays[b] >= max_plays:
            done[b] = True
    return False


class BatchedGame:
    """B independent games of one mode. Steering beyond a robot's limit is clipped."""

    def __init__(self, config: GameConfig, batch_size: int, mode: str = "kinematic",
                 physics: PhysicsConfig | dict | None = None, *, simulator=None):
        """`simulator` (optional) is a ready simulator of `mode` for these B games, e.g. one that
        steps a given MjModel/MjData; by default the mode's own is built."""
        if not isinstance(batch_size, int) or batch_size < 1:
            raise ConfigError(f"batch_size must be an integer >= 1, got {batch_size!r}")
        if config.is_team:
            raise ConfigError(f"BatchedGame plays 1v1 games, but game.pursuers = {config.pursuers} and game.evaders = "
                              f"{config.evaders}: play teams with pe_mujoco.core.team_game.TeamGame")
        self.config = config
        self.batch_size = batch_size
        self.mode = mode
        self.simulator = simulator if simulator is not None else make_simulator(mode, config, batch_size, physics)
        self.steer_limits = np.array(config.steer_limits)
        self.rules = game_rules(config)          # [T, capture radius, Delta D_max, reward kind] for the period kernels
        b = batch_size
        self.delta = np.zeros((b, 2))
        self.delta_rate = np.zeros((b, 2))
        self.distance = np.zeros(b)
        self.previous_reward = np.zeros(b)       # each game's last eq. (8) value (pursuer's), for game.reward = "difference"
        self.plays = 0                            # periods since the last reset() (the batch's clock)
        self.game_plays = np.zeros(b, dtype=np.int64)   # (B,) periods each game has played since its own start
        self.max_plays = 0
        self.done = np.ones(b, dtype=bool)
        self.captured = np.zeros(b, dtype=bool)
        self.failed = np.zeros(b, dtype=bool)               # (B,) the game failed: neither capture nor escape
        self.failure_reason = np.full(b, "", dtype=object)
        self.capture_time = np.full(b, np.nan)
        self._steering = np.zeros((b, 2))
        self._reward = np.zeros((b, 2))
        self._captured_now = np.zeros(b, dtype=bool)
        self._never_failed = np.zeros(b, dtype=bool)       # the failures of a simulator that has none

    # -- starts ---------------------------------------------------------------------------
    def start_poses(self, evader_positions: np.ndarray, pursuer_poses: np.ndarray | None = None,
                    count: int | None = None) -> np.ndarray:
        """Poses (B, 2, 3) (or (count, 2, 3)) from evader positions (B, 2) or poses (B, 3); pursuer
        at the config's start."""
        count = self.batch_size if count is None else count
        evader = np.asarray(evader_positions, dtype=float)
        if evader.ndim == 1:
            evader = np.broadcast_to(evader, (count, evader.shape[0]))
        if evader.shape not in ((count, 2), (count, 3)) or not np.isfinite(evader).all():
            raise ValueError(f"evader_starts must be finite with shape ({count}, 2) or ({count}, 3), "
                             f"got {evader.shape}")
        poses = np.empty((count, 2, 3))
        if pursuer_poses is not None:
            pursuer_poses = np.asarray(pursuer_poses, dtype=float)
            if pursuer_poses.shape not in ((3,), (count, 3)) or not np.isfinite(pursuer_poses).all():
                raise ValueError(f"pursuer_starts must be finite (x, y, theta) with shape ({count}, 3), "
                                 f"got {pursuer_poses.tolist()!r}")
        poses[:, 0] = self.config.pursuer_start if pursuer_poses is None else pursuer_poses
        poses[:, 1, :2] = evader[:, :2]
        poses[:, 1, 2] = evader[:, 2] if evader.shape[1] == 3 else self.config.evader_heading
        return poses

    def random_evader_starts(self, rng: np.random.Generator, count: int | None = None) -> np.ndarray:
        """Training starts (count, 2): bearing ~ U[-pi, pi), distance ~ U[lo, hi] around the pursuer's start."""
        count = self.batch_size if count is None else count
        low, high = self.config.train_start_distance
        bearing = rng.uniform(-np.pi, np.pi, count)
        radius = rng.uniform(low, high, count)
        x0, y0, _ = self.config.pursuer_start
        return np.stack([x0 + radius * np.cos(bearing), y0 + radius * np.sin(bearing)], axis=1)

    # -- the game -------------------------------------------------------------------------
    def reset(self, evader_starts, max_plays: int, pursuer_starts=None) -> Observation:
        if not isinstance(max_plays, (int, np.integer)) or max_plays < 1:
            raise ConfigError(f"max_plays must be an integer >= 1, got {max_plays!r}")
        poses = self.start_poses(evader_starts, pursuer_starts)
        self.simulator.set_poses(poses)
        self.max_plays = int(max_plays)
        self.plays = 0
        self.game_plays[:] = 0
        start_batch(self.simulator.poses, self.rules, self.delta, self.delta_rate, self.distance,
                    self.previous_reward, self.captured, self.capture_time)        # a game may be captured at the start
        self.done[:] = self.captured
        self.failed[:] = False
        self.failure_reason[:] = ""
        return self.observation()

    def reset_games(self, rows, evader_starts, pursuer_starts=None) -> None:
        """Start the games `rows` (n,) anew from evader starts (n, 2) or (n, 3) (and pursuer
        starts (n, 3), by default the config's), in place: the other games go on untouched. The
        restarted games are as reset() leaves a game (captured at time 0 if they start within
        the capture radius), their clocks `game_plays` at 0; max_plays is the last reset()'s."""
        if self.max_plays == 0:
            raise RuntimeError("call reset() before reset_games()")
        rows = game_rows(rows, self.batch_size)
        if rows.size == 0:
            return
        poses = self.start_poses(evader_starts, pursuer_starts, count=rows.size)
        simulator = self.simulator
        if rows.size == self.batch_size and np.array_equal(rows, np.arange(self.batch_size)):
            simulator.set_poses(poses)
        elif hasattr(simulator, "set_poses_at"):
            simulator.set_poses_at(rows, poses)
        else:
            raise ValueError(f"this {self.mode} simulator restarts all its games at once; rows must be all of them")
        start_rows(simulator.poses, rows, self.rules, self.delta, self.delta_rate, self.distance,
                   self.previous_reward, self.captured, self.capture_time)
        self.game_plays[rows] = 0
        self.done[rows] = self.captured[rows]
        self.failed[rows] = False
        self.failure_reason[rows] = ""
        self._reward[rows] = 0.0
        self._captured_now[rows] = False

    def observation(self) -> Observation:
        return Observation(self.simulator.poses.copy(), self.delta.copy(), self.delta_rate.copy(), self.distance.copy())

    def step(self, pursuer_steering, evader_steering) -> StepResult:
        """Hold the two steering angles (B,) for one period T. Finished games stay frozen."""
        if self.max_plays == 0:
            raise RuntimeError("call reset() before step()")
        b = self.batch_size
        steering = self._steering
        # finished games are frozen: their steering is ignored (a failed game's NaN observation may give NaN)
        steering[:, 0] = check_steering("pursuer_steering", pursuer_steering, b, ignore=self.done)
        steering[:, 1] = check_steering("evader_steering", evader_steering, b, ignore=self.done)
        np.clip(steering, -self.steer_limits, self.steer_limits, out=steering)
        failed_now = self.advance_checked(steering)
        return StepResult(self.observation(), self._reward.copy(), self._captured_now.copy(), self.done.copy(),
                          np.zeros(b, dtype=bool) if failed_now is None else failed_now)

    def advance_checked(self, steering: np.ndarray) -> np.ndarray | None:
        """:meth:`step` without its checks and copies, for a caller that has validated the
        steering itself (the dm_control task): `steering` (B, 2) finite and within the limits
        (a finished game's row is ignored). The game's arrays (delta, distance, ...) and
        `last_reward` / `captured_now` hold the period's outcome afterwards; returns the games
        that failed in it (B,) bool, or None when none did."""
        if self.max_plays == 0:
            raise RuntimeError("call reset() before step()")
        active = ~self.done
        poses, fraction = self.simulator.advance(steering, active)
        reward, captured_now = self._reward, self._captured_now
        # the simulator's (B,) failures (no copy of a bool array); a simulator without any never fails
        simulator_failed = np.asarray(getattr(self.simulator, "failed", self._never_failed), dtype=bool)
        failed_now = None
        if _close_period(poses, fraction, active, self.game_plays, self.max_plays, self.rules, self.delta,
                         self.delta_rate, self.distance, self.previous_reward, reward, captured_now, self.capture_time,
                         simulator_failed, self.failed, self.captured, self.done):
            failed_now = self._failures(poses, active)
            if failed_now is not None:       # a failure is an outcome of its own: no capture, no reward
                captured_now[failed_now] = False
                self.capture_time[failed_now] = np.nan
                reward[failed_now] = 0.0
            self.captured |= captured_now
            self.done |= captured_now | self.failed | (active & (self.game_plays >= self.max_plays))
        self.plays += 1
        return failed_now

    @property
    def last_reward(self) -> np.ndarray:
        """(B, 2) the rewards of the last period (a live array: copy it to keep it)."""
        return self._reward

    @property
    def captured_now(self) -> np.ndarray:
        """(B,) the games captured in the last period (a live array: copy it to keep it)."""
        return self._captured_now

    def _failures(self, poses: np.ndarray, active: np.ndarray) -> np.ndarray | None:
        """(B,) games that failed in this period, or None when none did: the simulator says its
        world diverged or is invalid (physics: non-finite state, a MuJoCo warning such as
        mjWARN_BADQACC, a reset by MuJoCo), or the poses are not finite (either mode). Records
        them in failed / failure_reason."""
        simulator_failed = getattr(self.simulator, "failed", None)
        non_finite = active & ~np.isfinite(poses).all(axis=(1, 2)) & ~self.failed
        diverged = np.zeros_like(non_finite) if simulator_failed is None else (
            active & np.asarray(simulator_failed, dtype=bool) & ~self.failed & ~non_finite)
        failed_now = non_finite | diverged
        if not failed_now.any():
            return None
        self.failed |= failed_now
        self.failure_reason[non_finite] = "the car poses are not finite"
        self.failure_reason[diverged] = f"the {self.mode} world diverged (MuJoCo warning or non-finite state)"
        return failed_now

    def record_outcome(self, poses, plays, delta, delta_rate, distance, captured, capture_time) -> None:
        """Take the end state of games a compiled fast path played from the last reset (all of
        them to the end): poses (B, 2, 3), plays (B,) each game played, delta and delta_rate (B, 2),
        distance, captured and capture_time (B,). The game is left as the plain loop of steps
        would leave it (previous_reward aside: the games are over, and reset() starts it at 0)."""
        plays = np.asarray(plays)
        if plays.shape != (self.batch_size,) or np.any(plays > self.max_plays):
            raise ValueError(f"plays must have shape ({self.batch_size},) and be <= max_plays")
        self.simulator.set_poses(poses)
        self.plays = int(plays.max())
        self.game_plays[:] = plays
        self.delta[:] = delta
        self.delta_rate[:] = delta_rate
        self.distance[:] = distance
        self.captured[:] = captured
        self.capture_time[:] = capture_time
        self.failed[:] = ~np.isfinite(np.asarray(poses)).all(axis=(1, 2))
        self.failure_reason[:] = np.where(self.failed, "the car poses are not finite", "")
        self.captured &= ~self.failed
        self.capture_time[self.failed] = np.nan
        self.done[:] = self.captured | self.failed | (plays >= self.max_plays)
        if self.plays >= self.max_plays:
            self.done[:] = True

    def close(self) -> None:
        self.simulator.close()
