"""Play batches of games between two policies through the batched game."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.config import EVADER, PURSUER
from ..core.game import BatchedGame
from .fused import fuzzy_rollout
from .policies import FuzzyPolicy


@dataclass
class Rollout:
    capture_time: np.ndarray      # (B,) seconds; NaN where the evader escaped within max_plays, or the game failed
    reward_sum: np.ndarray        # (B, 2) summed eq. (8) rewards [pursuer, evader]
    plays: np.ndarray             # (B,) plays until the game ended
    trajectory: np.ndarray | None  # (plays + 1, B, 2, 3) poses, when recorded
    failed: np.ndarray | None = None          # (B,) bool: a diverged or invalid world, neither capture nor escape
    failure_reason: np.ndarray | None = None  # (B,) str, "" where the game did not fail

    def __post_init__(self) -> None:
        if self.failed is None:
            self.failed = np.zeros(np.shape(self.capture_time), dtype=bool)
        if self.failure_reason is None:
            self.failure_reason = np.full(np.shape(self.capture_time), "", dtype=object)

    @property
    def captured(self) -> np.ndarray:
        return np.isfinite(self.capture_time) & ~self.failed

    @property
    def escaped(self) -> np.ndarray:
        return ~np.isfinite(self.capture_time) & ~self.failed

    def outcomes(self) -> list[str]:
        """Per game: "captured", "escaped" or "failed"."""
        return ["failed" if f else "captured" if c else "escaped" for f, c in zip(self.failed, self.captured)]


def play_games(game: BatchedGame, pursuer, evader, evader_starts, max_plays: int, *, record: bool = False,
               fused: bool = True) -> Rollout:
    """Play B games from evader_starts ((B, 2), (B, 3) or one (2,) start for all) until all are over.

    Two fuzzy controllers on a simulator with compiled kernels run as one compiled, multi-threaded
    call (same results as the plain loop, which fused=False forces); everything else steps the batched game period by period.
    """
    compiled = getattr(game.simulator, "fused_kernels", False)
    if fused and compiled and not record and isinstance(pursuer, FuzzyPolicy) and isinstance(evader, FuzzyPolicy):
        return _fused_fuzzy_games(game, pursuer, evader, evader_starts, max_plays)
    obs = game.reset(evader_starts, max_plays=max_plays)
    reward_sum = np.zeros((game.batch_size, 2))
    plays = np.zeros(game.batch_size, dtype=np.int64)
    frames = [obs.poses] if record else None
    while not game.done.all():
        active = ~game.done
        result = game.step(pursuer(obs), evader(obs))
        obs = result.observation
        reward_sum += result.reward
        plays += active
        if record:
            frames.append(obs.poses)
    trajectory = np.stack(frames) if record else None
    return Rollout(game.capture_time.copy(), reward_sum, plays, trajectory, game.failed.copy(), game.failure_reason.copy())


def _fused_fuzzy_games(game: BatchedGame, pursuer: FuzzyPolicy, evader: FuzzyPolicy, evader_starts,
                       max_plays: int) -> Rollout:
    """The B games as one compiled call from the game's reset; the end state goes back through the game."""
    game.reset(evader_starts, max_plays=max_plays)            # validates the starts and max_plays
    if np.asarray(getattr(game.simulator, "failed", False)).any():    # a start beyond kinematic.FAR: the plain loop
        return play_games(game, pursuer, evader, evader_starts, max_plays, fused=False)   # records it as a failure
    poses = game.simulator.poses.copy()
    b = game.batch_size
    params = [np.ascontiguousarray(np.broadcast_to(policy.params, (b, policy.params.shape[-1])))
              for policy in (pursuer, evader)]
    delta, delta_rate = np.empty((b, 2)), np.empty((b, 2))
    distance, captured, capture_time = np.empty(b), np.empty(b, dtype=np.bool_), np.empty(b)
    reward_sum, plays = np.empty(b), np.empty(b, dtype=np.int64)
    fuzzy_rollout(game.simulator.params, game.rules, poses, params[PURSUER], params[EVADER],
                  pursuer.steer_limit, evader.steer_limit, max_plays,
                  delta, delta_rate, distance, captured, capture_time, reward_sum, plays)
    game.record_outcome(poses, plays, delta, delta_rate, distance, captured, capture_time)
    return Rollout(game.capture_time.copy(), np.stack([reward_sum, -reward_sum], axis=1), plays, None,
                   game.failed.copy(), game.failure_reason.copy())
