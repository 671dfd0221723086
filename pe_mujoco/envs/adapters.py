"""What the Gymnasium and PettingZoo adapters share: the task options they accept, the
observation and action conventions (absolute or egocentric observations, steering in rad or
normalised to [-1, 1], float64 or float32), per-episode starts, rendering (rgb_array frames or
MuJoCo's live viewer) and the closed state."""
from __future__ import annotations

import math
import os

import numpy as np

from ..core.config import ROLES, ConfigError
from ..core.game import steering_action
from .chase import OBSERVATION_KEYS, OBSERVATION_SIZE, check_keywords, observation_values, task_option_names
from .chase import load as load_chase

RELATIVE_OBSERVATION_SIZE = 4  # delta, delta_rate, distance, opponent heading relative to own
OBSERVATIONS = ("absolute", "relative")
STATE_SIZE = 11               # pursuer pose (3), evader pose (3), delta, delta_rate of each, distance
RESET_OPTIONS = ("evader_start", "pursuer_start")
RENDER_MODES = ("human", "rgb_array")
# the 1v1 PettingZoo agents (the team envs' names for one pursuer and one evader), in ROLES' order
PURSUER_NAME, EVADER_NAME = AGENT_NAMES = ("pursuer_0", "evader_0")
AGENT_ROLES = dict(zip(AGENT_NAMES, ROLES))     # agent name -> role ("pursuer_0" -> "pursuer")


def flatten(agent_observation, dtype=np.float64) -> np.ndarray:
    """One agent's observation dict -> (8,): delta, delta_rate, distance, pose (3), opponent_position (2)."""
    return np.concatenate([np.asarray(agent_observation[key], dtype=np.float64).ravel()
                           for key in OBSERVATION_KEYS]).astype(dtype, copy=False)


def wrap_angle(angle: float) -> float:
    return float((angle + math.pi) % (2 * math.pi) - math.pi)


def relative(agent_observation, opponent_observation, dtype=np.float64) -> np.ndarray:
    """Egocentric (4,): delta, delta_rate, distance, and the opponent's heading minus one's own in [-pi, pi)."""
    heading = wrap_angle(float(opponent_observation["pose"][2]) - float(agent_observation["pose"][2]))
    return np.array([float(agent_observation["delta"][0]), float(agent_observation["delta_rate"][0]),
                     float(agent_observation["distance"][0]), heading], dtype=dtype)


def observation_bounds(observation: str = "absolute") -> tuple[np.ndarray, np.ndarray]:
    size = OBSERVATION_SIZE if observation == "absolute" else RELATIVE_OBSERVATION_SIZE
    low, high = np.full(size, -np.inf), np.full(size, np.inf)
    low[0], high[0] = -np.pi, np.pi
    low[2] = 0.0
    if observation == "relative":
        low[3], high[3] = -np.pi, np.pi
    return low, high


def seed_task(env, seed: int | None) -> None:
    """Re-seed the dm_control task's random starts (as `random=seed` at load would)."""
    if seed is not None:
        env.task.seed(seed)


def check_view_options(observation: str, normalize_actions, dtype) -> np.dtype:
    """The options every Gymnasium and PettingZoo view (single or vector) shares, checked; returns the dtype."""
    if observation not in OBSERVATIONS:
        raise ConfigError(f"observation must be one of {list(OBSERVATIONS)}, got {observation!r}")
    if not isinstance(normalize_actions, (bool, np.bool_)):
        raise ConfigError(f"normalize_actions must be True or False, got {normalize_actions!r}")
    dtype = np.dtype(dtype)
    if dtype not in (np.dtype(np.float32), np.dtype(np.float64)):
        raise ConfigError(f"dtype must be numpy.float32 or numpy.float64, got {dtype}")
    return dtype


