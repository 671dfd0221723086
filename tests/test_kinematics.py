"""The kinematic mode against analytic solutions and an independent integrator."""
import math

import numpy as np
import pytest

from pe_mujoco import BatchedGame, GameConfig
from pe_mujoco.control.fuzzy import parameter_bounds
from pe_mujoco.control.policies import ClassicalPolicy, FuzzyPolicy, SharpTurnEvader
from pe_mujoco.control.rollout import play_games
from pe_mujoco.core.geometry import closing_reward, line_of_sight, wrap_angle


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
    # D is the capture radius at the capture instant, and the reward closes from D(0) to it
    assert game.distance[0] == config.capture_radius
    assert result.reward[0, 0] == pytest.approx((math.hypot(0.08, 0.095) - 0.1) / config.max_closing_distance, rel=1e-12)


def test_a_game_that_starts_within_the_capture_radius_is_over_at_time_zero():
    config = GameConfig()
    game = BatchedGame(config, 2)
    obs = game.reset(np.array([[0.06, 0.05], [3.0, 4.0]]), max_plays=10)
    np.testing.assert_array_equal(game.captured, [True, False])
    np.testing.assert_array_equal(game.done, [True, False])
    assert game.capture_time[0] == 0.0 and np.isnan(game.capture_time[1])
    np.testing.assert_allclose(obs.distance, [math.hypot(0.06, 0.05), 5.0])
    np.testing.assert_array_equal(obs.delta_rate, 0.0)
    before = game.simulator.poses[0].copy()
    result = game.step([0.3, 0.3], [0.5, 0.5])
    np.testing.assert_array_equal(result.observation.poses[0], before)       # frozen
    assert result.reward[0, 0] == 0.0 and not result.captured[0]


def _fuzzy_populations(rng, size, config):
    return [FuzzyPolicy(role, rng.uniform(*parameter_bounds(limit), (size, 21)), config)
            for role, limit in enumerate(config.steer_limits)]


@pytest.mark.parametrize("reward", GameConfig.REWARDS)
def test_the_batched_game_and_the_fused_rollout_play_one_rule_set_bit_for_bit(rng, reward):
    # the same games through BatchedGame.step and through the compiled rollout: every outcome and
    # the whole end state of the game agree to the bit, with games captured at the start, captured
    # inside a period, and escaping; under either game.reward
    config = GameConfig(reward=reward)
    b = 48
    # 8 starts within the capture radius, 20 just outside it in front of the pursuer and heading at it,
    # 20 far away (the pursuer starts at the origin heading +x)
    radius = np.concatenate([rng.uniform(0.0, 0.09, 8), rng.uniform(0.12, 0.4, 20), rng.uniform(4.0, 8.0, 20)])
    bearing = np.concatenate([rng.uniform(-math.pi, math.pi, 8), rng.uniform(-0.3, 0.3, 20), rng.uniform(-math.pi, math.pi, 20)])
    heading = np.concatenate([rng.uniform(-math.pi, math.pi, 8), bearing[8:28] + math.pi + rng.uniform(-0.3, 0.3, 20),
                              rng.uniform(-math.pi, math.pi, 20)])
    starts = np.stack([radius * np.cos(bearing), radius * np.sin(bearing), heading], axis=1)
    pursuer, evader = _fuzzy_populations(rng, b, config)
    games = {fused: BatchedGame(config, b) for fused in (True, False)}
    rollouts = {fused: play_games(games[fused], pursuer, evader, starts, 150, fused=fused) for fused in (True, False)}
    fused, plain = rollouts[True], rollouts[False]
    for field in ("capture_time", "reward_sum", "plays"):
        np.testing.assert_array_equal(getattr(fused, field), getattr(plain, field), err_msg=field)
    for field in ("delta", "delta_rate", "distance", "captured", "capture_time", "done", "plays"):
        np.testing.assert_array_equal(getattr(games[True], field), getattr(games[False], field), err_msg=field)
    np.testing.assert_array_equal(games[True].simulator.poses, games[False].simulator.poses)
    time = fused.capture_time
    assert np.sum(time == 0.0) == 8                                        # captured at the start
    inside = np.isfinite(time) & (time > 0)
    fraction = time[inside] / config.control_period % 1.0
    assert inside.sum() >= 10 and np.any((fraction > 1e-6) & (fraction < 1 - 1e-6))   # inside a period
    assert np.isnan(time).any()                                              # escapes
    np.testing.assert_array_equal(games[True].distance[inside], config.capture_radius)


