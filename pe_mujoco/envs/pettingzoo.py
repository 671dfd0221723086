"""PettingZoo view of the chase, in PettingZoo's module conventions:

    from pe_mujoco import pettingzoo as chase
    env = chase.parallel_env(mode="physics", max_cycles=600)   # both robots act at once
    env = chase.env(mode="kinematic")                          # AEC (agent by agent), order-enforced
    env = chase.raw_env(...)                                   # AEC without the order-enforcing wrapper

Agents "pursuer_0" and "evader_0" (the team envs' names at one a side) act at once every control
period; rewards by eq. (8); `terminations` at capture, `truncations` at the time limit, at
`max_cycles` steps or at a physics failure. Options for learners: `normalize_actions=True` (both
act in [-1, 1], scaled to each robot's steering limit), `observation="relative"` (egocentric:
delta, delta_rate, distance, relative heading), `dtype=np.float32`. `state()` is the global state
for centralised critics.
Install with ``pip install "pe-mujoco[pettingzoo]"``.
"""
from __future__ import annotations

import numpy as np
from pettingzoo import ParallelEnv
from pettingzoo.utils import conversions, wrappers

from .adapters import AGENT_NAMES, AGENT_ROLES, EVADER_NAME, PURSUER_NAME, AgentSpaces, ChaseAdapter, action_value

_BOTH = frozenset(AGENT_NAMES)

ENV_KEYWORDS = ("mode", "render_mode", "max_cycles", "observation", "normalize_actions", "dtype",
                "render_width", "render_height")


class ChaseParallelEnv(AgentSpaces, ChaseAdapter, ParallelEnv):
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
        self.possible_agents = list(AGENT_NAMES)
        self.agents = []
        self.cycles = 0
        self.observation_spaces = {agent: self._make_observation_space() for agent in AGENT_NAMES}
        self.action_spaces = {agent: self._make_action_space(AGENT_ROLES[agent]) for agent in AGENT_NAMES}
        self.state_space = self._make_state_space()

    def state(self) -> np.ndarray:
        """[pursuer x, y, theta, evader x, y, theta, delta_p, delta_rate_p, delta_e, delta_rate_e, distance]."""
        self._check_open("state")
        return self._state()

    def reset(self, seed: int | None = None, options: dict | None = None):
        """`options`: {"evader_start": (x, y, theta), "pursuer_start": (x, y, theta)} for this episode."""
        self._check_open("reset")
        self._reset_task(seed, options)
        self.agents = list(self.possible_agents)
        self.cycles = 0
        pursuer, evader = self._observations()
        if self.render_mode == "human":
            self._show()
        return {PURSUER_NAME: pursuer, EVADER_NAME: evader}, {agent: {} for agent in self.agents}

    def step(self, actions: dict):
        if self._closed:
            self._check_open("step")
        if not self.agents:
            raise RuntimeError("step() after the episode ended: call reset() first")
        if not isinstance(actions, dict):
            raise TypeError(f"actions must be a dict {{agent: action}} for agents {self.agents}, got {type(actions).__name__}")
        if actions.keys() != _BOTH:                     # name what is wrong
            unknown = [agent for agent in actions if agent not in self.possible_agents]
            if unknown:
                raise ValueError(f"actions name unknown agent(s) {unknown}; the agents are {self.possible_agents}")
            missing = [agent for agent in self.agents if agent not in actions]
            if missing:
                raise ValueError(f"actions must name every live agent {self.agents}, missing {missing}")
        pursuer = self._steering_value("pursuer", actions[PURSUER_NAME])      # role names: scales and messages
        evader = self._steering_value("evader", actions[EVADER_NAME])
        reward, discount = self.env.advance([pursuer, evader])
        self.cycles += 1
        observation_p, observation_e = self._observations()
        captured = discount == 0.0                         # None while the episode goes on
        truncated = (discount is not None and not captured) or (self.max_cycles is not None and self.cycles >= self.max_cycles)
        cut = truncated and not captured
        info = {"captured": captured, "time": self._time(), **self._failure_info()}
        if captured or truncated:
            self.agents = []
        if self.render_mode == "human":
            self._show()
        return ({PURSUER_NAME: observation_p, EVADER_NAME: observation_e},
                {PURSUER_NAME: reward[0], EVADER_NAME: reward[1]},
                {PURSUER_NAME: captured, EVADER_NAME: captured},
                {PURSUER_NAME: cut, EVADER_NAME: cut},
                {PURSUER_NAME: info, EVADER_NAME: dict(info)})


