"""The Stable-Baselines3 baseline at a tiny scale: the saved policy file, loaded through pe_mujoco's
policy loader (what `play --pursuer FILE` plays), acts as the trained model's deterministic action."""
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import pe_mujoco.gym  # noqa: E402
from pe_mujoco import GameConfig  # noqa: E402

SCRIPT = Path(__file__).resolve().parents[1] / "experiments" / "sb3_ppo.py"


@pytest.mark.parametrize("observation, use_sde", [("relative", True), ("absolute", False)])
def test_saved_sb3_policy_is_the_models_deterministic_action(tmp_path, observation, use_sde):
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from pe_mujoco.control.policy_files import load_policy, save_sb3_policy

    def make():
        return pe_mujoco.gym.ChaseEnv(learner="pursuer", normalize_actions=True, observation=observation,
                                      dtype=np.float32, time_limit=3.0)

    venv = VecNormalize(DummyVecEnv([make, make]), norm_obs=True, norm_reward=True, clip_obs=5.0)
    model = PPO("MlpPolicy", venv, n_steps=64, batch_size=64, n_epochs=2, seed=0, device="cpu", use_sde=use_sde,
                sde_sample_freq=4 if use_sde else -1,
                policy_kwargs={"log_std_init": -1.0, "net_arch": {"pi": [16, 16], "vf": [16]}})
    model.learn(total_timesteps=256)
    path = save_sb3_policy(tmp_path / "ppo_pursuer.json", 0, model, GameConfig(), observation=observation,
                           normalize_actions=True, vec_normalize=venv)
    policy = load_policy(str(path), 0, GameConfig())
    env = make()
    observation_vector, _ = env.reset(seed=3, options={"evader_start": (1.0, 2.5, 0.0)})
    for play in range(30):
        expected, _ = model.predict(venv.normalize_obs(observation_vector[None]), deterministic=True)
        steering = policy(env.env.task.game.observation())                   # rad
        assert steering.shape == (1,) and abs(steering[0]) <= 0.5
        assert steering[0] / 0.5 == pytest.approx(float(expected[0, 0]), abs=1e-5), play
        # an action the model would not take, so that the observations cover saturated steering too
        observation_vector, _, terminated, truncated, _ = env.step(np.array([np.sin(play)], dtype=np.float32))
        if terminated or truncated:
            observation_vector, _ = env.reset(seed=play)
    env.close()


def test_sb3_ppo_script_saves_a_policy_that_play_loads(tmp_path):
    out = tmp_path / "ppo_pursuer.json"
    result = subprocess.run([sys.executable, str(SCRIPT), "--timesteps", "128", "--envs", "2", "--n-steps", "32",
                             "--batch-size", "32", "--net", "16,16", "--use-sde", "--time-limit", "2", "--eval-starts", "2",
                             "--eval-mode", "kinematic", "physics", "--out", str(out)],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    assert "held-out (kinematic, 2 random starts, opponent classical): ppo: captured" in result.stdout
    assert "held-out (physics, 2 random starts, opponent classical): ppo: captured" in result.stdout
    assert "same starts: classical: captured" in result.stdout
    worst = float(result.stdout.split("max |difference| ")[1].split()[0])
    assert worst < 1e-5, result.stdout
    from pe_mujoco.control.policy_files import load_policy
    from pe_mujoco.core.game import BatchedGame
    policy = load_policy(str(out), 0, GameConfig())
    game = BatchedGame(GameConfig(), 3, "kinematic")
    game.reset(np.array([[5.0, 1.0, 0.0], [-3.0, 4.0, 0.0], [2.0, -6.0, 0.0]]), max_plays=5)
    steering = policy(game.observation())                       # batched, within the pursuer's limit
    assert steering.shape == (3,) and np.all(np.abs(steering) <= 0.5)
