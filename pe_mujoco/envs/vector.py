"""Vector environments over one batched game: B chases stepped as one array, finished games
restarted in place.

    import gymnasium as gym
    import pe_mujoco.vector  # noqa: F401   (or pe_mujoco.gym: the ids are the same)
    envs = gym.make_vec("pe_mujoco/PursuerChase-v0", num_envs=1024, vectorization_mode="vector_entry_point",
                        mode="physics")
    envs = pe_mujoco.vector.ChaseVectorEnv(1024, learner="evader", opponent="classical")   # the same, built directly
    batch = pe_mujoco.vector.MultiAgentChaseBatch(1024, mode="kinematic")                  # both robots learn

:class:`ChaseVectorEnv` is a ``gymnasium.vector.VectorEnv`` whose B sub-environments are the B
games of one :class:`~pe_mujoco.core.game.BatchedGame` (kinematic: exact arcs in one compiled
loop; physics: B MuJoCo worlds of one ``mujoco.batch.Batch`` on its thread pool). Each
sub-environment is the single Gymnasium view (:class:`pe_mujoco.gym.ChaseEnv`) of the same
options, step for step: the same starts from the same seeds, the same observations, rewards,
terminations, truncations and infos (bit for bit in kinematic mode; in physics mode the batch's
worlds step as the single env's world does). So:

* ``reset(seed=s)`` seeds sub-environment i with ``s + i`` (a list gives one seed each), as
  ``SyncVectorEnv`` does; a sub-environment never seeded draws its own generator from the OS at
  its first reset (copies of an env never share one).
* terminated = captured; truncated = the time limit (``time_limit`` s, by default 60) or a failure
  (a diverged world: ``infos["failed"]``, ``infos["failure_reason"]``; never a capture or escape).
* ``autoreset_mode`` is Gymnasium 1.x's: ``"next_step"`` (the default: the step after an episode
  ended restarts that game, ignoring its action, with reward 0), ``"same_step"`` (the step that
  ends an episode restarts it at once; ``infos["final_obs"]`` and ``infos["final_info"]`` hold what
  ended) or ``"disabled"`` (``reset(options={"reset_mask": mask})`` restarts the games of mask).
  A restart touches only its own games: the others go on.
* ``infos["episode"]`` = {"r", "l", "t"} (return, length, wall seconds) with mask
  ``infos["_episode"]`` for the episodes that ended in the step, as ``RecordEpisodeStatistics``
  gives them (``episode_statistics=False`` leaves them out, e.g. to wrap it in that wrapper).
* ``render()`` (``render_mode="rgb_array"``) draws one game, or a grid of the games in
  ``render_envs``.

:class:`MultiAgentChaseBatch` is the PettingZoo parallel view batched: both robots' observations
(B, 2, D), actions (B, 2, 1) and rewards (B, 2) in the agents' order ["pursuer_0", "evader_0"], one
termination and truncation per game (B,) (both robots' episodes end together), the same
autoreset modes and per-game restarts.
"""
from __future__ import annotations

import dataclasses
import math
import time

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from numba import njit

from ..core.config import ROLES, ConfigError, GameConfig, PhysicsConfig
from ..core.game import BatchedGame, check_steering, steering_action
from .adapters import AGENT_NAMES, RENDER_MODES, RESET_OPTIONS, check_keywords, check_view_options, observation_bounds, resolve_opponent
from .chase import DEFAULT_TIME_LIMIT

AUTORESET_MODES = {"next_step": AutoresetMode.NEXT_STEP, "same_step": AutoresetMode.SAME_STEP,
                   "disabled": AutoresetMode.DISABLED}
MAX_PLAYS = 2 ** 62          # the game never ends by its own clock: the time limit truncates (as the single env)
VECTOR_KEYWORDS = ("pursuer_start", "evader_start", "time_limit", "control_timestep", "physics", "model")


@njit(cache=True)
def _before_period(ended, done, steering, limits):
    """The games whose episode ended (B,) sit this period out: frozen in the game (`done`), their
    steering (B, 2) 0; the others' steering is clipped to the limits (2,)."""
    for b in range(ended.shape[0]):
        if ended[b]:
            done[b] = True
            steering[b, 0] = 0.0
            steering[b, 1] = 0.0
        else:
            for r in range(2):
                steering[b, r] = min(max(steering[b, r], -limits[r]), limits[r])


