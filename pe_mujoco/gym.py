"""`pe_mujoco.gym` is :mod:`pe_mujoco.envs.gym` (kept importable under this name for users)."""
import sys

from .envs import gym as _module

sys.modules[__name__] = _module
