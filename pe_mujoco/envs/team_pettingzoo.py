"""PettingZoo view of a team chase: n pursuers against m evaders.

    from pe_mujoco import pettingzoo as chase
    env = chase.parallel_env(pursuers=3, evaders=1, mode="physics", max_cycles=600)
    env = chase.env(pursuers=2, evaders=2)                      # AEC, PettingZoo's own conversion

The agents are ``pursuer_0 ... pursuer_{n-1}`` and ``evader_0 ... evader_{m-1}`` whenever team sizes
are given, 1v1 included (``parallel_env(pursuers=1, evaders=1)``), so that code written for one
size runs on another. (``parallel_env()`` without team sizes is the 1v1 env, with the same agent
names "pursuer_0" and "evader_0".)

Each agent observes (`observation="absolute"`) its delta, delta_rate and distance toward its
assigned opponent, its pose, the opponent's position and its own in-game flag (9 values), then
every other robot in index order as (x, y) in its own frame, heading relative to its own and an
in-game flag (4 each): 9 + 4 (n + m - 1) values, the same all game long. `observation="relative"`
drops the absolute pose and the opponent's position (4 + 4 (n + m - 1)). A captured evader is
terminated and leaves `agents`; the others play on. The game's end (game.end) terminates every
agent; the time limit, `max_cycles` and a physics failure truncate them. `state()`: every robot's
pose, delta, delta_rate and distance, then each evader's in-game flag (6 (n + m) + m values).
"""
from __future__ import annotations

import numpy as np
from pettingzoo import ParallelEnv

from ..core.config import ConfigError
from .adapters import AgentSpaces, ChaseAdapter, action_value, check_view_options
from .chase import check_keywords, task_option_names
from .team_chase import egocentric_others, load_team

ENV_KEYWORDS = ("mode", "render_mode", "max_cycles", "observation", "normalize_actions", "dtype",
                "render_width", "render_height", "pursuers", "evaders")
RESET_OPTIONS = ("starts",)


