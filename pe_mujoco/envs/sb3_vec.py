"""Stable-Baselines3's ``VecEnv`` interface over one :class:`~pe_mujoco.envs.vector.ChaseVectorEnv`
(needs the ``[rl]`` extra): SB3's PPO, A2C, SAC ... train on B chases of one BatchedGame in one
process, with ``VecNormalize`` and the other VecEnv wrappers as usual.

    from stable_baselines3 import PPO
    from pe_mujoco.vector import SB3VecEnv
    venv = SB3VecEnv(num_envs=1024, learner="pursuer", mode="physics", normalize_actions=True, dtype=np.float32)
    PPO("MlpPolicy", venv).learn(100_000)

It steps as ``DummyVecEnv`` over B ``Monitor``-wrapped single envs (``pe_mujoco.gym.ChaseEnv``)
does: a finished game restarts in the same step, its last observation in
``infos[i]["terminal_observation"]``; ``infos[i]`` holds the single env's step info ("captured",
"time", "failed", "failure_reason") and "TimeLimit.truncated", and, at an episode's end,
"episode" {"r", "l", "t"} as Monitor gives it ("t": seconds since the adapter was made). Rewards
are float32 (DummyVecEnv's buffer). ``seed(s)`` seeds game i with s + i at the next reset.
"""
from __future__ import annotations

import time

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from .vector import ChaseVectorEnv

STEP_INFO_KEYS = ("captured", "time", "failed", "failure_reason")


def _merged(infos: dict, key: str) -> np.ndarray:
    """(B,) the step info `key` of every game: the games that went on from infos, those that
    ended (and restarted in the same step) from infos["final_info"]."""
    final = infos.get("final_info", {})
    if key not in infos:
        return final[key]
    if key not in final:
        return infos[key]
    return np.where(infos[f"_{key}"], infos[key], final[key])


class SB3VecEnv(VecEnv):
    """`vector` (a ChaseVectorEnv) or the options of a new one (`num_envs`, `learner`, `mode`,
    ...; its autoreset_mode is "same_step", SB3's convention) as an SB3 VecEnv."""

    def __init__(self, vector: ChaseVectorEnv | None = None, **options):
        if vector is None:
            vector = ChaseVectorEnv(autoreset_mode="same_step", **options)
        elif options:
            raise TypeError(f"SB3VecEnv takes a ChaseVectorEnv or the options of a new one, not both: {sorted(options)}")
        if not isinstance(vector, ChaseVectorEnv):
            raise TypeError(f"vector must be a pe_mujoco.vector.ChaseVectorEnv, got {type(vector).__name__}")
        if vector.autoreset_name != "same_step":
            raise ValueError("SB3 restarts a finished game in the step that ends it: make the ChaseVectorEnv with "
                             f"autoreset_mode='same_step' (got {vector.autoreset_name!r})")
        self.vector = vector
        self.render_mode = vector.render_mode
        super().__init__(vector.num_envs, vector.single_observation_space, vector.single_action_space)
        self._actions = None
        self._started = time.time()

    # -- the VecEnv interface -------------------------------------------------------------------
    def reset(self):
        seeds = None if all(seed is None for seed in self._seeds) else list(self._seeds)
        options = [option for option in self._options if option]
        if options and any(option != options[0] for option in options) or 0 < len(options) < self.num_envs:
            raise ValueError("SB3VecEnv's games share their reset options: set_options(one dict) for all of them")
        observations, _ = self.vector.reset(seed=seeds, options=options[0] if options else None)
        self._reset_seeds()
        self._reset_options()
        return observations

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self):
        observations, rewards, terminated, truncated, infos = self.vector.step(self._actions)
        dones = terminated | truncated
        values = {key: _merged(infos, key).tolist() for key in STEP_INFO_KEYS}
        time_limit = (truncated & ~terminated).tolist()
        env_infos = [{"captured": captured, "time": seconds, "failed": failed, "failure_reason": reason,
                      "TimeLimit.truncated": cut}
                     for captured, seconds, failed, reason, cut in zip(*values.values(), time_limit)]
        if dones.any():
            wall = round(time.time() - self._started, 6)
            episode = infos["episode"]
            for row in np.flatnonzero(dones).tolist():
                env_infos[row]["terminal_observation"] = infos["final_obs"][row]
                env_infos[row]["episode"] = {"r": round(float(episode["r"][row]), 6), "l": int(episode["l"][row]),
                                             "t": wall}
        return observations, rewards.astype(np.float32), dones, env_infos

    def close(self) -> None:
        self.vector.close()

    def render(self, mode: str | None = None):
        """The vector env's frame: the game render_envs[0], or the grid of render_envs."""
        return self.vector.render()

    def get_images(self):
        frames, shown = [], self.vector.render_envs
        try:
            for row in range(self.num_envs):
                self.vector.render_envs = (row,)
                frames.append(self.vector.render())
        finally:
            self.vector.render_envs = shown
        return frames

    # the B games are one environment: its attributes and methods are every game's
    def _count(self, indices) -> int:
        return len(self._get_indices(indices))

    def get_attr(self, attr_name: str, indices=None) -> list:
        return [getattr(self.vector, attr_name)] * self._count(indices)

    def set_attr(self, attr_name: str, value, indices=None) -> None:
        if self._count(indices) != self.num_envs:
            raise ValueError(f"the {self.num_envs} games share their attributes: set {attr_name!r} for all of them")
        setattr(self.vector, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list:
        result = getattr(self.vector, method_name)(*method_args, **method_kwargs)
        return [result] * self._count(indices)

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False] * self._count(indices)
