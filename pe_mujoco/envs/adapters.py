"""What the Gymnasium and PettingZoo adapters share: flat observation vectors and spaces built
from the dm_control chase task's specs."""
from __future__ import annotations

import numpy as np

from .chase import OBSERVATION_KEYS

OBSERVATION_SIZE = 8          # delta, delta_rate, distance, x, y, theta, opponent x, opponent y


def flatten(agent_observation) -> np.ndarray:
    """One agent's observation dict -> (8,) float64: delta, delta_rate, distance, pose (3), opponent_position (2)."""
    return np.concatenate([np.asarray(agent_observation[key], dtype=np.float64).ravel() for key in OBSERVATION_KEYS])


def observation_bounds() -> tuple[np.ndarray, np.ndarray]:
    low = np.full(OBSERVATION_SIZE, -np.inf)
    high = np.full(OBSERVATION_SIZE, np.inf)
    low[0], high[0] = -np.pi, np.pi
    low[2] = 0.0
    return low, high


def seed_task(env, seed: int | None) -> None:
    """Re-seed the dm_control task's random starts (as `random=seed` at load would)."""
    if seed is not None:
        env.task._random = np.random.RandomState(seed)


def check_action(name: str, value) -> np.ndarray:
    """A (1,) steering action; beyond the limit is clipped by the task, NaN and wrong shapes are refused."""
    array = np.asarray(value, dtype=np.float64).reshape(-1)
    if array.shape != (1,):
        raise ValueError(f"{name} action must have shape (1,), got {np.shape(value)}")
    if not np.isfinite(array).all():
        raise ValueError(f"{name} action must be finite (no NaN or inf)")
    return array


class RenderedChase:
    """render() as rgb_array frames of the wrapped dm_control environment (self.env), and close()."""

    render_mode: str | None = None
    _renderer = None
    _render_size = (640, 480)

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        if self._renderer is None:
            from .render import ChaseRenderer
            width, height = self._render_size
            self._renderer = ChaseRenderer(width=width, height=height, game=self.env.task.game_config)
        return self._renderer.env_frame(self.env)

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self.env.close()
