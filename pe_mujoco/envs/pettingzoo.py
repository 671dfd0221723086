"""PettingZoo view of the chase, in PettingZoo's module conventions:

    from pe_mujoco import pettingzoo as chase
    env = chase.parallel_env(mode="physics", max_cycles=600)   # both robots act at once
    env = chase.env(mode="kinematic")                          # AEC (agent by agent), order-enforced
    env = chase.raw_env(...)                                   # AEC without the order-enforcing wrapper

Agents "pursuer" and "evader" act at once every control period; rewards by eq. (8);
`terminations` at capture, `truncations` at the time limit, at `max_cycles` steps or at a
physics failure. Options for learners: `normalize_actions=True` (both act in [-1, 1], scaled to
each robot's steering limit), `observation="relative"` (egocentric: delta, delta_rate, distance,
relative heading), `dtype=np.float32`. `state()` is the global state for centralised critics.
Install with ``pip install "pe-mujoco[pettingzoo]"``.
"""
from __future__ import annotations

import numpy as np
from pettingzoo import ParallelEnv
from pettingzoo.utils import conversions, wrappers

from ..core.config import ROLES
from .adapters import ChaseAdapter

ENV_KEYWORDS = ("mode", "render_mode", "max_cycles", "observation", "normalize_actions", "dtype",
                "render_width", "render_height")


class ChaseParallelEnv(ChaseAdapter, ParallelEnv):
    metadata = {"name": "pe_mujoco_chase_v0", "render_modes": ["human", "rgb_array"], "render_fps": 10,
                "is_parallelizable": True}

    def __init__(self, mode: str = "kinematic", render_mode: str | None = None, *, max_cycles: int | None = None,
                 observation: str = "absolute", normalize_actions: bool = False, dtype=np.float64,
                 render_width: int = 640, render_height: int = 480, **task_options):
        if max_cycles is not None and (not isinstance(max_cycles, (int, np.integer)) or isinstance(max_cycles, bool)
                                       or max_cycles < 1):
            raise ValueError(f"max_cycles must be None or an integer >= 1, got {max_cycles!r}")
        self._setup("parallel_env", mode, render_mode, observation=observation, normalize_actions=normalize_actions,
                    dtype=dtype, render_width=render_width, render_height=render_height, task_options=task_options,
                    extra_keywords=ENV_KEYWORDS)
        self.max_cycles = None if max_cycles is None else int(max_cycles)
        self.possible_agents = list(ROLES)
        self.agents = []
        self.cycles = 0
        self.observation_spaces = {agent: self._make_observation_space() for agent in ROLES}
        self.action_spaces = {agent: self._make_action_space(agent) for agent in ROLES}
        self.state_space = self._make_state_space()

    def _check_agent(self, agent) -> None:
        if agent not in self.possible_agents:
            raise KeyError(f"unknown agent {agent!r}; the agents are {self.possible_agents}")

    def observation_space(self, agent):
        self._check_agent(agent)
        return self.observation_spaces[agent]

    def action_space(self, agent):
        self._check_agent(agent)
        return self.action_spaces[agent]

    def state(self) -> np.ndarray:
        """[pursuer x, y, theta, evader x, y, theta, delta_p, delta_rate_p, delta_e, delta_rate_e, distance]."""
        self._check_open("state")
        return self._state()

    def reset(self, seed: int | None = None, options: dict | None = None):
        """`options`: {"evader_start": (x, y, theta), "pursuer_start": (x, y, theta)} for this episode."""
        self._check_open("reset")
        step = self._reset_task(seed, options)
        self.agents = list(self.possible_agents)
        self.cycles = 0
        observations = {agent: self._observe(step.observation, i) for i, agent in enumerate(ROLES)}
        if self.render_mode == "human":
            self._show()
        return observations, {agent: {} for agent in self.agents}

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
        step = self.env.step([self._steering(agent, actions[agent]) for agent in ROLES])
        self.cycles += 1
        observations = {agent: self._observe(step.observation, i) for i, agent in enumerate(ROLES)}
        rewards = dict(zip(ROLES, (float(r) for r in step.reward)))
        over = step.last()
        captured = bool(over and step.discount == 0.0)
        truncated = (over and not captured) or (self.max_cycles is not None and self.cycles >= self.max_cycles)
        terminations = {agent: captured for agent in ROLES}
        truncations = {agent: bool(truncated and not captured) for agent in ROLES}
        infos = {agent: {"captured": captured, "time": float(self.env.physics.data.time), **self._failure_info()}
                 for agent in ROLES}
        if captured or truncated:
            self.agents = []
        if self.render_mode == "human":
            self._show()
        return observations, rewards, terminations, truncations, infos


def parallel_env(mode: str = "kinematic", render_mode: str | None = None, **options) -> ChaseParallelEnv:
    """The chase as a PettingZoo ParallelEnv (see the module's docstring for the options)."""
    return ChaseParallelEnv(mode=mode, render_mode=render_mode, **options)


def raw_env(mode: str = "kinematic", render_mode: str | None = None, **options):
    """The chase as a PettingZoo AEC env (pursuer, then evader, each period), without wrappers."""
    return conversions.parallel_to_aec_wrapper(parallel_env(mode=mode, render_mode=render_mode, **options))


def env(mode: str = "kinematic", render_mode: str | None = None, **options):
    """The chase as a PettingZoo AEC env, wrapped in PettingZoo's OrderEnforcingWrapper."""
    return wrappers.OrderEnforcingWrapper(raw_env(mode=mode, render_mode=render_mode, **options))
