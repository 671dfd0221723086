"""Gymnasium single-agent views of the chase, registered on import:

    import gymnasium as gym
    import pe_mujoco.gym  # noqa: F401
    env = gym.make("pe_mujoco/PursuerChase-v0", mode="physics")   # the learner steers the pursuer
    env = gym.make("pe_mujoco/EvaderChase-v0", opponent="runs/paper/policies/qlbgfc_pursuer.json")

The other robot is driven by `opponent`: "classical" (default), "sharp-turn" (evader), a saved
policy file, or any pe_mujoco policy object. The learners' options of the PettingZoo view apply
(`normalize_actions`, `observation="relative"`, `dtype`), and `render_mode` is None, "rgb_array"
or "human" (MuJoCo's viewer). After termination or truncation, `step` raises until `reset`.
Install with ``pip install "pe-mujoco[gym]"``.
"""
from __future__ import annotations

import gymnasium
import numpy as np

from ..core.config import PURSUER, ROLES
from .adapters import ChaseAdapter, resolve_opponent

ENV_KEYWORDS = ("learner", "mode", "opponent", "render_mode", "observation", "normalize_actions", "dtype",
                "render_width", "render_height")


class ChaseEnv(ChaseAdapter, gymnasium.Env):
    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 10}

    def __init__(self, learner: str = "pursuer", mode: str = "kinematic", opponent="classical",
                 render_mode: str | None = None, *, observation: str = "absolute", normalize_actions: bool = False,
                 dtype=np.float64, render_width: int = 640, render_height: int = 480, **task_options):
        if learner not in ROLES:
            raise ValueError(f"learner must be one of {list(ROLES)}, got {learner!r}")
        self._setup("ChaseEnv", mode, render_mode, observation=observation, normalize_actions=normalize_actions,
                    dtype=dtype, render_width=render_width, render_height=render_height, task_options=task_options,
                    extra_keywords=ENV_KEYWORDS)
        self.learner = learner
        self.role = ROLES.index(learner)
        game = self.env.task.game_config
        self.opponent = resolve_opponent(opponent, 1 - self.role, game)
        self.limit = game.steer_limits[self.role]
        self.observation_space = self._make_observation_space()
        self.action_space = self._make_action_space(learner)
        self._over = True            # until the first reset

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """`options`: {"evader_start": (x, y, theta), "pursuer_start": (x, y, theta)} for this episode."""
        self._check_open("reset")
        super().reset(seed=seed)
        self._reset_task(seed, options)
        self._over = False
        if self.render_mode == "human":
            self._show()
        return self._observations()[self.role], {}

    def step(self, action):
        if self._closed:
            self._check_open("step")
        if self._over:
            raise RuntimeError("step() after the episode ended (terminated or truncated) or before the first "
                               "reset(): call reset() first")
        own = self._steering_value(self.learner, action)
        env = self.env
        other = np.asarray(self.opponent(env.task.game.observation()), dtype=np.float64).reshape(1)
        reward, discount = env.advance([own, other] if self.role == PURSUER else [other, own])
        captured = discount == 0.0                         # None while the episode goes on
        truncated = discount is not None and not captured
        self._over = captured or truncated
        info = {"captured": captured, "time": self._time(), **self._failure_info()}
        if self.render_mode == "human":
            self._show()
        return self._observations()[self.role], reward[self.role], captured, truncated, info


class TeamChaseEnv(gymnasium.Env):
    """One robot of a team game learns (`learner`, e.g. "pursuer_0" or "evader_1"); every other
    robot is driven by a policy of its role: `teammates` for the learner's own team, `opponent`
    for the other ("classical", "sharp-turn" for evaders, a saved policy file, or a policy
    object), each toward its assigned opponent (:class:`~pe_mujoco.control.teams.TeamPlayers`).

    Observations are the team PettingZoo view's (:mod:`pe_mujoco.envs.team_pettingzoo`): the
    learner's delta, delta_rate and distance toward its assigned opponent, ..., and every other
    robot in its own frame. The episode terminates when the game ends or the learning evader is
    captured; the time limit and a physics failure truncate it.

        env = gymnasium.make("pe_mujoco/TeamChase-v0", pursuers=3, evaders=1, learner="pursuer_0", mode="physics")
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 10}

    def __init__(self, learner: str = "pursuer_0", pursuers: int = 2, evaders: int = 1, mode: str = "kinematic",
                 opponent="classical", teammates="classical", render_mode: str | None = None, *,
                 observation: str = "absolute", normalize_actions: bool = False, dtype=np.float64, **task_options):
        from .team_pettingzoo import TeamParallelEnv
        self.team = TeamParallelEnv(pursuers, evaders, mode, render_mode, observation=observation, dtype=dtype,
                                    **task_options)
        if learner not in self.team.possible_agents:
            raise ValueError(f"learner must be one of {self.team.possible_agents}, got {learner!r}")
        from ..control.teams import TeamPlayers
        game = self.team.env.task.game_config
        self.learner, self.render_mode, self.mode = learner, render_mode, mode
        self.index = self.team.possible_agents.index(learner)
        own_role = PURSUER if self.index < pursuers else 1 - PURSUER
        others = {own_role: resolve_opponent(teammates, own_role, game),
                  1 - own_role: resolve_opponent(opponent, 1 - own_role, game)}
        self.players = TeamPlayers(game, others[PURSUER], others[1 - PURSUER])
        self.limit = self.team.limits[learner]
        self.normalize_actions = bool(normalize_actions)
        self.observation_space = self.team.observation_space(learner)
        limit = 1.0 if self.normalize_actions else self.limit
        self.action_space = gymnasium.spaces.Box(-limit, limit, shape=(1,), dtype=self.team.dtype)
        self.metadata = {**type(self).metadata, "render_fps": self.team.metadata["render_fps"]}
        self._over = True

    @property
    def env(self):
        """The dm_control team environment underneath."""
        return self.team.env

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """`options`: {"starts": poses (n + m, 3)} for this episode."""
        super().reset(seed=seed)
        observations, _ = self.team.reset(seed=seed, options=options)
        self._over = False
        return observations[self.learner], {}

    def step(self, action):
        if self._over:
            raise RuntimeError("step() after the episode ended (terminated or truncated) or before the first "
                               "reset(): call reset() first")
        from .adapters import action_value
        own = action_value(self.learner, action) * (self.limit if self.normalize_actions else 1.0)
        steering = self.players(self.team.env.task.game.observation())[0]
        steering[self.index] = own
        actions = {agent: np.array([steering[r]]) for r, agent in enumerate(self.team.possible_agents)
                   if agent in self.team.agents}
        observations, rewards, terminations, truncations, infos = self.team.step(actions)
        terminated, truncated = terminations[self.learner], truncations[self.learner]
        self._over = terminated or truncated or not self.team.agents
        if not self.team.agents and not (terminated or truncated):       # the game ended without the learner's say
            terminated = True
        return observations[self.learner], rewards[self.learner], terminated, truncated, infos[self.learner]

    def render(self):
        return self.team.render()

    def close(self):
        self.team.close()


def _register() -> None:
    for name, learner in (("PursuerChase-v0", "pursuer"), ("EvaderChase-v0", "evader")):
        env_id = f"pe_mujoco/{name}"
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point="pe_mujoco.gym:ChaseEnv", kwargs={"learner": learner},
                               vector_entry_point="pe_mujoco.vector:ChaseVectorEnv")
    if "pe_mujoco/TeamChase-v0" not in gymnasium.registry:
        gymnasium.register(id="pe_mujoco/TeamChase-v0", entry_point="pe_mujoco.gym:TeamChaseEnv")


_register()
