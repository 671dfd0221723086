"""Bad input gets a clear error naming the parameter."""
import math

import numpy as np
import pytest

from pe_mujoco import BatchedGame, ConfigError, GameConfig
from pe_mujoco.core.config import GAConfig, QLambdaConfig, RunConfig, preset, with_overrides


@pytest.mark.parametrize("kwargs, name", [
    ({"pursuer_speed": -1.0}, "pursuer_speed"), ({"evader_speed": 0.0}, "evader_speed"),
    ({"control_period": 0.0}, "control_period"), ({"capture_radius": float("nan")}, "capture_radius"),
    ({"pursuer_steer_limit": 0.0}, "pursuer_steer_limit"), ({"evader_steer_limit": 2.0}, "evader_steer_limit"),
    ({"train_start_distance": (5.0, 1.0)}, "train_start_distance"),
])
def test_invalid_game_values_are_rejected_by_name(kwargs, name):
    with pytest.raises(ConfigError, match=name):
        GameConfig(**kwargs)


@pytest.mark.parametrize("factory, name", [
    (lambda: GAConfig(iterations=10, population=1), "population"),
    (lambda: GAConfig(iterations=10, population=10, crossover_prob=1.5), "crossover_prob"),
    (lambda: GAConfig(iterations=10, population=10, mutation_prob=-0.1), "mutation_prob"),
    (lambda: QLambdaConfig(discount=1.0), "discount"),
    (lambda: QLambdaConfig(episodes=0), "episodes"),
    (lambda: RunConfig(mode="quantum"), "mode"),
    (lambda: preset("huge"), "scale"),
    (lambda: with_overrides(preset("quick"), {"game.no_such": 1}), "no_such"),
    (lambda: with_overrides(preset("quick"), {"stage2.mutation_prob": 3.0}), "mutation_prob"),
])
def test_invalid_learning_values_are_rejected_by_name(factory, name):
    with pytest.raises(ConfigError, match=name):
        factory()


def test_unknown_mode_is_rejected():
    with pytest.raises(ConfigError, match="mode must be one of"):
        BatchedGame(GameConfig(), 2, mode="ideal")


@pytest.mark.parametrize("action, message", [
    (np.zeros(3), "shape"), ([[0.0, 0.0, 0.0]], "shape"), (np.array([0.0, math.nan]), "finite"),
    (np.array([math.inf, 0.0]), "finite"), ("left", "numeric"),
])
def test_bad_actions_name_the_parameter(action, message):
    game = BatchedGame(GameConfig(), 2)
    game.reset(np.array([[5.0, 5.0], [3.0, 1.0]]), max_plays=5)
    before = game.simulator.poses.copy()
    with pytest.raises(ValueError, match="pursuer_steering") as error:
        game.step(action, np.zeros(2))
    assert message in str(error.value)
    np.testing.assert_array_equal(game.simulator.poses, before)       # nothing moved


def test_step_before_reset_and_bad_starts():
    game = BatchedGame(GameConfig(), 2)
    with pytest.raises(RuntimeError, match="reset"):
        game.step(np.zeros(2), np.zeros(2))
    with pytest.raises(ValueError, match="evader_starts"):
        game.reset(np.zeros((3, 2)), max_plays=5)
    with pytest.raises(ConfigError, match="max_plays"):
        game.reset(np.ones((2, 2)), max_plays=0)