@njit(cache=True)
def _after_period(ended, steps, step_limit, cycle_limit, captured, game_failed, done, reward, returns,
                  stepped, terminated, truncated, failed):
    """The episodes' bookkeeping after a period: `ended` (B,) in: the games that sat it out, out:
    the episodes that ended in it. The played games' step counts, returns (B, 2) (+ reward),
    and `stepped`, `terminated` (captured before the time limit: dm_control's precedence),
    `truncated` (the time limit, a failure, or cycle_limit without a capture), `failed` (B,);
    an ended game is frozen in the game (`done`)."""
    for b in range(ended.shape[0]):
        played = not ended[b]
        stepped[b] = played
        if not played:
            terminated[b] = truncated[b] = failed[b] = ended[b] = False
            continue
        steps[b] += 1
        at_time_limit = steps[b] >= step_limit
        failed[b] = game_failed[b]
        terminated[b] = captured[b] and not at_time_limit
        truncated[b] = (at_time_limit or game_failed[b] or steps[b] >= cycle_limit) and not terminated[b]
        ended[b] = terminated[b] or truncated[b]
        if ended[b]:
            done[b] = True
        returns[b, 0] += reward[b, 0]
        returns[b, 1] += reward[b, 1]


def _game_fields() -> tuple[str, ...]:
    return tuple(f.name for f in dataclasses.fields(GameConfig) if f.name != "control_period")


def _check_count(name: str, value) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ConfigError(f"{name} must be an integer >= 1, got {value!r}")
    return int(value)


def _check_start(name: str, value, count: int) -> np.ndarray:
    """(count, 3) finite starts from (3,) or (count, 3), or a ValueError naming the parameter."""
    try:
        start = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be (x, y, theta) or an array ({count}, 3) of them, got {value!r}") from None
    if start.shape == (3,):
        start = np.broadcast_to(start, (count, 3))
    if start.shape != (count, 3) or not np.isfinite(start).all():
        raise ValueError(f"{name} must be finite (x, y, theta) or an array ({count}, 3) of them, got shape "
                         f"{start.shape}")
    return start


