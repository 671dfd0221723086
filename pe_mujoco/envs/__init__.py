"""Layer 4: the ecosystem's interfaces. The dm_control chase task, Gymnasium and PettingZoo views,
off-screen rendering and the GL back-end (``pe_mujoco.suite``, ``.gym``, ``.pettingzoo`` re-export them)."""
