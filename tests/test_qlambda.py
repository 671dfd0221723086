"""Q(lambda) (Algorithm 1) against a dense reference written here, and its invariants."""
import numpy as np
import pytest

from pe_mujoco import GameConfig
from pe_mujoco.core.config import QLambdaConfig
from pe_mujoco.learn import qlambda


def dense_reference(transitions, n_states, n_actions, alpha, gamma, lam):
    """Textbook Q(lambda) with a full replacing-trace table (eq. 14, 13, 15)."""
    q = np.zeros((n_states, n_actions))
    e = np.zeros_like(q)
    for s, a, r, s_next, terminal in transitions:
        e *= gamma * lam
        e[s, :] = 0.0
        e[s, a] = 1.0
        target = r if terminal else r + gamma * q[s_next].max()
        q += alpha * e * (target - q[s, a])
    return q


def test_short_trace_list_equals_the_dense_trace_table(rng):
    config = QLambdaConfig()
    n_states, n_actions = 121, 11
    agent = qlambda.TabularAgent(qlambda.action_values(0.5, 0.1), n_states, qlambda.trace_capacity(config, n_states))
    # few states so that states recur and traces get replaced
    transitions = [(int(rng.integers(6)), int(rng.integers(n_actions)), float(rng.uniform(-1, 1)), int(rng.integers(6)), False)
                   for _ in range(400)]
    for s, a, r, s_next, terminal in transitions:
        agent.learn(s, a, r, s_next, terminal, 0.5, config)
    expected = dense_reference(transitions, n_states, n_actions, 0.5, config.discount, config.trace_decay)
    np.testing.assert_allclose(agent.q_table, expected, rtol=0, atol=1e-13)


def test_one_step_update_by_hand():
    config = QLambdaConfig(trace_decay=0.0)
    agent = qlambda.TabularAgent(np.array([-1.0, 0.0, 1.0]), 4, 1)
    agent.q_table[2] = [0.1, 0.5, -0.2]
    agent.learn(0, 1, 0.3, 2, False, 0.5, config)
    # eq. (13): delta = 0.3 + 0.8 * 0.5 - 0 ; eq. (15): Q += 0.5 * 1 * delta
    assert agent.q_table[0, 1] == pytest.approx(0.5 * (0.3 + 0.8 * 0.5))
    agent.learn(0, 1, -0.2, 3, True, 1.0, config)          # terminal: no bootstrap
    assert agent.q_table[0, 1] == pytest.approx(-0.2)


def test_state_and_action_spaces_are_the_papers():
    config = QLambdaConfig()
    np.testing.assert_allclose(qlambda.action_values(0.5, 0.1), np.round(np.arange(-0.5, 0.51, 0.1), 10))
    assert len(qlambda.action_values(1.0, 0.1)) == 21
    centers = qlambda.state_centers(config)
    assert centers.shape == (121, 2)
    assert qlambda.state_index(-5.0, -5.0, 1.0, 0.2, 11) == 0
    assert qlambda.state_index(5.0, 5.0, 1.0, 0.2, 11) == 120
    assert qlambda.state_index(0.0, 0.0, 1.0, 0.2, 11) == 60
    assert qlambda.state_index(0.29, -0.31, 1.0, 0.2, 11) == 6 * 11 + 3
    idx = qlambda.state_indices(np.array([0.29, 9.0]), np.array([-0.31, -9.0]), config)
    np.testing.assert_array_equal(idx, [69, 110])


ABLATIONS = [(a, r) for a in QLambdaConfig.ALPHA_SCHEDULES for r in GameConfig.REWARDS]


def _assert_drivers_agree(game, config, seed):
    """The compiled and the plain driver learn bit-identical tables from the same seed; returns the compiled run."""
    fused = qlambda.train(game, config, np.random.default_rng(seed), fused=True)
    plain = qlambda.train(game, config, np.random.default_rng(seed), fused=False)
    for role in (0, 1):
        np.testing.assert_array_equal(fused.q_tables[role], plain.q_tables[role])
        np.testing.assert_array_equal(fused.visits[role], plain.visits[role])
    np.testing.assert_array_equal(fused.episode_plays, plain.episode_plays)
    np.testing.assert_array_equal(fused.episode_captured, plain.episode_captured)
    return fused


