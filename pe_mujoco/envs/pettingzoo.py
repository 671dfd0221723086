"""PettingZoo view of the chase: ``parallel_env(mode=..., render_mode=None|"rgb_array", **task options)``.

Agents "pursuer" and "evader" act at once every control period; rewards by eq. (8);
`terminations` at capture, `truncations` at the time limit (or a physics failure).
Install with ``pip install "pe-mujoco[pettingzoo]"``.
"""
from __future__ import annotations

import functools

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from .chase import load as load_chase
from .adapters import RenderedChase, check_action, flatten, observation_bounds, seed_task
from ..core.config import ROLES


class ChaseParallelEnv(RenderedChase, ParallelEnv):
    metadata = {"name": "pe_mujoco_chase_v0", "render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, mode: str = "kinematic", render_mode: str | None = None, *, render_width: int = 640,
                 render_height: int = 480, **task_options):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.env = load_chase(mode=mode, **task_options)
        self.mode, self.render_mode = mode, render_mode
        self.possible_agents = list(ROLES)
        self.agents = []
        self._limits = dict(zip(ROLES, self.env.task.game_config.steer_limits))
        self._renderer = None
        self._render_size = (render_width, render_height)
        self._observations = None

    @functools.lru_cache(maxsize=None)
    def observation_space(self, agent):
        low, high = observation_bounds()
        return spaces.Box(low, high, dtype=np.float64)

    @functools.lru_cache(maxsize=None)
    def action_space(self, agent):
        limit = self._limits[agent]
        return spaces.Box(-limit, limit, shape=(1,), dtype=np.float64)

    def reset(self, seed: int | None = None, options: dict | None = None):
        seed_task(self.env, seed)
        step = self.env.reset()
        self.agents = list(self.possible_agents)
        observations = {agent: flatten(obs) for agent, obs in zip(ROLES, step.observation)}
        return observations, {agent: {} for agent in self.agents}

    def step(self, actions: dict):
        if not self.agents:
            raise RuntimeError("the episode is over: call reset()")
        missing = set(self.agents) - set(actions)
        if missing:
            raise ValueError(f"actions must name every live agent, missing {sorted(missing)}")
        step = self.env.step([check_action(agent, actions[agent]) for agent in ROLES])
        observations = {agent: flatten(obs) for agent, obs in zip(ROLES, step.observation)}
        rewards = dict(zip(ROLES, (float(r) for r in step.reward)))
        over = step.last()
        captured = over and step.discount == 0.0
        terminations = {agent: bool(captured) for agent in ROLES}
        truncations = {agent: bool(over and not captured) for agent in ROLES}
        infos = {agent: {"captured": bool(captured), "time": float(self.env.physics.data.time)} for agent in ROLES}
        if over:
            self.agents = []
        return observations, rewards, terminations, truncations, infos


def parallel_env(mode: str = "kinematic", render_mode: str | None = None, **task_options) -> ChaseParallelEnv:
    return ChaseParallelEnv(mode=mode, render_mode=render_mode, **task_options)
