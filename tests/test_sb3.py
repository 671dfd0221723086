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


def test_the_seeds_driver_scores_each_budget_on_the_same_held_out_starts_and_aggregates_by_hand(tmp_path):
    sys.path.insert(0, str(SCRIPT.parent))
    import sb3_ppo
    import sb3_ppo_seeds

    from pe_mujoco.control.policy_files import load_policy
    from pe_mujoco.core.files import read_json
    tiny = ["--envs", "2", "--n-steps", "32", "--batch-size", "32", "--net", "8,8", "--time-limit", "3",
            "--eval-starts", "3"]
    out = tmp_path / "seeds"
    assert sb3_ppo_seeds.main(["--out", str(out), "--seeds", "2", "--timesteps", "128", "--eval-at", "64",
                               "--eval-mode", "kinematic", "--", *tiny]) == 0
    summary = read_json(out / "summary.json")
    assert [budget["steps"] for budget in summary["budgets"]] == [64, 128]
    for budget in summary["budgets"]:
        entry = budget["modes"]["kinematic"]
        rates = [next(p for p in read_json(out / f"seed_{s}.json")["checkpoints"] if p["steps"] == budget["steps"])
                 ["held_out"]["kinematic"]["capture_rate"] for s in (0, 1)]
        assert entry["per_seed"] == rates and entry["rate"]["mean"] == pytest.approx(np.mean(rates))
        assert entry["every_seed_reaches_classical"] == all(r >= entry["classical"] for r in rates)
    # the checkpoint's saved policy, played again on the same starts, scores what was recorded
    seed0 = read_json(out / "seed_0.json")
    policy = load_policy(str(out / "ppo_pursuer_seed0_64.json"), 0, GameConfig())
    again = sb3_ppo.evaluate(policy, "pursuer", "kinematic", "classical", 3, 3.0, seed=10_000)
    assert again == seed0["checkpoints"][0]["held_out"]["kinematic"]
    assert seed0["compare"]["kinematic"]["classical"]["capture_rate"] == summary["budgets"][0]["modes"]["kinematic"]["classical"]
    assert "| 64 |" in (out / "summary.md").read_text()
    before = (out / "seed_1.json").stat().st_mtime_ns               # a second call runs no finished seed again
    assert sb3_ppo_seeds.main(["--out", str(out), "--seeds", "2", "--timesteps", "128", "--eval-at", "64",
                               "--eval-mode", "kinematic", "--", *tiny]) == 0
    assert (out / "seed_1.json").stat().st_mtime_ns == before


@pytest.mark.parametrize("eval_at", ["64,abc", "0", "128", "500"])
def test_bad_checkpoints_are_refused_before_training(tmp_path, eval_at):
    result = subprocess.run([sys.executable, str(SCRIPT), "--timesteps", "128", "--eval-at", eval_at,
                             "--out", str(tmp_path / "p.json")], capture_output=True, text=True, timeout=120)
    assert result.returncode == 1 and "--eval-at" in result.stderr and "Traceback" not in result.stderr
    assert not (tmp_path / "p.json").exists()


def test_a_checkpoint_is_the_policy_a_shorter_run_ends_with_and_scoring_it_changes_no_training(tmp_path):
    tiny = ["--envs", "2", "--n-steps", "32", "--batch-size", "16", "--net", "8,8", "--time-limit", "3",
            "--eval-starts", "2", "--eval-mode", "kinematic"]
    runs = {"short": ["--timesteps", "128"], "long": ["--timesteps", "256"],
            "scored": ["--timesteps", "256", "--eval-at", "100"]}            # 100 steps: scored after the update at 128
    for name, extra in runs.items():
        result = subprocess.run([sys.executable, str(SCRIPT), *tiny, *extra, "--out", str(tmp_path / f"{name}.json")],
                                capture_output=True, text=True, timeout=300)
        assert result.returncode == 0, result.stderr
    from pe_mujoco.core.files import read_json
    assert read_json(tmp_path / "scored_128.json") == read_json(tmp_path / "short.json")     # bit for bit
    assert read_json(tmp_path / "scored.json") == read_json(tmp_path / "long.json")
    assert read_json(tmp_path / "short.json") != read_json(tmp_path / "long.json")          # it did train on
