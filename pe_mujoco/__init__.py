"""pe-mujoco: pursuit-evasion between two car-like robots that learn their steering.

Implements Desouky & Schwartz, "A Novel Hybrid Learning Technique Applied to a Self-Learning
Multi-Robot System" (IEEE SMC 2009) in ideal kinematics and in MuJoCo physics.
"""
from .core.config import ConfigError, GameConfig, RunConfig, preset
from .core.game import BatchedGame

__version__ = "0.1.0"
__all__ = ["BatchedGame", "ConfigError", "GameConfig", "RunConfig", "preset", "__version__"]
