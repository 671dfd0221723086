import numpy as np
import pytest

from pe_mujoco.core.config import GameConfig


@pytest.fixture
def game_config():
    return GameConfig()


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