class ChaseAECEnv(conversions.parallel_to_aec_wrapper):
    """PettingZoo's parallel_to_aec_wrapper around the chase's ParallelEnv, with a step written
    for its two agents that always finish together (pursuer_0 acts, then evader_0, then the period
    is played): the same agents, order, rewards, terminations, truncations, infos and dead steps
    as the generic wrapper's, without its per-step copies and agent bookkeeping."""

    def step(self, action):
        agent = self.agent_selection
        if self.terminations[agent] or self.truncations[agent]:
            super().step(action)                         # a dead step: the generic wrapper's
            return
        if agent != EVADER_NAME:
            action_value(AGENT_ROLES[agent], action)      # refused on its own turn, before anything changes
        self._actions[agent] = action
        if agent != EVADER_NAME:                          # the pursuer acts first: rewards clear, the evader is next
            self._clear_rewards()
            self.agent_selection = EVADER_NAME
            return
        observations, rewards, terminations, truncations, infos = self.env.step(self._actions)
        self._observations, self.terminations, self.truncations, self.infos = observations, terminations, truncations, infos
        self.rewards, self._cumulative_rewards = rewards, dict(rewards)
        if self.env.agents:
            self.agents = list(self.env.agents)
            self.agent_selection = PURSUER_NAME
        else:                                             # over: the generic wrapper lists the agents sorted by name
            self.agents = sorted(observations, key=str)    # and leaves the selection at the evader, who played last
            self._deads_step_first()


class ChaseOrderEnforcingWrapper(wrappers.OrderEnforcingWrapper):
    """PettingZoo's OrderEnforcingWrapper, its checks and messages, with a step that reads the
    wrapped env's agents directly (not through the wrapper's attribute forwarding)."""

    def step(self, action) -> None:
        if self._has_reset and self.env.agents:
            self._has_updated = True
            self.env.step(action)
        else:                                            # the generic wrapper's error or warning
            super().step(action)

    def __str__(self) -> str:
        return str(self.env) if hasattr(self, "metadata") else repr(self)


def parallel_env(mode: str = "kinematic", render_mode: str | None = None, **options):
    """The chase as a PettingZoo ParallelEnv, agents pursuer_0 and evader_0 (see the module's
    docstring for the options). With `pursuers` or `evaders` (team sizes, 1 and 1 included) it is
    the team chase (:class:`~pe_mujoco.envs.team_pettingzoo.TeamParallelEnv`: agents pursuer_0 ...,
    evader_0 ..., the same names at 1v1)."""
    if "pursuers" in options or "evaders" in options:
        from .team_pettingzoo import TeamParallelEnv
        return TeamParallelEnv(mode=mode, render_mode=render_mode, **options)
    return ChaseParallelEnv(mode=mode, render_mode=render_mode, **options)


def raw_env(mode: str = "kinematic", render_mode: str | None = None, **options):
    """The chase as a PettingZoo AEC env (pursuer_0, then evader_0, each period; a team's agents in
    their order, by PettingZoo's own conversion), without wrappers."""
    parallel = parallel_env(mode=mode, render_mode=render_mode, **options)
    if not isinstance(parallel, ChaseParallelEnv):
        return conversions.parallel_to_aec_wrapper(parallel)
    return ChaseAECEnv(parallel)


def env(mode: str = "kinematic", render_mode: str | None = None, **options):
    """The chase as a PettingZoo AEC env, wrapped in PettingZoo's OrderEnforcingWrapper."""
    return ChaseOrderEnforcingWrapper(raw_env(mode=mode, render_mode=render_mode, **options))