def test_reward_is_eq_8_by_hand_and_zero_sum():
    config = GameConfig()
    game = BatchedGame(config, 1)
    game.reset(np.array([[3.0, 4.0, 0.0]]), max_plays=10)
    result = game.step([0.0], [0.0])
    # pursuer (0.1, 0), evader (3.05, 4): D goes from 5 to hypot(2.95, 4)
    expected = (5.0 - math.hypot(2.95, 4.0)) / ((1.0 + 0.5) * 0.1)
    assert result.reward[0, 0] == pytest.approx(expected, rel=1e-12)
    assert result.reward[0, 1] == -result.reward[0, 0]


def test_unclipped_reward_is_within_one_by_the_triangle_inequality_and_zero_sum(rng):
    # Each car moves at most V T in a period, so |D(t) - D(t+1)| <= (V_p + V_e) T and the
    # unclipped eq. (8) reward of exact arcs lies in [-1, 1] with no clip. D from the poses (numpy),
    # independent of the game's kernels; at a capture D is the capture radius.
    config = GameConfig()
    game = BatchedGame(config, 64)
    poses = game.start_poses(rng.uniform(-1.5, 1.5, (64, 3)) * [1, 1, math.pi], rng.uniform(-1, 1, (64, 3)) * [0.3, 0.3, math.pi])
    game.reset(poses[:, 1], max_plays=300, pursuer_starts=poses[:, 0])
    unclipped = []
    for _ in range(300):
        active = ~game.done
        _, before = line_of_sight(game.simulator.poses)
        result = game.step(rng.uniform(-1, 1, 64), rng.uniform(-2, 2, 64))
        _, after = line_of_sight(result.observation.poses)
        after = np.where(result.captured, config.capture_radius, after)
        expected = closing_reward(before, after, config.max_closing_distance)
        unclipped.append(expected[active])
        np.testing.assert_allclose(result.reward[active, 0], expected[active], rtol=0, atol=1e-12)
        np.testing.assert_allclose(result.reward[active, 1], -expected[active], rtol=0, atol=1e-12)
        assert np.all(result.reward[~active] == 0.0)
    unclipped = np.concatenate(unclipped)
    assert np.all(np.abs(unclipped) <= 1.0 + 1e-12)
    assert game.captured.any() and not game.captured.all()     # captures within a period are covered


@pytest.mark.parametrize("evader_start, expected", [((5.0, 0.0, math.pi), 1.0), ((-5.0, 0.0, math.pi), -1.0)])
def test_the_reward_bound_is_reached_head_on_and_back_to_back(evader_start, expected):
    # both straight along the line of sight, the pursuer at the origin heading +x: D falls (head on)
    # or grows (back to back) by exactly (V_p + V_e) T, so the bound of the test above is tight
    game = BatchedGame(GameConfig(), 1)
    game.reset(np.array([evader_start]), max_plays=3)
    result = game.step([0.0], [0.0])
    assert result.reward[0, 0] == pytest.approx(expected, abs=1e-12)
    assert result.reward[0, 1] == pytest.approx(-expected, abs=1e-12)


def test_closing_reward_is_eq_8_unclipped_for_floats_and_arrays():
    assert closing_reward(5.0, 4.0, 0.15) == pytest.approx(1.0 / 0.15)          # no clip here
    np.testing.assert_allclose(closing_reward(np.array([1.0, 2.0]), np.array([1.15, 1.85]), 0.15), [-1.0, 1.0])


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
