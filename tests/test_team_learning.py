"""Learning in team games: Q(lambda) for teams (Algorithm 1), against the 1v1 learner and by hand."""
import dataclasses

import numpy as np
import pytest

from pe_mujoco.core.config import EVADER, PURSUER, GameConfig, QLambdaConfig
from pe_mujoco.learn import qlambda, team_qlambda

SMALL = QLambdaConfig(episodes=12, max_plays=300)


@pytest.mark.parametrize("fused", [True, False])
def test_a_team_of_one_against_one_learns_the_1v1_tables_bit_for_bit(fused):
    game = GameConfig()
    one = qlambda.train(game, SMALL, np.random.default_rng(4), fused=fused)
    team = team_qlambda.train(game, SMALL, np.random.default_rng(4), fused=fused)
    np.testing.assert_array_equal(team.q_tables[0], one.q_tables[PURSUER])
    np.testing.assert_array_equal(team.q_tables[1], one.q_tables[EVADER])
    np.testing.assert_array_equal(team.visits[0], one.visits[PURSUER])
    np.testing.assert_array_equal(team.episode_plays, one.episode_plays)
    np.testing.assert_array_equal(team.episode_captured, one.episode_captured)


@pytest.mark.parametrize("size", [(2, 1), (2, 2)])
@pytest.mark.parametrize("sharing", ["team", "robot"])
def test_the_compiled_team_episode_is_the_plain_loop_bit_for_bit(size, sharing):
    game = GameConfig(pursuers=size[0], evaders=size[1])
    config = dataclasses.replace(SMALL, sharing=sharing)
    fused = team_qlambda.train(game, config, np.random.default_rng(8), fused=True)
    plain = team_qlambda.train(game, config, np.random.default_rng(8), fused=False)
    assert len(fused.q_tables) == (2 if sharing == "team" else sum(size))
    for a, b in zip(fused.q_tables, plain.q_tables):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(fused.episode_plays, plain.episode_plays)
    assert np.abs(fused.q_tables[0]).sum() > 0
    assert max(np.abs(q).max() for q in fused.q_tables) <= 1.0 / (1.0 - config.discount) + 1e-12   # |Q| <= 1/(1-gamma)


def test_one_period_of_a_two_member_teams_shared_table_update_worked_out_by_hand():
    """Two pursuers share one table. In the first period each member's trace is 1 on its own
    (state, action) and 0 elsewhere, so eq. (15) with Q = 0 gives Q(s_i, a_i) += alpha * r_i for
    each member i in turn (the target r + gamma max Q(s') is r while the table is 0 at s'); where
    both members share (s, a), the second sees the first's update: Q += alpha (r_1 - Q)."""
    game = GameConfig(pursuers=2)
    config = QLambdaConfig(episodes=1, max_plays=1, epsilon_start=0.0)
    rng = np.random.default_rng(0)
    result = team_qlambda.train(game, config, rng, fused=False)
    # replay the draws and the one period by hand
    from pe_mujoco.control.tabular import action_values, state_index, states_per_axis
    from pe_mujoco.core.team_game import TeamGame
    rng = np.random.default_rng(0)
    team = TeamGame(game, 1)
    starts = team.random_starts(rng, 1)
    actions_p = action_values(game.pursuer_steer_limit, config.action_step)
    actions_e = action_values(game.evader_steer_limit, config.action_step)
    first = [int(rng.integers(len(actions_p))), int(rng.integers(len(actions_p))), int(rng.integers(len(actions_e)))]
    team.reset(starts, 10)
    per_axis = states_per_axis(config)
    states = [state_index(team.delta[0, r], 0.0, config.state_limit, config.state_step, per_axis) for r in range(3)]
    step = team.step(np.array([[actions_p[first[0]], actions_p[first[1]], actions_e[first[2]]]]))
    reward = step.reward[0]
    after = [state_index(team.delta[0, r], team.delta_rate[0, r], config.state_limit, config.state_step, per_axis)
             for r in range(3)]
    alpha, gamma = 1.0, config.discount                      # eq. (21), episode 1
    expected = np.zeros_like(result.q_tables[0])
    for member in (0, 1):                                    # member 0 first, then member 1 on the updated table
        s, a = states[member], first[member]
        target = reward[member] + gamma * expected[after[member]].max()   # eq. (13); the horizon is not terminal
        expected[s, a] += alpha * 1.0 * (target - expected[s, a])         # eq. (15), its own trace e = 1 there
    assert reward[0] != reward[1]                            # two members, two transitions
    np.testing.assert_allclose(result.q_tables[0], expected, rtol=0, atol=1e-15)
    evader = np.zeros_like(result.q_tables[1])
    evader[states[2], first[2]] = alpha * reward[2]
    np.testing.assert_allclose(result.q_tables[1], evader, rtol=0, atol=1e-15)


def test_with_robot_sharing_each_robot_updates_only_its_own_table():
    """sharing = robot: a table's visits are its robot's plays alone (each pursuer learns in every
    play), and only states its robot visited carry values; sharing = team: the pursuers' one table
    counts both members' visits."""
    game = GameConfig(pursuers=2, evaders=1)
    robot = team_qlambda.train(game, dataclasses.replace(SMALL, sharing="robot"), np.random.default_rng(3))
    total = int(robot.episode_plays.sum())
    for k in (0, 1):
        assert robot.visits[k].sum() == total
        touched = np.flatnonzero(np.abs(robot.q_tables[k]).sum(axis=1))
        assert set(touched) <= set(np.flatnonzero(robot.visits[k]))
    assert not np.array_equal(robot.q_tables[0], robot.q_tables[1])
    team = team_qlambda.train(game, SMALL, np.random.default_rng(3))
    assert team.visits[0].sum() == 2 * int(team.episode_plays.sum())