def check_action(name: str, value) -> np.ndarray:
    """A (1,) steering action; beyond the limit is clipped by the task; NaN, wrong shapes, strings,
    booleans and complex numbers are refused (:func:`~pe_mujoco.core.game.steering_action`)."""
    return steering_action(f"{name} action", value, (1,))


def action_value(name: str, value) -> float:
    """:func:`check_action` as one float: the common case (a float array of shape (1,)) without
    numpy's conversions, anything else (and every refusal) through check_action."""
    if type(value) is np.ndarray and value.shape == (1,) and value.dtype.kind == "f":
        number = float(value[0])
        if math.isfinite(number):
            return number
    return float(check_action(name, value)[0])


def resolve_opponent(opponent, role: int, game):
    """A policy object for `role` from a name, a saved policy file or a policy object."""
    if isinstance(opponent, (str, os.PathLike)):
        from ..control.policy_files import load_policy
        return load_policy(str(opponent), role, game)
    if not callable(opponent):
        raise ValueError("opponent must be 'classical', 'sharp-turn', a saved policy file or a policy object "
                         f"(callable on an observation), got {opponent!r}")
    return opponent


class AgentSpaces:
    """PettingZoo's per-agent spaces of a parallel env with `possible_agents`, `observation_spaces`
    and `action_spaces` dicts: an unknown agent is a KeyError naming the agents."""

    def _check_agent(self, agent) -> None:
        if agent not in self.possible_agents:
            raise KeyError(f"unknown agent {agent!r}; the agents are {self.possible_agents}")

    def observation_space(self, agent):
        self._check_agent(agent)
        return self.observation_spaces[agent]

    def action_space(self, agent):
        self._check_agent(agent)
        return self.action_spaces[agent]


