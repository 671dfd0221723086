"""SB3's VecEnv over one BatchedGame steps as SB3's own DummyVecEnv of Monitor-wrapped single envs."""
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from stable_baselines3.common.monitor import Monitor  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize  # noqa: E402

import pe_mujoco.gym  # noqa: E402
from pe_mujoco.vector import SB3VecEnv  # noqa: E402

OPTIONS = {"learner": "pursuer", "normalize_actions": True, "observation": "relative", "dtype": np.float32,
           "time_limit": 2.0}


def _same_infos(got: list, expected: list, where: str) -> None:
    assert len(got) == len(expected)
    for i, (a, b) in enumerate(zip(got, expected)):
        assert set(a) == set(b), (where, i, sorted(a), sorted(b))
        for key, value in b.items():
            if key == "terminal_observation":
                np.testing.assert_array_equal(a[key], value, err_msg=f"{where} {i}")
            elif key == "episode":
                assert (a[key]["r"], a[key]["l"]) == (value["r"], value["l"]), (where, i)
            else:
                assert a[key] == value and type(a[key]) is type(value), (where, i, key, a[key], value)


@pytest.mark.parametrize("mode", ["kinematic", "physics"])
def test_sb3_vec_env_steps_as_dummy_vec_env_of_monitored_single_envs(mode):
    num_envs = 3
    batched = SB3VecEnv(num_envs=num_envs, mode=mode, **OPTIONS)
    reference = DummyVecEnv([lambda: Monitor(pe_mujoco.gym.ChaseEnv(mode=mode, **OPTIONS))] * num_envs)
    for venv in (batched, reference):
        venv.seed(5)
    np.testing.assert_array_equal(batched.reset(), reference.reset())
    rng = np.random.default_rng(0)
    dones = 0
    for play in range(45):
        actions = rng.uniform(-1, 1, (num_envs, 1)).astype(np.float32)
        actions[play % num_envs] = 1.0              # one game turns hard: the games end at different plays
        got, expected = batched.step(actions), reference.step(actions)
        np.testing.assert_allclose(got[0], expected[0], rtol=0, atol=0 if mode == "kinematic" else 1e-6)
        np.testing.assert_array_equal(got[1], expected[1]) if mode == "kinematic" else \
            np.testing.assert_allclose(got[1], expected[1], rtol=1e-6, atol=1e-6)
        assert got[1].dtype == expected[1].dtype
        np.testing.assert_array_equal(got[2], expected[2])
        if mode == "kinematic":
            _same_infos(got[3], expected[3], f"step {play}")
        dones += int(got[2].sum())
    assert dones >= num_envs * 2
    batched.close()
    reference.close()


def test_ppo_trains_on_the_batched_game_with_vec_normalize():
    from stable_baselines3 import PPO
    venv = VecNormalize(SB3VecEnv(num_envs=64, **OPTIONS), norm_obs=True, norm_reward=True)
    model = PPO("MlpPolicy", venv, n_steps=8, batch_size=128, n_epochs=1, seed=0, device="cpu",
                policy_kwargs={"net_arch": [8]})
    model.learn(total_timesteps=1024)
    assert model.num_timesteps >= 1024
    venv.close()


def test_the_adapter_refuses_a_next_step_vector_env():
    from pe_mujoco.vector import ChaseVectorEnv
    with pytest.raises(ValueError, match="same_step"):
        SB3VecEnv(ChaseVectorEnv(2))
