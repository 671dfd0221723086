"""Property-based tests: random valid input keeps the game finite and within bounds; random
invalid input raises the documented error."""
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from pe_mujoco import BatchedGame, ConfigError, GameConfig, suite
from pe_mujoco.control.fuzzy import flc_output, parameter_bounds
from pe_mujoco.core.geometry import closing_reward, line_of_sight

B = 4
steering = arrays(np.float64, (B,), elements=st.floats(-3.0, 3.0))
bad_value = st.sampled_from([math.nan, math.inf, -math.inf])
PROFILE = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


@pytest.fixture(scope="module")
def games():
    return {mode: BatchedGame(GameConfig(), B, mode) for mode in ("kinematic", "physics")}


# the unclipped eq. (8) reward of a period: exact arcs keep it in [-1, 1] (triangle inequality); a
# physics car may pass its speed by a fraction of a percent, which the game's clip takes away
UNCLIPPED_BOUND = {"kinematic": 1.0 + 1e-9, "physics": 1.02}


@PROFILE
@given(mode=st.sampled_from(["kinematic", "physics"]), plays=st.lists(st.tuples(steering, steering), min_size=1, max_size=8),
       starts=arrays(np.float64, (B, 2), elements=st.floats(-12.0, 12.0)))
def test_valid_steering_keeps_observations_finite_and_rewards_eq_8(games, mode, plays, starts):
    game = games[mode]
    config = game.config
    game.reset(starts, max_plays=20)
    for u_p, u_e in plays:
        active = ~game.done
        _, before = line_of_sight(game.simulator.poses)          # D(t) from the poses, not the game's kernels
        result = game.step(u_p, u_e)
        obs = result.observation
        for array in (obs.poses, obs.delta, obs.delta_rate, obs.distance):
            assert np.isfinite(array).all()
        _, after = line_of_sight(obs.poses)
        after = np.where(result.captured, config.capture_radius, after)
        unclipped = closing_reward(before, after, config.max_closing_distance)[active]
        assert np.all(np.abs(unclipped) <= UNCLIPPED_BOUND[mode])
        np.testing.assert_allclose(result.reward[active, 0], np.clip(unclipped, -1, 1), rtol=0, atol=1e-12)
        np.testing.assert_allclose(result.reward[active, 1], -np.clip(unclipped, -1, 1), rtol=0, atol=1e-12)
        assert np.all(result.reward[~active] == 0.0)
        assert np.all((-math.pi < obs.delta) & (obs.delta <= math.pi))
        if game.done.all():
            break


@PROFILE
@given(values=steering, position=st.integers(0, B - 1), bad=bad_value, which=st.sampled_from(["pursuer", "evader"]))
def test_non_finite_steering_is_refused_by_name(games, values, position, bad, which):
    game = games["kinematic"]
    game.reset(np.full((B, 2), 5.0), max_plays=5)
    values = values.copy()
    values[position] = bad
    args = (values, np.zeros(B)) if which == "pursuer" else (np.zeros(B), values)
    with pytest.raises(ValueError, match=f"{which}_steering must be finite"):
        game.step(*args)


@PROFILE
@given(shape=st.lists(st.integers(1, 5), min_size=1, max_size=3).filter(lambda s: int(np.prod(s)) != B))
def test_wrong_shapes_are_refused_by_name(games, shape):
    game = games["kinematic"]
    game.reset(np.full((B, 2), 5.0), max_plays=5)
    with pytest.raises(ValueError, match="pursuer_steering must have shape"):
        game.step(np.zeros(shape), np.zeros(B))


@settings(max_examples=60, deadline=None)
@given(unit=arrays(np.float64, (5, 21), elements=st.floats(0.0, 1.0)),
       inputs=arrays(np.float64, (5, 2), elements=st.floats(-1e6, 1e6)), limit=st.sampled_from([0.5, 1.0]))
def test_fuzzy_controller_output_is_finite_and_within_the_steering_range(unit, inputs, limit):
    low, high = parameter_bounds(limit)
    u = flc_output(low + unit * (high - low), inputs, limit)
    assert np.isfinite(u).all() and np.all(np.abs(u) <= limit)


@settings(max_examples=60, deadline=None)
@given(name=st.sampled_from(["pursuer_speed", "evader_speed", "capture_radius", "control_period", "pursuer_wheelbase"]),
       value=st.one_of(st.floats(max_value=0.0), bad_value))
def test_invalid_positive_parameters_raise_config_errors_naming_them(name, value):
    with pytest.raises(ConfigError, match=name):
        GameConfig(**{name: value})


@pytest.fixture(scope="module")
def environments():
    envs = {mode: suite.load(mode=mode, random=0, time_limit=2.0) for mode in ("kinematic", "physics")}
    yield envs
    for env in envs.values():
        env.close()


@PROFILE
@given(mode=st.sampled_from(["kinematic", "physics"]),
       actions=st.lists(st.tuples(st.floats(-0.5, 0.5), st.floats(-1.0, 1.0)), min_size=1, max_size=6))
def test_the_dm_control_task_stays_finite_under_random_actions(environments, mode, actions):
    env = environments[mode]
    previous = env.reset().observation[0]["distance"][0]
    max_closing = GameConfig().max_closing_distance
    for u_p, u_e in actions:
        step = env.step([np.array([u_p]), np.array([u_e])])
        for agent in step.observation:
            assert all(np.isfinite(v).all() for v in agent.values())
        distance = step.observation[0]["distance"][0]
        unclipped = closing_reward(previous, distance, max_closing)             # eq. (8) from the observations
        assert abs(unclipped) <= UNCLIPPED_BOUND[mode]
        assert step.reward[0] == pytest.approx(min(max(unclipped, -1.0), 1.0), abs=1e-12)
        assert step.reward[1] == -step.reward[0]
        previous = distance
        if step.last():
            break


@PROFILE
@given(bad=bad_value, which=st.integers(0, 1))
def test_the_dm_control_task_refuses_non_finite_actions(environments, bad, which):
    env = environments["kinematic"]
    env.reset()
    action = [np.zeros(1), np.zeros(1)]
    action[which] = np.array([bad])
    with pytest.raises(ValueError, match="finite"):
        env.step(action)
