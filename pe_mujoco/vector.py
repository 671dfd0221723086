"""`pe_mujoco.vector`: the vector environments of :mod:`pe_mujoco.envs.vector` (ChaseVectorEnv,
MultiAgentChaseBatch), and SB3VecEnv of :mod:`pe_mujoco.envs.sb3_vec` (imported on use: it needs
stable-baselines3, the [rl] extra). Importing it registers the Gymnasium ids, whose vector entry
point is ChaseVectorEnv."""
from .envs import gym as _gym  # noqa: F401  (registers the ids)
from .envs.vector import AUTORESET_MODES, ChaseVectorEnv, MultiAgentChaseBatch

__all__ = ["AUTORESET_MODES", "ChaseVectorEnv", "MultiAgentChaseBatch"]          # and SB3VecEnv, on use


def __getattr__(name: str):
    if name == "SB3VecEnv":
        from .envs.sb3_vec import SB3VecEnv
        return SB3VecEnv
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
