"""Gymnasium single-agent views of the chase, registered on import:

    import gymnasium as gym
    import pe_mujoco.gym  # noqa: F401
    env = gym.make("pe_mujoco/PursuerChase-v0", mode="physics")   # the learner steers the pursuer
    env = gym.make("pe_mujoco/EvaderChase-v0", opponent="runs/paper/policies/qlbgfc_pursuer.json")

The other robot is driven by `opponent`: "classical" (default), "sharp-turn" (evader), a saved
policy file, or any pe_mujoco policy object. Install with ``pip install "pe-mujoco[gym]"``.
"""
from __future__ import annotations

import gymnasium
import numpy as np
from gymnasium import spaces

from .chase import load as load_chase
from .adapters import RenderedChase, check_action, flatten, observation_bounds, seed_task
from ..core.config import PURSUER, ROLES


class ChaseEnv(RenderedChase, gymnasium.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, learner: str = "pursuer", mode: str = "kinematic", opponent="classical",
                 render_mode: str | None = None, render_width: int = 640, render_height: int = 480, **task_options):
        if learner not in ROLES:
            raise ValueError(f"learner must be one of {list(ROLES)}, got {learner!r}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.env = load_chase(mode=mode, **task_options)
        self.role = ROLES.index(learner)
        self.render_mode = render_mode
        game = self.env.task.game_config
        if isinstance(opponent, str):
            from ..control.policy_files import load_policy
            opponent = load_policy(opponent, 1 - self.role, game)
        self.opponent = opponent
        self.limit = game.steer_limits[self.role]
        low, high = observation_bounds()
        self.observation_space = spaces.Box(low, high, dtype=np.float64)
        self.action_space = spaces.Box(-self.limit, self.limit, shape=(1,), dtype=np.float64)
        self._renderer = None
        self._render_size = (render_width, render_height)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        seed_task(self.env, seed)
        step = self.env.reset()
        return flatten(step.observation[self.role]), {}

    def step(self, action):
        own = check_action(ROLES[self.role], action)
        other = np.asarray(self.opponent(self.env.task.game.observation()), dtype=np.float64).reshape(1)
        actions = [own, other] if self.role == PURSUER else [other, own]
        step = self.env.step(actions)
        captured = step.last() and step.discount == 0.0
        truncated = step.last() and not captured
        info = {"captured": bool(captured), "time": float(self.env.physics.data.time)}
        return flatten(step.observation[self.role]), float(step.reward[self.role]), bool(captured), bool(truncated), info


def _register() -> None:
    for name, learner in (("PursuerChase-v0", "pursuer"), ("EvaderChase-v0", "evader")):
        env_id = f"pe_mujoco/{name}"
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point="pe_mujoco.gym:ChaseEnv", kwargs={"learner": learner})


_register()
