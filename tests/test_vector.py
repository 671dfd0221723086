"""The vector environments over one BatchedGame: B chases stepped as arrays are B single envs.

The reference is Gymnasium's own: ``SyncVectorEnv`` over B single ``ChaseEnv`` (with its
autoreset modes) wrapped in ``gymnasium.wrappers.vector.RecordEpisodeStatistics``, from the
same seeds. Kinematic mode must match it bit for bit, physics within 1e-9.
"""
import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from gymnasium.wrappers.vector import RecordEpisodeStatistics

import pe_mujoco.gym
import pe_mujoco.pettingzoo
import pe_mujoco.vector
from pe_mujoco.control.policies import ClassicalPolicy
from pe_mujoco.core.config import PURSUER, GameConfig

MODES = {"next_step": AutoresetMode.NEXT_STEP, "same_step": AutoresetMode.SAME_STEP, "disabled": AutoresetMode.DISABLED}


def _reference(num_envs, autoreset_mode, **options):
    def make():
        return pe_mujoco.gym.ChaseEnv(**options)
    return RecordEpisodeStatistics(SyncVectorEnv([make] * num_envs, autoreset_mode=MODES[autoreset_mode]))


def _assert_same(got, expected, atol, where):
    """Equal values (within atol for floats), equal keys, equal masks, recursively."""
    if isinstance(expected, dict):
        assert isinstance(got, dict) and set(got) == set(expected), (where, sorted(got), sorted(expected))
        for key in expected:
            if key != "t":                                  # an episode's wall time
                _assert_same(got[key], expected[key], atol, f"{where}[{key!r}]")
        return
    if isinstance(expected, tuple):
        assert isinstance(got, tuple) and len(got) == len(expected), where
        for k, (a, b) in enumerate(zip(got, expected)):
            _assert_same(a, b, atol, f"{where}[{k}]")
        return
    expected = np.asarray(expected)
    got = np.asarray(got)
    assert got.shape == expected.shape, (where, got.shape, expected.shape)
    if expected.dtype == object:
        for index, value in np.ndenumerate(expected):
            if value is None:
                assert got[index] is None, (where, index, got[index])
            else:
                _assert_same(got[index], value, atol, f"{where}{list(index)}")
    elif expected.dtype.kind in "fc" and atol:
        np.testing.assert_allclose(got, expected, rtol=0, atol=atol, err_msg=where)
    else:
        assert got.dtype.kind == expected.dtype.kind, (where, got.dtype, expected.dtype)
        np.testing.assert_array_equal(got, expected, err_msg=where)


def _steer(vector, play):
    """The classical pursuer's steering plus a wobble: captures come at different plays in each game."""
    game = vector.game
    policy = ClassicalPolicy(PURSUER, game.config)
    steering = policy(game.observation()) + 0.3 * np.sin(0.7 * play + np.arange(vector.num_envs))
    if vector.normalize_actions:
        steering = steering / vector.limit
    return steering.reshape(-1, 1).astype(vector.dtype)


def _play_both(mode, autoreset_mode, plays, *, num_envs=4, atol=0.0, seed=7, **options):
    options = {"time_limit": 2.5, "mode": mode, **options}
    reference = _reference(num_envs, autoreset_mode, **options)
    vector = pe_mujoco.vector.ChaseVectorEnv(num_envs, autoreset_mode=autoreset_mode, **options)
    ended_episodes = 0
    try:
        _assert_same(vector.reset(seed=seed), reference.reset(seed=seed), atol, "reset")
        for play in range(plays):
            actions = _steer(vector, play)
            got, expected = vector.step(actions), reference.step(actions)
            _assert_same(got, expected, atol, f"step {play}")
            ended = got[2] | got[3]
            ended_episodes += int(ended.sum())
            if autoreset_mode == "disabled" and ended.any():
                mask = {"reset_mask": ended}
                _assert_same(vector.reset(options=dict(mask)), reference.reset(options=dict(mask)), atol,
                             f"reset_mask {play}")
    finally:
        vector.close()
        reference.close()
    return ended_episodes


@pytest.mark.parametrize("autoreset_mode", list(MODES))
def test_kinematic_batch_steps_bit_for_bit_as_single_envs_in_each_autoreset_mode(autoreset_mode):
    ended = _play_both("kinematic", autoreset_mode, 70, num_envs=5)
    assert ended >= 8                    # captures and time limits, at different plays in different games


