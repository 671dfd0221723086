"""The single-agent dm_control view of the chase: one robot learns, the other follows a policy.

    from pe_mujoco import suite
    env = suite.load(mode="physics", agent="pursuer", opponent="sharp-turn")
    env.action_spec()        # one BoundedArray (1,): the agent's steering in rad
    env.observation_spec()   # a dict: delta, delta_rate, distance, pose, opponent_position

An ordinary `dm_env.Environment`, so dm_control's wrappers (pixels, action_noise, action_scale)
and agents written for the suite work on it. The opponent is "classical", "sharp-turn" (evader),
a saved policy file or a pe_mujoco policy object (``policy(observation) -> steering (1,)``).
"""
from __future__ import annotations

import dm_env
import numpy as np
from dm_env import specs

from ..core.config import PURSUER, ROLES
from ..core.game import steering_action
from .adapters import resolve_opponent
from .chase import load as load_chase


class SingleAgentChase(dm_env.Environment):
    """`agent` steers; the wrapped two-agent environment's other robot is driven by `opponent`."""

    def __init__(self, environment, agent: str = "pursuer", opponent="classical"):
        if agent not in ROLES:
            raise ValueError(f"agent must be one of {list(ROLES)}, got {agent!r}")
        self._env = environment
        self.agent = agent
        self.role = ROLES.index(agent)
        self.opponent = resolve_opponent(opponent, 1 - self.role, environment.task.game_config)
        self._reset_next_step = True

    # -- the wrapped environment's parts ------------------------------------------------------------
    @property
    def physics(self):
        return self._env.physics

    @property
    def task(self):
        return self._env.task

    @property
    def environment(self):
        """The two-agent dm_control environment underneath."""
        return self._env

    def control_timestep(self) -> float:
        return self._env.control_timestep()

    # -- specs ---------------------------------------------------------------------------------------
    def observation_spec(self):
        return self._env.observation_spec()[self.role]

    def action_spec(self):
        return self._env.action_spec()[self.role]

    def reward_spec(self):
        return specs.Array((), np.float64, name=f"{self.agent}_reward")

    def discount_spec(self):
        return self._env.discount_spec()

    # -- episode -------------------------------------------------------------------------------------
    def _own(self, timestep: dm_env.TimeStep) -> dm_env.TimeStep:
        reward = None if timestep.reward is None else float(timestep.reward[self.role])
        return timestep._replace(reward=reward, observation=timestep.observation[self.role])

    def reset(self) -> dm_env.TimeStep:
        self._reset_next_step = False
        return self._own(self._env.reset())

    def step(self, action) -> dm_env.TimeStep:
        if self._reset_next_step:            # dm_env: a step after LAST starts a new episode
            return self.reset()
        own = steering_action("action", action, (1,))
        other = np.asarray(self.opponent(self._env.task.game.observation()), dtype=np.float64).reshape(1)
        timestep = self._env.step([own, other] if self.role == PURSUER else [other, own])
        self._reset_next_step = timestep.last()
        return self._own(timestep)

    def close(self) -> None:
        self._env.close()


def load(task: str = "chase", mode: str = "kinematic", *, agent: str | None = None, opponent=None, **options):
    """`suite.load`: the two-agent task as today, or with `agent` the single-agent view against `opponent`
    (default "classical")."""
    if agent is None:
        if opponent is not None:
            raise ValueError("opponent is only for the single-agent view: pass agent='pursuer' or agent='evader' too")
        if options.get("pursuers", 1) != 1 or options.get("evaders", 1) != 1:       # a team game
            if task != "chase":
                raise ValueError(f"task must be 'chase', got {task!r}")
            from .team_chase import load_team
            return load_team(mode, **options)
        return load_chase(task=task, mode=mode, **options)
    return SingleAgentChase(load_chase(task=task, mode=mode, **options), agent=agent,
                            opponent="classical" if opponent is None else opponent)