class _ChaseBatch:
    """The B games, their clocks, seeds, starts, time limit, autoreset and episode statistics:
    what the Gymnasium and multi-agent views share. Both robots' steering goes in (B, 2)."""

    def _setup_batch(self, caller: str, num_envs, mode: str, *, observation: str, normalize_actions, dtype,
                     autoreset_mode, episode_statistics: bool, render_mode, render_envs, render_width: int,
                     render_height: int, options: dict, extra_keywords=()) -> None:
        check_keywords(caller, options, [*VECTOR_KEYWORDS, *_game_fields(), *extra_keywords])
        self.num_envs = _check_count("num_envs", num_envs)
        dtype = check_view_options(observation, normalize_actions, dtype)
        by_value = {value: name for name, value in AUTORESET_MODES.items()}
        mode_name = by_value.get(autoreset_mode, autoreset_mode)       # an AutoresetMode or its name
        if mode_name not in AUTORESET_MODES:
            raise ConfigError(f"autoreset_mode must be one of {list(AUTORESET_MODES)}, got {autoreset_mode!r}")
        if render_mode not in (None, "rgb_array"):
            raise ConfigError(f"render_mode must be None or 'rgb_array' (a vector env has no live viewer), "
                              f"got {render_mode!r}" if render_mode in RENDER_MODES else
                              f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        time_limit = float(options.pop("time_limit", DEFAULT_TIME_LIMIT))
        control_timestep = float(options.pop("control_timestep", 0.1))
        if not time_limit > 0:
            raise ConfigError(f"time_limit must be > 0 s (or inf), got {time_limit!r}")
        pursuer_start = options.pop("pursuer_start", (0.0, 0.0, 0.0))
        evader_start = options.pop("evader_start", None)
        physics = PhysicsConfig.coerce(options.pop("physics", None))
        model = options.pop("model", None)
        game = GameConfig(control_period=control_timestep, **options)
        if model is not None and mode != "physics":
            raise ConfigError("model (a compiled scene) is for mode='physics' only")
        simulator = None
        if mode == "physics" and model is not None:
            from ..core.physics import PhysicsSimulator
            simulator = PhysicsSimulator(game, self.num_envs, physics, model=getattr(model, "ptr", model))
        self.mode, self.game_config, self.physics_config = mode, game, physics
        self.game = BatchedGame(game, self.num_envs, mode, physics, simulator=simulator)
        self.pursuer_start = _check_start("pursuer_start", pursuer_start, 1)[0].copy()
        self.evader_start = None if evader_start is None else _check_start("evader_start", evader_start, 1)[0].copy()
        self.time_limit, self.control_timestep = time_limit, control_timestep
        self._step_limit = float("inf") if time_limit == float("inf") else time_limit / control_timestep
        self._cycle_limit = float("inf")        # the multi-agent view's max_cycles (a capture on it is a capture)
        self.observation_kind, self.normalize_actions, self.dtype = observation, bool(normalize_actions), dtype
        self.autoreset_name = mode_name
        self.episode_statistics = bool(episode_statistics)
        self.limits = np.array(game.steer_limits, dtype=float)
        self._scales = self.limits if self.normalize_actions else np.ones(2)
        b = self.num_envs
        self._random = [None] * b                 # each game's start generator (np.random.RandomState), drawn lazily
        self._steps = np.zeros(b, dtype=np.int64)   # env steps since each game's reset (the single env's step count)
        self._ended = np.ones(b, dtype=bool)     # the episode ended (or none began): next_step restarts these
        self._started = False
        self._returns = np.zeros((b, 2))
        self._episode_start = np.zeros(b)
        self._steering = np.zeros((b, 2))
        self.render_mode = render_mode
        self.render_envs = self._check_render_envs(render_envs)
        self._render_size = (render_width, render_height)
        self._renderer = None
        self._closed = False

    # -- starts --------------------------------------------------------------------------------
    def _generator(self, row: int) -> np.random.RandomState:
        random = self._random[row]
        if random is None:                          # never seeded: its own generator from the OS, at first use
            random = self._random[row] = np.random.RandomState()
        return random

    def _evader_start(self, row: int) -> np.ndarray:
        """The single env's start of a game (chase.Chase.initialize_episode), drawn from its generator."""
        if self.evader_start is not None:
            return self.evader_start
        low, high = self.game_config.train_start_distance
        random = self._generator(row)
        bearing, radius = random.uniform(-np.pi, np.pi), random.uniform(low, high)
        return np.array([self.pursuer_start[0] + radius * np.cos(bearing),
                         self.pursuer_start[1] + radius * np.sin(bearing), self.game_config.evader_heading])

    def _seeds(self, seed) -> list:
        b = self.num_envs
        if seed is None:
            return [None] * b
        if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            return [int(seed) + i for i in range(b)]
        try:
            seeds = list(seed)
        except TypeError:
            raise ValueError(f"seed must be None, an int or a list of {b} ints (or None), got {seed!r}") from None
        if len(seeds) != b or not all(s is None or (isinstance(s, (int, np.integer)) and not isinstance(s, bool))
                                      for s in seeds):
            raise ValueError(f"seed must be None, an int or a list of {b} ints (or None), got {seed!r}")
        return seeds

    def _restart(self, rows: np.ndarray, evader_starts=None, pursuer_starts=None) -> None:
        """Start the games `rows` anew (each from its generator unless starts are given)."""
        if rows.size == 0:
            return
        if evader_starts is None:
            evader_starts = np.array([self._evader_start(row) for row in rows.tolist()])
        pursuer = self.pursuer_start if pursuer_starts is None else pursuer_starts
        if not self._started:
            self.game.reset(np.zeros((self.num_envs, 3)), MAX_PLAYS, np.broadcast_to(self.pursuer_start, (self.num_envs, 3)))
            self._started = True
        self.game.reset_games(rows, evader_starts, np.broadcast_to(pursuer, (rows.size, 3)))
        self._steps[rows] = 0
        self._ended[rows] = False
        self._returns[rows] = 0.0
        self._episode_start[rows] = time.perf_counter()

    def _reset_batch(self, seed, options) -> np.ndarray:
        """reset(): the games to restart (all, or options["reset_mask"]), seeded and started."""
        self._check_open("reset")
        if options is not None and not isinstance(options, dict):
            raise TypeError(f"options must be a dict (keys {list(RESET_OPTIONS) + ['reset_mask']}), "
                            f"got {type(options).__name__}")
        options = dict(options or {})
        b = self.num_envs
        mask = options.pop("reset_mask", None)
        if mask is None:
            rows = np.arange(b)
        else:
            mask = np.asarray(mask)
            if mask.shape != (b,) or mask.dtype != np.bool_ or not mask.any():
                raise ValueError(f"options['reset_mask'] must be a bool array of shape ({b},) with a True, "
                                 f"got {mask.dtype} {mask.shape}")
            if not self._started and not mask.all():
                raise ValueError("the first reset() starts every game: call it without reset_mask")
            rows = np.flatnonzero(mask)
        for row, single in zip(rows.tolist(), [self._seeds(seed)[r] for r in rows.tolist()]):
            if single is not None:
                self._random[row] = np.random.RandomState(single)
        starts = {key: options.get(key) for key in RESET_OPTIONS}        # this episode only; other keys ignored
        evader = None
        if starts["evader_start"] is not None:
            evader = _check_start("evader_start", starts["evader_start"], b)[rows]
        pursuer = None if starts["pursuer_start"] is None else _check_start("pursuer_start", starts["pursuer_start"], b)[rows]
        if evader is None and pursuer is not None and self.evader_start is None:
            # the random start is drawn around the configured pursuer start (as the single env does)
            evader = np.array([self._evader_start(row) for row in rows.tolist()])
        self._restart(rows, evader, pursuer)
        return rows

    # -- steps ---------------------------------------------------------------------------------
    def _check_actions(self, name: str, value, shape: tuple) -> np.ndarray:
        """The batch's actions as (shape) float64: exactly that shape, real and finite (the rows at fault named)."""
        return steering_action(name, value, shape, row_name="sub-environment")

    def _play(self, steering: np.ndarray) -> tuple:
        """One period of every game still in play (steering (B, 2) in rad, finite where it matters),
        the autoreset of the mode around it. Returns (stepped (B,) the games that played the step,
        terminated, truncated, captured, failed) of the step."""
        if self._closed:
            self._check_open("step")
        if not self._started:
            raise RuntimeError("step() before the first reset(): call reset() first")
        game = self.game
        restart = self._ended
        if self.autoreset_name == "disabled" and restart.any():
            rows = np.flatnonzero(restart)
            raise RuntimeError(f"step() on sub-environment(s) {rows[:8].tolist()} whose episode ended, with "
                               "autoreset_mode='disabled': reset them first, reset(options={'reset_mask': mask})")
        _before_period(restart, game.done, steering, self.limits)
        restart = restart.copy()
        game.advance_checked(steering)
        b = self.num_envs
        stepped, terminated, truncated, failed = (np.empty(b, dtype=bool) for _ in range(4))
        _after_period(self._ended, self._steps, self._step_limit, self._cycle_limit, game.captured, game.failed,
                      game.done, game.last_reward, self._returns, stepped, terminated, truncated, failed)
        if self.autoreset_name == "next_step" and restart.any():
            self._restart(np.flatnonzero(restart))
        return stepped, terminated, truncated, failed

    def _step_infos(self, stepped, terminated, failed) -> dict:
        """The single envs' step infos batched as SyncVectorEnv batches them: arrays and `_key` masks
        (False where a game was restarted instead of stepped; no keys when none stepped)."""
        if not stepped.any():
            return {}
        times = self._steps * self.control_timestep
        reasons = np.full(self.num_envs, None, dtype=object)
        reasons[stepped] = ""
        if failed.any():
            reasons[failed] = self.game.failure_reason[failed]
        infos = {"captured": terminated.copy(), "time": np.where(stepped, times, 0.0), "failed": failed.copy(),
                 "failure_reason": reasons}
        mask = stepped.copy()
        for key in list(infos):
            infos[f"_{key}"] = mask
        return infos

    def _episode_infos(self, infos: dict, ended: np.ndarray, returns: np.ndarray) -> None:
        """RecordEpisodeStatistics' infos["episode"] {"r", "l", "t"} and mask "_episode" for the
        episodes that ended in this step; returns (B,) or (B, 2) (both robots')."""
        if self.episode_statistics and ended.any():
            wall = np.round(time.perf_counter() - self._episode_start, 6)
            mask = ended if returns.ndim == 1 else ended[:, None]
            infos["episode"] = {"r": np.where(mask, returns, 0.0), "l": np.where(ended, self._steps, 0),
                                "t": np.where(ended, wall, 0.0)}
            infos["_episode"] = ended.copy()

    def _same_step(self, ended: np.ndarray, infos: dict, observations: np.ndarray) -> tuple[np.ndarray, dict]:
        """same_step autoreset: the ended games restart now; what ended goes to final_obs / final_info."""
        if self.autoreset_name != "same_step" or not ended.any():
            return observations, infos
        rows = np.flatnonzero(ended)
        final_obs = np.full(self.num_envs, None, dtype=object)
        for row in rows.tolist():
            final_obs[row] = observations[row].copy()
        final_info = {}
        for key in ("captured", "time", "failed", "failure_reason"):
            values = infos[key].copy()
            if values.dtype == object:
                values[~ended] = None
            else:
                values[~ended] = 0
            final_info[key], final_info[f"_{key}"] = values, ended.copy()
        self._restart(rows)
        kept = ~ended
        for key in ("captured", "time", "failed", "failure_reason"):      # the restarted games' reset info is {}
            if not kept.any():
                del infos[key], infos[f"_{key}"]
                continue
            infos[f"_{key}"] = infos[f"_{key}"] & kept
            if infos[key].dtype == object:
                infos[key][ended] = None
            else:
                infos[key][ended] = 0
        infos["final_obs"], infos["_final_obs"] = final_obs, ended.copy()
        infos["final_info"], infos["_final_info"] = final_info, ended.copy()
        return observations, infos

    # -- observations ----------------------------------------------------------------------------
    def _observations(self, role: int | None = None) -> np.ndarray:
        """(B, D) robot `role`'s observation vectors, or (B, 2, D) both robots' [pursuer, evader]
        (role None), as the single views make them: absolute (delta, delta_rate, distance, own
        pose, opponent position) or relative (delta, delta_rate, distance, opponent heading minus
        own, wrapped to [-pi, pi))."""
        if role is None:
            return np.stack([self._observations(0), self._observations(1)], axis=1)
        game = self.game
        poses = game.simulator.poses
        size = 4 if self.observation_kind == "relative" else 8
        out = np.empty((self.num_envs, size), dtype=self.dtype)
        out[:, 0], out[:, 1], out[:, 2] = game.delta[:, role], game.delta_rate[:, role], game.distance
        if size == 4:
            out[:, 3] = (poses[:, 1 - role, 2] - poses[:, role, 2] + math.pi) % (2 * math.pi) - math.pi
        else:
            out[:, 3:6], out[:, 6:8] = poses[:, role], poses[:, 1 - role, :2]
        return out

    def _single_spaces(self, role: str):
        low, high = observation_bounds(self.observation_kind)
        observation = spaces.Box(low.astype(self.dtype), high.astype(self.dtype), dtype=self.dtype)
        limit = 1.0 if self.normalize_actions else self.game_config.steer_limits[ROLES.index(role)]
        return observation, spaces.Box(-limit, limit, shape=(1,), dtype=self.dtype)

    def _state(self) -> np.ndarray:
        """(B, 11) each game's global state, as the PettingZoo view's state()."""
        game = self.game
        poses = game.simulator.poses
        out = np.empty((self.num_envs, 11))
        out[:, 0:3], out[:, 3:6] = poses[:, 0], poses[:, 1]
        out[:, 6], out[:, 7], out[:, 8], out[:, 9] = game.delta[:, 0], game.delta_rate[:, 0], game.delta[:, 1], game.delta_rate[:, 1]
        out[:, 10] = game.distance
        return out.astype(self.dtype, copy=False)

    # -- rendering -------------------------------------------------------------------------------
    def _check_render_envs(self, render_envs) -> tuple[int, ...]:
        try:
            rows = tuple(int(row) for row in np.atleast_1d(np.asarray(render_envs)))
        except (TypeError, ValueError):
            rows = ()
        if not rows or any(row < 0 or row >= self.num_envs for row in rows) or len(set(rows)) != len(rows):
            raise ConfigError(f"render_envs must be distinct sub-environment indices in [0, {self.num_envs}), "
                              f"got {render_envs!r}")
        return rows

    def render(self):
        """(H, W, 3) uint8: the game render_envs[0] alone, or a grid (up to 4 columns) of the games
        in `render_envs`; None without render_mode="rgb_array"."""
        self._check_open("render")
        if self.render_mode != "rgb_array":
            return None
        rows = self._check_render_envs(self.render_envs)
        if self._renderer is None:
            from .render import ChaseRenderer
            width, height = self._render_size
            model = getattr(self.game.simulator, "model", None)
            self._renderer = (ChaseRenderer(width=width, height=height, game=self.game_config, physics=self.physics_config)
                              if model is None else
                              ChaseRenderer(width=width, height=height, game=self.game_config, model=model))
        renderer, poses = self._renderer, self.game.simulator.poses
        frames = []
        for row in rows:
            renderer.set_poses(poses[row], self._steering[row])
            renderer._distance = None               # the follow camera fits each game afresh (no smoothing across games)
            frames.append(renderer.scene_frame(text=[f"env {row}   t = {self._steps[row] * self.control_timestep:5.1f} s"]))
        from .render import frame_grid
        return frame_grid(frames, columns=4)

    # -- closing ---------------------------------------------------------------------------------
    def _check_open(self, method: str) -> None:
        if self._closed:
            raise RuntimeError(f"{method}() was called after close(): this environment is closed; "
                               "make a new one to play again")

    def _close_batch(self) -> None:
        if not self._closed:
            self._closed = True
            renderer, self._renderer = self._renderer, None
            for resource in (renderer, self.game):       # what holds GL contexts and MuJoCo worlds
                if resource is not None:
                    resource.close()


class ChaseVectorEnv(_ChaseBatch, VectorEnv):
    """B chases of one BatchedGame as a Gymnasium VectorEnv: the learner steers `learner`'s robot
    in every game, the other robot is driven by `opponent` (one batched call per step). The
    options are the single Gymnasium view's (see the module's docstring for what it adds)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10, "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, learner: str = "pursuer", mode: str = "kinematic", opponent="classical",
                 render_mode: str | None = None, *, observation: str = "absolute", normalize_actions: bool = False,
                 dtype=np.float64, autoreset_mode="next_step", episode_statistics: bool = True, render_envs=(0,),
                 render_width: int = 640, render_height: int = 480, **options):
        if learner not in ROLES:
            raise ConfigError(f"learner must be one of {list(ROLES)}, got {learner!r}")
        self._setup_batch("ChaseVectorEnv", num_envs, mode, observation=observation, normalize_actions=normalize_actions,
                          dtype=dtype, autoreset_mode=autoreset_mode, episode_statistics=episode_statistics,
                          render_mode=render_mode, render_envs=render_envs, render_width=render_width,
                          render_height=render_height, options=dict(options))
        self.learner = learner
        self.role = ROLES.index(learner)
        self.opponent = resolve_opponent(opponent, 1 - self.role, self.game_config)
        self.limit = self.game_config.steer_limits[self.role]
        self.single_observation_space, self.single_action_space = self._single_spaces(learner)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.metadata = {**type(self).metadata, "render_fps": 1.0 / self.control_timestep,
                         "autoreset_mode": AUTORESET_MODES[self.autoreset_name]}

    def reset(self, *, seed: int | list | None = None, options: dict | None = None):
        """`seed`: None, an int (sub-environment i gets seed + i) or a list of B; `options`:
        {"evader_start", "pursuer_start"} ((3,) or (B, 3), this episode only) and "reset_mask"
        (B,) bool (restart only those games)."""
        self._reset_batch(seed, options)
        return self._observations(self.role), {}

    def step(self, actions):
        b = self.num_envs
        own = self._check_actions("actions", actions, (b, 1))
        steering = self._steering
        role = self.role
        steering[:, role] = own[:, 0] * self._scales[role] if self.normalize_actions else own[:, 0]
        game = self.game
        other = check_steering("opponent steering", self.opponent(game.observation()), b, ignore=game.done | self._ended)
        steering[:, 1 - role] = other
        stepped, terminated, truncated, failed = self._play(steering)
        rewards = np.where(stepped, game.last_reward[:, role], 0.0)
        ended = terminated | truncated
        infos = self._step_infos(stepped, terminated, failed)
        self._episode_infos(infos, ended, self._returns[:, role])
        observations = self._observations(role)
        observations, infos = self._same_step(ended, infos, observations)
        if self.autoreset_name == "same_step" and ended.any():
            observations = self._observations(role)
        return observations, rewards, terminated, truncated, infos

    def state(self) -> np.ndarray:
        """(B, 11) each game's global state (the PettingZoo view's state())."""
        self._check_open("state")
        return self._state()

    def close_extras(self, **kwargs) -> None:
        self._close_batch()


class MultiAgentChaseBatch(_ChaseBatch):
    """B chases with both robots learning, as arrays in the PettingZoo agents' order: observations
    (B, 2, D), actions (B, 2, 1) (or (B, 2)), rewards (B, 2); terminations and truncations (B,)
    per game (both robots' episodes end together). The options are the PettingZoo parallel view's
    (`max_cycles`, ...) and the vector env's (`autoreset_mode`, `episode_statistics`, ...);
    infos["episode"]["r"] is (B, 2)."""

    possible_agents = list(AGENT_NAMES)
    metadata = {"name": "pe_mujoco_chase_batch_v0", "render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, num_envs: int = 1, mode: str = "kinematic", render_mode: str | None = None, *,
                 max_cycles: int | None = None, observation: str = "absolute", normalize_actions: bool = False,
                 dtype=np.float64, autoreset_mode="next_step", episode_statistics: bool = True, render_envs=(0,),
                 render_width: int = 640, render_height: int = 480, **options):
        if max_cycles is not None:
            max_cycles = _check_count("max_cycles", max_cycles)
        self._setup_batch("MultiAgentChaseBatch", num_envs, mode, observation=observation,
                          normalize_actions=normalize_actions, dtype=dtype, autoreset_mode=autoreset_mode,
                          episode_statistics=episode_statistics, render_mode=render_mode, render_envs=render_envs,
                          render_width=render_width, render_height=render_height, options=dict(options))
        self.max_cycles = max_cycles
        if max_cycles is not None:
            self._cycle_limit = max_cycles
        self.agents = list(AGENT_NAMES)
        spaces = {agent: self._single_spaces(role) for agent, role in zip(AGENT_NAMES, ROLES)}
        self.observation_spaces = {agent: pair[0] for agent, pair in spaces.items()}
        self.action_spaces = {agent: pair[1] for agent, pair in spaces.items()}
        self.metadata = {**type(self).metadata, "render_fps": 1.0 / self.control_timestep,
                         "autoreset_mode": self.autoreset_name}

    def observation_space(self, agent: str):
        """One robot's observation space in one game (the PettingZoo view's)."""
        if agent not in AGENT_NAMES:
            raise KeyError(f"unknown agent {agent!r}; the agents are {list(AGENT_NAMES)}")
        return self.observation_spaces[agent]

    def action_space(self, agent: str):
        if agent not in AGENT_NAMES:
            raise KeyError(f"unknown agent {agent!r}; the agents are {list(AGENT_NAMES)}")
        return self.action_spaces[agent]

    def reset(self, seed: int | list | None = None, options: dict | None = None):
        """As ChaseVectorEnv.reset: observations (B, 2, D) and infos {}."""
        self._reset_batch(seed, options)
        return self._observations(), {}

    def step(self, actions):
        """actions (B, 2, 1) or (B, 2): [pursuer, evader] steering of each game (in [-1, 1] with
        normalize_actions). Returns observations (B, 2, D), rewards (B, 2), terminations (B,),
        truncations (B,), infos (arrays (B,) with `_key` masks)."""
        b = self.num_envs
        shape = (b, 2, 1) if np.ndim(actions) == 3 else (b, 2)          # the documented two layouts
        both = self._check_actions("actions", actions, shape).reshape(b, 2)
        steering = self._steering
        if self.normalize_actions:
            np.multiply(both, self._scales, out=steering)
        else:
            steering[:] = both
        stepped, terminated, truncated, failed = self._play(steering)
        rewards = np.where(stepped[:, None], self.game.last_reward, 0.0)
        ended = terminated | truncated
        infos = self._step_infos(stepped, terminated, failed)
        self._episode_infos(infos, ended, self._returns)
        observations = self._observations()
        observations, infos = self._same_step(ended, infos, observations)
        if self.autoreset_name == "same_step" and ended.any():
            observations = self._observations()
        return observations, rewards, terminated, truncated, infos

    def state(self) -> np.ndarray:
        self._check_open("state")
        return self._state()

    def close(self) -> None:
        self._close_batch()

