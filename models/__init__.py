"""The MJCF models (car.xml, arena.xml), shipped inside the package as ``pe_mujoco.models``."""
