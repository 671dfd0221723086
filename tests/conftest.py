import numpy as np
import pytest

import pe_mujoco.core.scene  # noqa: F401  (chooses MUJOCO_GL before a test module imports mujoco itself)
from pe_mujoco.core.config import GameConfig


@pytest.fixture
def game_config():
    return GameConfig()


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
