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


# --- bounds the study checks before any work (pe_mujoco.study.runs.validation) ----------------------------
from pe_mujoco.study.runs import validation  # noqa: E402


@pytest.mark.parametrize("overrides, message", [
    ({"qlambda.state_step": 1e-4}, "beyond the 4,000,000 entries"),        # 20001^2 states: a 33 GiB table
    ({"qlambda.state_step": 5.0}, "single state per input"),
    ({"qlambda.action_step": 5.0}, "the pursuer a single action"),
    ({"qlambda.action_step": 2.5}, "the pursuer a single action"),          # 2 x 0.5 / 2.5 rounds to 0: one action
    ({"qlambda.state_step": 0.004}, "the evader a Q table of 251,001 x 21"),
    ({"eval_plays": 1_000_001}, "eval_plays must be an integer in [1, 1000000]"),
    ({"game.train_start_distance": 5}, "list of 2 numbers"),
    ({"game.train_start_distance": [1, 2, 3]}, "list of 2 numbers"),
    ({"game.pursuer_start": ["a", 0, 0]}, "list of 3 numbers"),
    ({"stage2.population": 8.5}, "must be an integer"),
    ({"physics.collide_cars": "yes"}, "true or false"),
    ({"scale": 3}, "--set scale=... is refused: scale has its own option"),      # issue 26: not through --set
    ({"game": {"pursuer_speed": 2}}, "is a section"),
    ({"nothing.here": 1}, "unknown parameter"),
])
def test_overrides_outside_the_bounds_are_refused_by_name(overrides, message):
    with pytest.raises(ConfigError, match=message.replace("[", r"\[").replace("(", r"\(")):
        validation.apply_overrides(preset("quick"), overrides)


def test_the_bounds_let_the_paper_and_sensible_variations_through():
    assert validation.apply_overrides(preset("paper"), {}) == preset("paper")
    finer = validation.apply_overrides(preset("quick"), {"qlambda.state_step": 0.02, "qlambda.action_step": 0.02,
                                                         "game.train_start_distance": [1, 4]})
    assert finer.qlambda.state_step == 0.02 and finer.game.train_start_distance == (1, 4)
    assert validation.apply_overrides(preset("quick"), {"physics.steer_rate_limit": 2}).physics.steer_rate_limit == 2


@pytest.mark.parametrize("settings, message", [
    ({"width": 15}, "--width"), ({"width": 7681}, "--width"), ({"height": 4321}, "--height"),
    ({"fps": math.inf}, "--fps"), ({"fps": 0.0}, "--fps"), ({"fps": 240.5}, "--fps"), ({"fps": math.nan}, "--fps"),
    ({"max_seconds": -1.0}, "--video-seconds"), ({"quality": "best"}, "--quality"), ({"camera": "moon"}, "--camera"),
])
def test_video_settings_outside_the_bounds_are_refused(settings, message):
    with pytest.raises(ConfigError, match=message):
        validation.check_video(settings)


def test_video_settings_at_the_bounds_pass():
    assert validation.check_video({"width": 16, "height": 4320, "fps": 240.0, "camera": "top"})["fps"] == 240.0
