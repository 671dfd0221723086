"""`pe_mujoco.pettingzoo` is :mod:`pe_mujoco.envs.pettingzoo` (kept importable under this name for users)."""
import sys

from .envs import pettingzoo as _module

sys.modules[__name__] = _module
