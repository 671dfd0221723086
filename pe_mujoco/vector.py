"""`pe_mujoco.vector` is :mod:`pe_mujoco.envs.vector` (the vector environments, importable under this name)."""
import sys

from .envs import gym as _gym  # noqa: F401  (registers the ids, whose vector entry point is this module)
from .envs import vector as _module

sys.modules[__name__] = _module