@pytest.mark.parametrize("alpha_schedule, reward", ABLATIONS)
def test_compiled_and_plain_drivers_learn_identical_tables(alpha_schedule, reward):
    config = QLambdaConfig(episodes=8, max_plays=400, alpha_schedule=alpha_schedule)
    game = GameConfig(reward=reward)
    _assert_drivers_agree(game, config, seed=3)


@pytest.mark.parametrize("alpha_schedule, reward", ABLATIONS)
def test_compiled_and_plain_drivers_agree_on_games_captured_at_the_start_and_inside_a_period(alpha_schedule, reward):
    # starts from 0.02 m to 0.6 m: some episodes begin within the capture radius (0.1 m), most end
    # with a capture inside a period; the two drivers share the period's rules and must agree
    game = GameConfig(train_start_distance=(0.02, 0.6), reward=reward)
    config = QLambdaConfig(episodes=60, max_plays=200, alpha_schedule=alpha_schedule)
    fused = _assert_drivers_agree(game, config, seed=4)
    assert np.any(fused.episode_plays == 0) and np.all(fused.episode_captured[fused.episode_plays == 0])
    assert np.any(fused.episode_captured & (fused.episode_plays > 0))
    assert np.abs(fused.q_tables[0]).max() > 0


def test_one_step_q_values_stay_within_one_over_one_minus_gamma():
    # with lambda = 0 each update is a convex combination of Q and a target bounded by 1 + gamma * bound
    config = QLambdaConfig(episodes=60, max_plays=600, trace_decay=0.0)
    result = qlambda.train(GameConfig(), config, np.random.default_rng(5))
    bound = 1.0 / (1.0 - config.discount)
    assert np.all(np.abs(result.q_min) <= bound) and np.all(np.abs(result.q_max) <= bound)
    assert result.q_max.max() > 0.5      # it did learn something


def test_paper_q_lambda_ends_within_the_bound_and_history_is_recorded():
    config = QLambdaConfig(episodes=100, max_plays=1000)
    result = qlambda.train(GameConfig(), config, np.random.default_rng(0))
    bound = 1.0 / (1.0 - config.discount)
    for role in (0, 1):
        assert np.abs(result.q_tables[role]).max() <= bound
        np.testing.assert_allclose(result.q_norm[-1, role], np.abs(result.q_tables[role]).sum())
    assert result.q_norm.shape == (100, 2) and np.all(result.q_min <= result.q_max)
    table = result.lookup_table(0)
    assert table["action"].shape == (121,) and set(np.round(table["action"], 6)) <= set(np.round(qlambda.action_values(0.5, 0.1), 6))


def test_greedy_ties_go_to_the_smallest_steering():
    q = np.zeros((2, 5))
    q[1] = [0.0, 0.2, 0.2, 0.1, 0.2]
    actions = np.array([-1.0, -0.5, 0.0, 0.5, 1.0])
    np.testing.assert_array_equal(qlambda.greedy_actions(q, actions), [2, 2])


def test_epsilon_greedy_explores_at_rate_epsilon(rng):
    q = np.zeros((1, 4))
    q[0, 2] = 1.0
    picks = np.array([qlambda.epsilon_greedy(q, 0, 0.2, rng.random(), rng.random()) for _ in range(20000)])
    # greedy with prob 0.8 + 0.2 / 4
    assert np.mean(picks == 2) == pytest.approx(0.85, abs=0.01)


def test_same_seed_same_tables():
    config = QLambdaConfig(episodes=10, max_plays=300)
    a = qlambda.train(GameConfig(), config, np.random.default_rng(9))
    b = qlambda.train(GameConfig(), config, np.random.default_rng(9))
    c = qlambda.train(GameConfig(), config, np.random.default_rng(10))
    np.testing.assert_array_equal(a.q_tables[1], b.q_tables[1])
    assert not np.array_equal(a.q_tables[1], c.q_tables[1])
