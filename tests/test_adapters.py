"""Gymnasium and PettingZoo adapters: their own conformance tests, in both modes."""
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")
pettingzoo = pytest.importorskip("pettingzoo")

from gymnasium.utils.env_checker import check_env  # noqa: E402
from pettingzoo.test import parallel_api_test, parallel_seed_test  # noqa: E402

import pe_mujoco.gym  # noqa: E402,F401
from pe_mujoco.pettingzoo import parallel_env  # noqa: E402

MODES = ["kinematic", "physics"]
ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("mode", MODES)
def test_pettingzoo_parallel_api_and_seed_tests(mode):
    parallel_api_test(parallel_env(mode=mode, time_limit=5.0), num_cycles=60)
    parallel_seed_test(lambda: parallel_env(mode=mode, time_limit=5.0), num_cycles=60)


@pytest.mark.parametrize("mode", MODES)
def test_pettingzoo_capture_terminates_and_time_limit_truncates(mode):
    env = parallel_env(mode=mode, evader_start=(6.0, 7.0, 0.0), time_limit=40.0)
    observations, _ = env.reset(seed=0)
    steps = 0
    while env.agents:
        actions = {"pursuer_0": np.clip(observations["pursuer_0"][:1], -0.5, 0.5), "evader_0": np.clip(observations["evader_0"][:1], -1, 1)}
        observations, rewards, terminations, truncations, infos = env.step(actions)
        assert rewards["pursuer_0"] == -rewards["evader_0"]
        steps += 1
    assert terminations == {"pursuer_0": True, "evader_0": True} and truncations == {"pursuer_0": False, "evader_0": False}
    assert 180 <= steps <= 195 and infos["pursuer_0"]["captured"]
    env.close()
    env = parallel_env(mode=mode, evader_start=(6.0, 7.0, 0.0), time_limit=1.0)
    env.reset(seed=0)
    while env.agents:
        _, _, terminations, truncations, _ = env.step({a: np.zeros(1) for a in env.agents})
    assert truncations == {"pursuer_0": True, "evader_0": True} and not any(terminations.values())
    env.close()


def test_pettingzoo_renders_rgb_arrays_and_rejects_bad_actions():
    env = parallel_env(render_mode="rgb_array", render_width=160, render_height=120)
    env.reset(seed=1)
    frame = env.render()
    assert frame.shape == (120, 160, 3) and frame.std() > 5
    with pytest.raises(ValueError, match="finite"):
        env.step({"pursuer_0": [np.nan], "evader_0": [0.0]})
    with pytest.raises(ValueError, match="missing"):
        env.step({"pursuer_0": [0.0]})
    env.close()


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("env_id", ["pe_mujoco/PursuerChase-v0", "pe_mujoco/EvaderChase-v0"])
def test_gymnasium_views_pass_check_env(mode, env_id):
    env = gymnasium.make(env_id, mode=mode, time_limit=5.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")          # infinite Box bounds are intended (positions are unbounded)
        # "human" needs a display: that render check runs under Xvfb in tests/test_ecosystem.py
        check_env(env.unwrapped, skip_render_check=True)
    env.close()


def test_gymnasium_view_against_the_classical_opponent_captures():
    env = gymnasium.make("pe_mujoco/PursuerChase-v0", evader_start=(6.0, 7.0, 0.0), time_limit=40.0)
    observation, _ = env.reset(seed=0)
    done, steps = False, 0
    while not done:
        observation, reward, terminated, truncated, info = env.step(np.clip(observation[:1], -0.5, 0.5))
        done, steps = terminated or truncated, steps + 1
    assert terminated and info["captured"] and 180 <= steps <= 195
    env.close()


def test_gymnasium_opponent_can_be_a_saved_policy(tmp_path):
    from pe_mujoco import GameConfig
    from pe_mujoco.control.policy_files import save_controller
    params = np.array([-1.0, 0.0, 1.0, -1.0, 0.0, 1.0] + [0.4] * 6 + [0.0] * 9)        # runs straight
    save_controller(tmp_path / "evader.json", 1, params, GameConfig(), "test")
    env = gymnasium.make("pe_mujoco/PursuerChase-v0", opponent=str(tmp_path / "evader.json"), evader_start=(3.0, 0.0, 0.0))
    env.reset(seed=0)
    for _ in range(5):
        observation, *_ = env.step(np.zeros(1))
    assert observation[7] == pytest.approx(0.0, abs=1e-9)            # the evader kept to the x axis
    env.close()


@pytest.mark.parametrize("script, args, expected", [
    ("gym_random_search.py", ["--iterations", "3", "--episodes", "1", "--time-limit", "5"], "best gains"),
    ("pettingzoo_tabular_q.py", ["--episodes", "3", "--time-limit", "5"], "3 episodes"),
])
def test_example_scripts_run_at_a_tiny_scale(script, args, expected):
    result = subprocess.run([sys.executable, str(ROOT / "experiments" / script), *args], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    assert expected in result.stdout
