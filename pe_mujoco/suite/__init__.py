"""dm_control tasks of pe-mujoco: ``pe_mujoco.suite.load(task="chase", mode=...)``."""
from ..envs.chase import Chase, ChaseEnvironment, Physics, load

__all__ = ["Chase", "ChaseEnvironment", "Physics", "load"]
