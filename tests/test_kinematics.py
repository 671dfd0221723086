"""The kinematic mode against analytic solutions and an independent integrator."""
import math

import numpy as np
import pytest

from pe_mujoco import BatchedGame, GameConfig
from pe_mujoco.core.geometry import line_of_sight, wrap_angle
from pe_mujoco.control.policies import ClassicalPolicy, SharpTurnEvader
from pe_mujoco.control.rollout import play_games


def drive(config, pursuer_u, evader_u, evader_start, plays):
    game = BatchedGame(config, 1)
    game.reset(np.array([evader_start]), max_plays=plays)
    poses = [game.simulator.poses.copy()]
    for _ in range(plays):
        game.step([pursuer_u], [evader_u])
        poses.append(game.simulator.poses.copy())
    return np.concatenate(poses)          # (plays + 1, 2, 3)


@pytest.mark.parametrize("steer", [0.1, 0.3, 0.5, -0.4])
def test_constant_steering_drives_a_circle_of_radius_R_over_tan_u(steer):
    config = GameConfig()
    poses = drive(config, steer, 0.0, (50.0, 50.0, 0.0), 200)[:, 0]
    radius = config.pursuer_wheelbase / math.tan(abs(steer))
    # Starting at the origin heading +x, the centre lies at (0, +-radius).
    center = np.array([0.0, math.copysign(radius, steer)])
    distances = np.hypot(poses[:, 0] - center[0], poses[:, 1] - center[1])
    np.testing.assert_allclose(distances, radius, rtol=1e-9)
    # heading advances by V tan(u) / R per second
    expected = [wrap_angle(config.pursuer_speed * math.tan(steer) / config.pursuer_wheelbase * 0.1 * k) for k in range(201)]
    np.testing.assert_allclose(np.unwrap(poses[:, 2]), np.unwrap(expected), atol=1e-9)