class ChaseAdapter:
    """The dm_control chase task (self.env) seen by a Gymnasium or PettingZoo adapter.

    Subclasses call `_setup` from their constructor; every public method checks `_check_open`.
    A step is kept thin: the actions are checked once (:func:`action_value`), the period is the
    dm env's own (`env.advance`: its time limit, termination and failures), and the observation
    vectors are made straight from the game's arrays (:meth:`_observations`, the values
    :func:`flatten` and :func:`relative` make of the dm observation dicts)."""

    render_mode: str | None = None
    env = None
    _renderer = None
    _viewer = None
    _closed = False
    _render_size = (640, 480)

    def _failure_info(self) -> dict:
        """`failed` (a diverged or invalid world: the episode ends, truncated, and is not a result)
        and its `failure_reason`, for the step's info."""
        task = self.env.task
        return {"failed": bool(task.failed), "failure_reason": str(task.game.failure_reason[0]) if task.failed else ""}

    def _setup(self, caller: str, mode: str, render_mode, *, observation: str, normalize_actions: bool, dtype,
               render_width: int, render_height: int, task_options: dict, extra_keywords=()) -> None:
        check_keywords(caller, task_options, [*task_option_names(), *extra_keywords])
        if render_mode not in (None, *RENDER_MODES):
            raise ValueError(f"render_mode must be None, 'human' or 'rgb_array', got {render_mode!r}")
        dtype = check_view_options(observation, normalize_actions, dtype)
        self.env = load_chase(mode=mode, **task_options)
        self.mode, self.render_mode = mode, render_mode
        self.observation_kind, self.normalize_actions, self.dtype = observation, bool(normalize_actions), dtype
        self.limits = dict(zip(ROLES, self.env.task.game_config.steer_limits))
        # what a step reads, held once: the action scale of each robot and the game's clock
        self._scales = {role: (limit if self.normalize_actions else None) for role, limit in self.limits.items()}
        self._period = self.env.task.game_config.control_period
        self.metadata = {**type(self).metadata, "render_fps": 1.0 / self.env.control_timestep()}
        self._render_size = (render_width, render_height)
        self._closed = False

    # -- spaces (built per instance: nothing outlives the env) ----------------------------------
    def _make_observation_space(self):
        from gymnasium import spaces
        low, high = observation_bounds(self.observation_kind)
        return spaces.Box(low.astype(self.dtype), high.astype(self.dtype), dtype=self.dtype)

    def _make_action_space(self, role: str):
        from gymnasium import spaces
        limit = 1.0 if self.normalize_actions else self.limits[role]
        return spaces.Box(-limit, limit, shape=(1,), dtype=self.dtype)

    def _make_state_space(self):
        from gymnasium import spaces
        low, high = np.full(STATE_SIZE, -np.inf), np.full(STATE_SIZE, np.inf)
        low[[6, 8]], high[[6, 8]] = -np.pi, np.pi
        low[10] = 0.0
        return spaces.Box(low.astype(self.dtype), high.astype(self.dtype), dtype=self.dtype)

    # -- conversions ---------------------------------------------------------------------------
    def _observations(self) -> tuple[np.ndarray, np.ndarray]:
        """Both agents' observation vectors, [pursuer, evader], straight from the game's arrays:
        the values :func:`flatten` / :func:`relative` make of the dm observation dicts."""
        values = observation_values(self.env.task.game)
        dtype = self.dtype
        if self.observation_kind == "relative":
            return (np.array([values[0], values[1], values[2], wrap_angle(values[13] - values[5])], dtype=dtype),
                    np.array([values[8], values[9], values[10], wrap_angle(values[5] - values[13])], dtype=dtype))
        return np.array(values[0:8], dtype=dtype), np.array(values[8:16], dtype=dtype)

    def _steering_value(self, role: str, action) -> float:
        """An agent's action -> steering in rad, one float (normalised actions scaled by the robot's limit)."""
        value = action_value(role, action)
        scale = self._scales[role]
        return value if scale is None else value * scale

    def _time(self) -> float:
        """The game's clock, plays * T: the physics' data.time, which the task sets after each step."""
        return float(self.env.task.game.plays * self._period)

    def _state(self) -> np.ndarray:
        values = observation_values(self.env.task.game)
        return np.array(values[3:6] + values[11:14] + [values[0], values[1], values[8], values[9], values[2]], dtype=self.dtype)

    # -- episodes ------------------------------------------------------------------------------
    def _reset_task(self, seed, options):
        """dm_control reset with the per-episode starts of `options` (they last this episode only).
        Other keys are ignored, as Gymnasium and PettingZoo expect (their checkers pass some)."""
        if options is not None and not isinstance(options, dict):
            raise TypeError(f"options must be a dict (keys {list(RESET_OPTIONS)}), got {type(options).__name__}")
        options = {key: value for key, value in (options or {}).items() if key in RESET_OPTIONS}
        seed_task(self.env, seed)
        task = self.env.task
        saved = task.pursuer_start, task.evader_start
        try:
            for key, value in options.items():
                setattr(task, key, None if value is None and key == "evader_start" else task._check_start(key, value))
            step = self.env.reset()
        finally:
            task.pursuer_start, task.evader_start = saved
        return step

    def _check_open(self, method: str) -> None:
        if self._closed:
            raise RuntimeError(f"{method}() was called after close(): this environment is closed; "
                               "make a new one to play again")

    # -- rendering -----------------------------------------------------------------------------
    def render(self):
        self._check_open("render")
        if self.render_mode == "human":
            self._show()
            return None
        if self.render_mode != "rgb_array":
            return None
        if self._renderer is None:
            from .render import ChaseRenderer
            width, height = self._render_size
            self._renderer = ChaseRenderer.for_env(self.env, width=width, height=height)
        return self._renderer.env_frame(self.env)

    def _show(self) -> None:
        """Human mode: draw the current state in MuJoCo's viewer, paced to real time."""
        if self._viewer is None:
            from .viewer import LiveViewer
            self._viewer = LiveViewer(self.env.physics, period=self.env.control_timestep())
        self._viewer.sync()

    def close(self):
        if self._closed:
            return
        self._closed = True
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None
        self.env.close()