def test_kinematic_batch_options_of_the_learners_are_the_single_envs():
    _play_both("kinematic", "next_step", 40, learner="pursuer", normalize_actions=True, observation="relative",
               dtype=np.float32)
    _play_both("kinematic", "same_step", 40, learner="evader", opponent="classical", normalize_actions=True,
               pursuer_speed=1.2)


@pytest.mark.parametrize("autoreset_mode", ["next_step", "same_step"])
def test_physics_batch_steps_as_single_envs_within_1e_9(autoreset_mode):
    ended = _play_both("physics", autoreset_mode, 45, num_envs=3, atol=1e-9)
    assert ended >= 3


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_a_failed_world_ends_its_game_as_in_the_single_env():
    # the drive servo cannot hold 1000 m/s at the configured 20 ms step (physics.sliding = allow: the
    # sliding rule would refine it): MuJoCo blows up; the games fail, truncated, not captured
    as_set = {"sliding": "allow"}
    ended = _play_both("physics", "next_step", 12, num_envs=2, atol=1e-9, pursuer_speed=1000.0, physics=as_set)
    assert ended >= 2
    vector = pe_mujoco.vector.ChaseVectorEnv(2, mode="physics", pursuer_speed=1000.0, physics=as_set)
    vector.reset(seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for _ in range(12):
            _, reward, terminated, truncated, infos = vector.step(np.zeros((2, 1)))
            if truncated.any():
                break
    vector.close()
    assert truncated.all() and not terminated.any() and infos["failed"].all()
    assert all("diverged" in reason or "finite" in reason for reason in infos["failure_reason"])
    assert (reward == 0.0).all()


def test_make_vec_returns_the_batched_env_with_batched_spaces():
    vector = gymnasium.make_vec("pe_mujoco/EvaderChase-v0", num_envs=8, vectorization_mode="vector_entry_point",
                                mode="kinematic", normalize_actions=True)
    try:
        assert isinstance(vector.unwrapped, pe_mujoco.vector.ChaseVectorEnv)
        assert vector.unwrapped.learner == "evader" and vector.num_envs == 8
        single = pe_mujoco.gym.ChaseEnv(learner="evader", normalize_actions=True)
        assert vector.single_observation_space == single.observation_space
        assert vector.single_action_space == single.action_space
        assert vector.observation_space == gymnasium.vector.utils.batch_space(single.observation_space, 8)
        assert vector.action_space == gymnasium.vector.utils.batch_space(single.action_space, 8)
        assert vector.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
        observations, _ = vector.reset(seed=1)
        assert observations in vector.observation_space
        for _ in range(20):
            observations, rewards, terminated, truncated, _ = vector.step(vector.action_space.sample())
            assert observations in vector.observation_space
            assert rewards.shape == terminated.shape == truncated.shape == (8,)
            assert rewards.dtype == np.float64 and terminated.dtype == truncated.dtype == np.bool_
    finally:
        vector.close()


def test_gymnasium_vector_wrappers_run_on_it():
    from gymnasium.wrappers.vector import ClipAction, NormalizeObservation, NormalizeReward
    vector = pe_mujoco.vector.ChaseVectorEnv(4, episode_statistics=False, time_limit=1.0)
    wrapped = NormalizeReward(NormalizeObservation(ClipAction(RecordEpisodeStatistics(vector))))
    wrapped.reset(seed=0)
    for _ in range(25):
        _, _, _, _, infos = wrapped.step(np.full((4, 1), 5.0))        # clipped to the limit
    assert len(wrapped.env.env.env.return_queue) == 8                # two 10-step episodes each
    wrapped.close()


def test_a_reset_mask_restarts_only_its_games():
    for mode in ("kinematic", "physics"):
        twin = [pe_mujoco.vector.ChaseVectorEnv(4, mode=mode, autoreset_mode="disabled") for _ in range(2)]
        for vector in twin:
            vector.reset(seed=3)
            for play in range(6):
                vector.step(_steer(vector, play))
        mask = np.array([False, True, False, True])
        observations, _ = twin[0].reset(seed=[None, 50, None, 51], options={"reset_mask": mask})
        fresh = [pe_mujoco.gym.ChaseEnv(mode=mode).reset(seed=s)[0] for s in (50, 51)]
        np.testing.assert_array_equal(observations[mask], np.stack(fresh))
        for play in range(6, 20):
            actions = _steer(twin[1], play)
            kept, _, _, _, _ = twin[0].step(actions)
            alone, _, _, _, _ = twin[1].step(actions)
            np.testing.assert_array_equal(kept[~mask], alone[~mask])          # the others went on untouched
        for vector in twin:
            vector.close()


def test_seeds_follow_sync_vector_env_and_unseeded_games_differ():
    vector = pe_mujoco.vector.ChaseVectorEnv(3)
    seeded, _ = vector.reset(seed=[11, 12, 13])
    by_int, _ = vector.reset(seed=11)
    np.testing.assert_array_equal(seeded, by_int)
    singles = np.stack([pe_mujoco.gym.ChaseEnv().reset(seed=s)[0] for s in (11, 12, 13)])
    np.testing.assert_array_equal(seeded, singles)
    unseeded = [pe_mujoco.vector.ChaseVectorEnv(3).reset()[0] for _ in range(2)]
    starts = np.concatenate(unseeded)[:, 6:8]                      # the evader's start positions
    assert len({tuple(start) for start in starts}) == 6
    vector.close()


def test_same_step_reports_the_final_observation_and_the_episode():
    vector = pe_mujoco.vector.ChaseVectorEnv(2, autoreset_mode="same_step", time_limit=0.5)
    first, _ = vector.reset(seed=0)
    for _ in range(5):
        observations, _, _, truncated, infos = vector.step(np.zeros((2, 1)))
    assert truncated.all() and infos["_final_obs"].all() and infos["_episode"].all()
    assert (infos["episode"]["l"] == 5).all()
    assert not np.array_equal(observations, np.stack(infos["final_obs"]))     # the next episode's first
    vector.close()


def test_bad_input_is_refused_naming_the_parameter():
    vector = pe_mujoco.vector.ChaseVectorEnv(3)
    with pytest.raises(RuntimeError, match="reset"):
        vector.step(np.zeros((3, 1)))
    vector.reset(seed=0)
    with pytest.raises(ValueError, match=r"actions must have shape \(3, 1\)"):
        vector.step(np.zeros((2, 1)))
    with pytest.raises(ValueError, match=r"actions must be finite .*sub-environment\(s\) \[1\]"):
        vector.step(np.array([[0.0], [np.nan], [0.0]]))
    with pytest.raises(ValueError, match="seed must be None, an int or a list of 3"):
        vector.reset(seed=[1, 2])
    with pytest.raises(ValueError, match="reset_mask"):
        vector.reset(options={"reset_mask": np.array([1, 0, 1])})
    vector.close()
    with pytest.raises(RuntimeError, match="closed"):
        vector.step(np.zeros((3, 1)))
    with pytest.raises(ValueError, match="autoreset_mode must be one of"):
        pe_mujoco.vector.ChaseVectorEnv(2, autoreset_mode="sometimes")
    with pytest.raises(ValueError, match="num_envs must be an integer >= 1"):
        pe_mujoco.vector.ChaseVectorEnv(0)
    with pytest.raises(ValueError, match="mode must be one of"):
        pe_mujoco.vector.ChaseVectorEnv(2, mode="fast")
    with pytest.raises(TypeError, match="did you mean 'pursuer_speed'"):
        pe_mujoco.vector.ChaseVectorEnv(2, pursuer_sped=1.0)
    with pytest.raises(ValueError, match="learner must be one of"):
        pe_mujoco.vector.ChaseVectorEnv(2, learner="both")
    disabled = pe_mujoco.vector.ChaseVectorEnv(2, autoreset_mode="disabled", time_limit=0.1)
    disabled.reset(seed=0)
    disabled.step(np.zeros((2, 1)))
    with pytest.raises(RuntimeError, match="reset_mask"):
        disabled.step(np.zeros((2, 1)))
    disabled.close()


def test_render_draws_one_game_or_a_grid():
    from pe_mujoco.envs.render import side_by_side
    vector = pe_mujoco.vector.ChaseVectorEnv(3, render_mode="rgb_array", render_width=64, render_height=48)
    vector.reset(seed=0)
    vector.step(np.zeros((3, 1)))
    one = vector.render()
    assert one.shape == (48, 64, 3) and one.dtype == np.uint8 and one.std() > 0
    frames = []
    for row in range(2):
        vector.render_envs = (row,)
        frames.append(vector.render())
    vector.render_envs = (0, 1)
    np.testing.assert_array_equal(vector.render(), side_by_side(frames))
    assert not np.array_equal(frames[0], frames[1])
    vector.render_envs = (0, 1, 2)
    grid = vector.render()
    assert grid.shape == (48, 3 * 64 + 2 * 4, 3)
    vector.close()


def test_a_grid_of_more_than_four_games_wraps_into_rows():
    from pe_mujoco.envs.render import frame_grid
    frames = [np.full((6, 8, 3), k, dtype=np.uint8) for k in range(1, 6)]
    grid = frame_grid(frames, columns=4)
    assert grid.shape == (2 * 6 + 4, 4 * 8 + 3 * 4, 3)
    assert (grid[:6, :8] == 1).all() and (grid[10:, :8] == 5).all() and (grid[10:, 12:20] == 0).all()


# -- the multi-agent batch ----------------------------------------------------------------------
def _parallel_step(env, actions, ended):
    """One ParallelEnv step, next-step autoreset as the batch does it."""
    if ended:
        observations, _ = env.reset()
        return observations, {agent: 0.0 for agent in env.possible_agents}, False, False, None
    observations, rewards, terminations, truncations, infos = env.step(actions)
    return observations, rewards, terminations["pursuer_0"], truncations["pursuer_0"], infos["pursuer_0"]


@pytest.mark.parametrize("mode, atol", [("kinematic", 0.0), ("physics", 1e-9)])
def test_multi_agent_batch_is_b_parallel_envs_in_the_agents_order(mode, atol):
    num_envs = 3
    options = {"mode": mode, "time_limit": 2.0, "max_cycles": 15, "normalize_actions": True}
    batch = pe_mujoco.vector.MultiAgentChaseBatch(num_envs, **options)
    singles = [pe_mujoco.pettingzoo.parallel_env(**options) for _ in range(num_envs)]
    assert batch.possible_agents == singles[0].possible_agents == ["pursuer_0", "evader_0"]
    observations, _ = batch.reset(seed=4)
    for i, env in enumerate(singles):
        single, _ = env.reset(seed=4 + i)
        np.testing.assert_array_equal(observations[i], np.stack([single[a] for a in env.possible_agents]))
    ended, finished = np.zeros(num_envs, dtype=bool), 0
    policies = [ClassicalPolicy(role, GameConfig()) for role in (0, 1)]
    for play in range(40):
        observation = batch.game.observation()
        actions = np.stack([policy(observation) / limit for policy, limit in zip(policies, (0.5, 1.0))], axis=1)
        actions[:, 1] += 0.2 * np.sin(play + np.arange(num_envs))
        observations, rewards, terminations, truncations, infos = batch.step(actions[:, :, None])
        assert observations.shape[:2] == rewards.shape == (num_envs, 2)
        for i, env in enumerate(singles):
            single = _parallel_step(env, {a: actions[i, k:k + 1] for k, a in enumerate(env.possible_agents)}, ended[i])
            expected_obs = np.stack([single[0][a] for a in env.possible_agents])
            np.testing.assert_allclose(observations[i], expected_obs, rtol=0, atol=atol)
            np.testing.assert_allclose(rewards[i], [single[1][a] for a in env.possible_agents], rtol=0, atol=atol)
            assert (terminations[i], truncations[i]) == (single[2], single[3]), (play, i)
        ended = terminations | truncations
        finished += int(ended.sum())
    assert finished >= num_envs * 2
    batch.close()
    for env in singles:
        env.close()


# -- the bench ----------------------------------------------------------------------------------
def test_bench_vector_measures_both_modes_against_make_vec_and_open_loop(monkeypatch, capsys):
    import mujoco

    from pe_mujoco import cli
    from pe_mujoco.study.bench import vector as bench
    rows = bench.vector_rates(kinematic_sizes=(2, 3), physics_sizes=(2,), steps=4, rounds=2)
    assert [(row["mode"], row["num_envs"]) for row in rows] == [("kinematic", 2), ("kinematic", 3), ("physics", 2)]
    for row in rows:
        assert row["vector_steps_per_s"] > 0 and row["make_vec_steps_per_s"] > 0 and row["over_make_vec"] > 0
    assert rows[2]["over_open_loop"] > 0 and rows[2]["substeps"] >= 1
    table = bench.format_vector_rates(rows)
    assert f"MuJoCo {mujoco.__version__}" in table and table.count("\n| kinematic |") == 2
    monkeypatch.setattr(bench, "vector_rates", lambda **options: rows)          # the CLI prints the table
    assert cli.main(["bench", "--vector", "--quiet"]) == 0
    assert "| physics | 2 |" in capsys.readouterr().out