class TeamParallelEnv(AgentSpaces, ChaseAdapter, ParallelEnv):
    metadata = {"name": "pe_mujoco_team_chase_v0", "render_modes": ["human", "rgb_array"], "render_fps": 10,
                "is_parallelizable": True}

    def __init__(self, pursuers: int = 2, evaders: int = 1, mode: str = "kinematic", render_mode: str | None = None, *,
                 max_cycles: int | None = None, observation: str = "absolute", normalize_actions: bool = False,
                 dtype=np.float64, render_width: int = 640, render_height: int = 480, **task_options):
        if max_cycles is not None and (not isinstance(max_cycles, (int, np.integer)) or isinstance(max_cycles, bool)
                                       or max_cycles < 1):
            raise ValueError(f"max_cycles must be None or an integer >= 1, got {max_cycles!r}")
        check_keywords("parallel_env", task_options, [*task_option_names(), *ENV_KEYWORDS])
        if render_mode not in (None, "human", "rgb_array"):
            raise ValueError(f"render_mode must be None, 'human' or 'rgb_array', got {render_mode!r}")
        for name, value in (("pursuers", pursuers), ("evaders", evaders)):
            if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < 1:
                raise ConfigError(f"{name} must be an integer >= 1, got {value!r}")
        self.dtype = check_view_options(observation, normalize_actions, dtype)
        self.env = load_team(mode, pursuers=int(pursuers), evaders=int(evaders), **task_options)     # 1 and 1 too
        task = self.env.task
        self.mode, self.render_mode = mode, render_mode
        self.observation_kind, self.normalize_actions = observation, bool(normalize_actions)
        self.metadata = {**type(self).metadata, "render_fps": 1.0 / self.env.control_timestep()}
        self._render_size = (render_width, render_height)
        self._closed = False
        self._period = task.game_config.control_period
        self.max_cycles = None if max_cycles is None else int(max_cycles)
        self.pursuers, self.evaders = int(pursuers), int(evaders)
        self.possible_agents = list(task.names)
        self.agents = []
        self.cycles = 0
        self.limits = dict(zip(self.possible_agents, task._limits.tolist()))
        self._scales = {agent: (limit if self.normalize_actions else None) for agent, limit in self.limits.items()}
        from gymnasium import spaces
        robots = len(self.possible_agents)
        own = 9 if observation == "absolute" else 4
        size = own + 4 * (robots - 1)
        low, high = np.full(size, -np.inf), np.full(size, np.inf)
        low[0], high[0], low[2] = -np.pi, np.pi, 0.0
        flag = own - 1
        low[flag], high[flag] = 0.0, 1.0
        for k in range(robots - 1):
            base = own + 4 * k
            low[base + 2], high[base + 2] = -np.pi, np.pi
            low[base + 3], high[base + 3] = 0.0, 1.0
        self.observation_spaces = {agent: spaces.Box(low.astype(self.dtype), high.astype(self.dtype), dtype=self.dtype)
                                   for agent in self.possible_agents}
        self.action_spaces = {agent: spaces.Box(-(1.0 if self.normalize_actions else limit),
                                                1.0 if self.normalize_actions else limit, shape=(1,), dtype=self.dtype)
                              for agent, limit in self.limits.items()}
        state_size = 6 * robots + self.evaders
        self.state_space = spaces.Box(np.full(state_size, -np.inf, dtype=self.dtype),
                                      np.full(state_size, np.inf, dtype=self.dtype), dtype=self.dtype)

    # -- observations --------------------------------------------------------------------------
    def _in_game(self) -> np.ndarray:
        game = self.env.task.game
        return np.concatenate([np.ones(self.pursuers, bool), game.alive[0]])

    def _observation(self, robot: int, in_game: np.ndarray) -> np.ndarray:
        game, n = self.env.task.game, self.pursuers
        poses = game.simulator.poses[0]
        head = [game.delta[0, robot], game.delta_rate[0, robot], game.distance[0, robot]]
        if self.observation_kind == "absolute":
            opponent = game.target[0, robot] + (n if robot < n else 0)
            head += [*poses[robot], *(poses[opponent, :2] if in_game[robot] else (0.0, 0.0))]
        head.append(float(in_game[robot]))
        return np.concatenate([head, egocentric_others(poses, in_game, robot).ravel()]).astype(self.dtype)

    def _observations(self) -> dict:
        in_game = self._in_game()
        return {agent: self._observation(r, in_game) for r, agent in enumerate(self.possible_agents)}

    def state(self) -> np.ndarray:
        """Every robot's pose (3), delta, delta_rate and distance, robot by robot, then each evader's flag."""
        self._check_open("state")
        game = self.env.task.game
        per_robot = np.concatenate([game.simulator.poses[0], game.delta[0, :, None], game.delta_rate[0, :, None],
                                    game.distance[0, :, None]], axis=1)
        return np.concatenate([per_robot.ravel(), game.alive[0].astype(float)]).astype(self.dtype)

    # -- episodes ------------------------------------------------------------------------------
    def reset(self, seed: int | None = None, options: dict | None = None):
        """`options`: {"starts": poses (n + m, 3) [pursuers..., evaders...]} for this episode."""
        self._check_open("reset")
        if options is not None and not isinstance(options, dict):
            raise TypeError(f"options must be a dict (keys {list(RESET_OPTIONS)}), got {type(options).__name__}")
        task = self.env.task
        if seed is not None:
            task.seed(seed)
        starts = (options or {}).get("starts")
        if starts is not None:
            starts = task.game.start_poses(starts, count=1)
            task.episode_starts = starts
            try:
                self.env.reset()
            finally:
                task.episode_starts = None
        else:
            self.env.reset()
        self.agents = list(self.possible_agents)
        self.cycles = 0
        if self.render_mode == "human":
            self._show()
        return self._observations(), {agent: {} for agent in self.agents}

    def step(self, actions: dict):
        self._check_open("step")
        if not self.agents:
            raise RuntimeError("step() after the episode ended: call reset() first")
        if not isinstance(actions, dict):
            raise TypeError(f"actions must be a dict {{agent: action}} for agents {self.agents}, got {type(actions).__name__}")
        unknown = [agent for agent in actions if agent not in self.possible_agents]
        if unknown:
            raise ValueError(f"actions name unknown agent(s) {unknown}; the agents are {self.possible_agents}")
        missing = [agent for agent in self.agents if agent not in actions]
        if missing:
            raise ValueError(f"actions must name every live agent {self.agents}, missing {missing}")
        steering = []
        for agent in self.possible_agents:
            if agent in self.agents:
                value = action_value(agent, actions[agent])
                scale = self._scales[agent]
                steering.append(value if scale is None else value * scale)
            else:
                steering.append(0.0)                     # a captured evader stands still
        was_alive = self._in_game()
        reward, discount = self.env.advance(steering)
        self.cycles += 1
        in_game = self._in_game()
        over = discount == 0.0
        truncated = (discount is not None and not over) or (self.max_cycles is not None and self.cycles >= self.max_cycles)
        live = list(self.agents)
        observations = {agent: self._observation(self.possible_agents.index(agent), in_game) for agent in live}
        rewards = {agent: float(reward[self.possible_agents.index(agent)]) for agent in live}
        terminations, truncations, infos = {}, {}, {}
        base = {"time": float(self.env.task.game.game_plays[0] * self._period), **self._failure_info()}
        for agent in live:
            r = self.possible_agents.index(agent)
            caught = bool(was_alive[r] and not in_game[r])
            terminations[agent] = over or caught
            truncations[agent] = truncated and not terminations[agent]
            infos[agent] = {**base, "captured": caught}
        self.agents = [agent for agent in live if not (terminations[agent] or truncations[agent])]
        if self.render_mode == "human":
            self._show()
        return observations, rewards, terminations, truncations, infos