def test_zero_steering_drives_a_straight_line():
    poses = drive(GameConfig(), 0.0, 0.0, (50.0, 50.0, 0.0), 30)
    np.testing.assert_allclose(poses[-1, 0], [3.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(poses[-1, 1], [51.5, 50.0, 0.0], atol=1e-12)


def rk4_game(config, pursuer_law, evader_law, evader_start, horizon_s, substeps=200):
    """An independent integrator: eq. (1) by RK4 with steering held per period, distance checked
    at every substep (capture time resolved to T / substeps)."""
    state = np.array([*config.pursuer_start, evader_start[0], evader_start[1], config.evader_heading], dtype=float)
    speeds = (config.pursuer_speed, config.evader_speed)
    bases = (config.pursuer_wheelbase, config.evader_wheelbase)
    dt = config.control_period / substeps

    def derivative(s, u):
        out = np.empty(6)
        for r in range(2):
            th = s[3 * r + 2]
            out[3 * r: 3 * r + 3] = [speeds[r] * math.cos(th), speeds[r] * math.sin(th), speeds[r] * math.tan(u[r]) / bases[r]]
        return out

    t = 0.0
    while t < horizon_s:
        bearing = math.atan2(state[4] - state[1], state[3] - state[0])
        u = (pursuer_law(bearing - state[2]), evader_law(bearing - state[5]))
        for _ in range(substeps):
            k1 = derivative(state, u)
            k2 = derivative(state + dt / 2 * k1, u)
            k3 = derivative(state + dt / 2 * k2, u)
            k4 = derivative(state + dt * k3, u)
            state = state + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            t += dt
            if math.hypot(state[3] - state[0], state[4] - state[1]) < config.capture_radius:
                return t
    return None


def sat(limit):
    return lambda delta: max(-limit, min(limit, math.atan2(math.sin(delta), math.cos(delta))))


def test_classical_against_classical_from_the_paper_start_captures_at_about_18_4_s():
    config = GameConfig()
    expected = rk4_game(config, sat(0.5), sat(1.0), (6.0, 7.0), 40.0)
    assert expected == pytest.approx(18.4, abs=0.1)
    game = BatchedGame(config, 1)
    rollout = play_games(game, ClassicalPolicy(0, config), ClassicalPolicy(1, config), np.array([6.0, 7.0]), 600)
    assert rollout.capture_time[0] == pytest.approx(expected, abs=2 * config.control_period / 200)


def test_a_pass_through_between_samples_counts_as_capture():
    config = GameConfig()
    game = BatchedGame(config, 1)
    # head-on, 0.095 m apart laterally: 0.124 m before the period and 0.118 m after it, 0.095 m between
    game.reset(np.array([[0.08, 0.095, math.pi]]), max_plays=10)
    assert game.distance[0] > config.capture_radius
    result = game.step([0.0], [0.0])
    assert result.captured[0] and result.done[0]
    # closing at 1.5 m/s: (0.08 - 1.5 t)^2 + 0.095^2 = 0.1^2
    expected = (0.08 - math.sqrt(0.1 ** 2 - 0.095 ** 2)) / 1.5
    assert game.capture_time[0] == pytest.approx(expected, abs=1e-6)
    # without the pass-through, the end sample alone would have missed it
    end = game.simulator.poses[0]
    assert math.hypot(*(end[1, :2] - end[0, :2])) > config.capture_radius


def test_reward_is_eq_8_by_hand_and_zero_sum():
    config = GameConfig()
    game = BatchedGame(config, 1)
    game.reset(np.array([[3.0, 4.0, 0.0]]), max_plays=10)
    result = game.step([0.0], [0.0])
    # pursuer (0.1, 0), evader (3.05, 4): D goes from 5 to hypot(2.95, 4)
    expected = (5.0 - math.hypot(2.95, 4.0)) / ((1.0 + 0.5) * 0.1)
    assert result.reward[0, 0] == pytest.approx(expected, rel=1e-12)
    assert result.reward[0, 1] == -result.reward[0, 0]


def test_rewards_are_zero_sum_and_bounded_by_one_under_random_steering(rng):
    config = GameConfig()
    game = BatchedGame(config, 64)
    game.reset(game.random_evader_starts(rng) * 0.3, max_plays=300)
    for _ in range(300):
        result = game.step(rng.uniform(-1, 1, 64), rng.uniform(-2, 2, 64))
        assert np.all(result.reward[:, 0] == -result.reward[:, 1])
        assert np.all(np.abs(result.reward) <= 1.0 + 1e-12)
    assert game.captured.any()            # some games were captured, so the capture reward is covered


def test_delta_is_wrapped_and_delta_rate_uses_the_wrapped_difference():
    config = GameConfig()
    game = BatchedGame(config, 1)
    # evader straight behind-left of a pursuer heading +x: bearing near pi
    obs = game.reset(np.array([[-5.0, 0.01, 0.0]]), max_plays=5)
    assert -math.pi < obs.delta[0, 0] <= math.pi and obs.delta[0, 0] == pytest.approx(math.pi - 0.002, abs=1e-3)
    result = game.step([0.0], [0.0])
    delta, _ = line_of_sight(result.observation.poses)
    np.testing.assert_allclose(result.observation.delta, delta)
    rate = result.observation.delta_rate[0, 0]
    assert abs(rate) < 1.0                 # not a 2 pi jump divided by T
    assert wrap_angle(-math.pi) == math.pi and wrap_angle(3 * math.pi) == math.pi


def test_steering_beyond_the_limit_is_clipped():
    config = GameConfig()
    clipped = drive(config, 5.0, -5.0, (20.0, 0.0, 0.0), 10)
    limited = drive(config, 0.5, -1.0, (20.0, 0.0, 0.0), 10)
    np.testing.assert_array_equal(clipped, limited)


def test_sharp_turn_evader_escapes_the_classical_pursuer():
    # l / R_min = 0.055 is below Isaacs' capture ratio 0.128 at gamma = 0.5: no capture expected
    config = GameConfig()
    assert config.capture_radius / config.pursuer_min_turn_radius < 0.128
    game = BatchedGame(config, 1)
    rollout = play_games(game, ClassicalPolicy(0, config), SharpTurnEvader(config), np.array([6.0, 7.0]), 3000)
    assert not rollout.captured[0]
    assert rollout.plays[0] == 3000
