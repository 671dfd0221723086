"""dm_control tasks of pe-mujoco: ``pe_mujoco.suite.load(task="chase", mode=...)``; with
``agent="pursuer"|"evader"`` (and ``opponent=...``) the single-agent view."""
from ..envs.chase import Chase, ChaseEnvironment, Physics
from ..envs.single_agent import SingleAgentChase, load

__all__ = ["Chase", "ChaseEnvironment", "Physics", "SingleAgentChase", "load"]
