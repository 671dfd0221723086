"""pe-mujoco: pursuit-evasion between two car-like robots that learn their steering.

Implements Desouky & Schwartz, "A Novel Hybrid Learning Technique Applied to a Self-Learning
Multi-Robot System" (IEEE SMC 2009) in ideal kinematics and in MuJoCo physics.
"""
from .envs import gl

gl.set_default()                                 # MUJOCO_GL before anything imports mujoco

from .core import kernel_cache  # noqa: E402

kernel_cache.invalidate_if_sources_changed()     # before any compiled kernel is loaded

from .core.config import ConfigError, GameConfig, RunConfig, preset  # noqa: E402
from .core.game import BatchedGame  # noqa: E402

__version__ = "0.1.0"
__all__ = ["BatchedGame", "ConfigError", "GameConfig", "RunConfig", "preset", "__version__"]
