"""The ecosystem's habits (issue 13): PettingZoo's module conventions and tests, the learners'
options, SuperSuit, the single-agent dm_control view with dm_control's wrappers, Gymnasium after
the end of an episode, and MuJoCo's live viewer (under Xvfb)."""
import gc
import math
import os
import shutil
import subprocess
import sys
import types
import weakref
from functools import partial
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("gymnasium")
pytest.importorskip("pettingzoo")

from absl.testing import absltest  # noqa: E402
from dm_env import specs, test_utils  # noqa: E402
from pettingzoo.test import api_test, max_cycles_test, parallel_api_test, parallel_seed_test, seed_test  # noqa: E402
from pettingzoo.test.state_test import state_test  # noqa: E402

import pe_mujoco.gym  # noqa: E402,F401
from pe_mujoco import pettingzoo as chase  # noqa: E402
from pe_mujoco import suite  # noqa: E402

MODES = ["kinematic", "physics"]
T = 0.1                                   # control period
TURN_P = math.tan(0.5) * T                # pursuer's heading change in one period at full lock (V = R = 1)
TURN_E = 0.5 * math.tan(1.0) * T          # evader's (V = 0.5, R = 1)


def module_for(mode):
    """pe_mujoco.pettingzoo with `mode` fixed, for tests that take a module (max_cycles_test)."""
    return types.SimpleNamespace(parallel_env=partial(chase.parallel_env, mode=mode), env=partial(chase.env, mode=mode))


# -- 1. PettingZoo conventions ----------------------------------------------------------------------
@pytest.mark.parametrize("mode", MODES)
def test_aec_env_passes_api_seed_and_state_tests(mode):
    api_test(chase.env(mode=mode, time_limit=3.0), num_cycles=40)
    seed_test(partial(chase.env, mode=mode, time_limit=3.0), num_cycles=40)
    state_test(chase.env(mode=mode, time_limit=3.0), chase.parallel_env(mode=mode, time_limit=3.0), num_cycles=10)


@pytest.mark.parametrize("mode", MODES)
def test_max_cycles_test_and_parallel_tests_with_learner_options(mode):
    max_cycles_test(chase if mode == "kinematic" else module_for(mode))     # the module itself, as PettingZoo calls it
    options = dict(mode=mode, time_limit=3.0, normalize_actions=True, observation="relative", dtype=np.float32)
    parallel_api_test(chase.parallel_env(**options), num_cycles=40)
    parallel_seed_test(partial(chase.parallel_env, **options), num_cycles=40)


def test_module_exposes_env_raw_env_and_parallel_env():
    from pettingzoo import AECEnv, ParallelEnv
    assert isinstance(chase.env(), AECEnv) and isinstance(chase.raw_env(), AECEnv)
    assert isinstance(chase.parallel_env(), ParallelEnv)
    assert chase.env().unwrapped is not None and chase.raw_env().state_space.shape == (11,)


def test_max_cycles_truncates_before_the_time_limit():
    env = chase.parallel_env(max_cycles=7, evader_start=(6.0, 7.0, 0.0))
    env.reset(seed=0)
    steps = 0
    while env.agents:
        _, _, terminations, truncations, infos = env.step({a: np.zeros(1) for a in env.agents})
        steps += 1
    assert steps == 7 and all(truncations.values()) and not any(terminations.values())
    assert infos["pursuer_0"]["time"] == pytest.approx(0.7)
    with pytest.raises(ValueError, match="max_cycles"):
        chase.parallel_env(max_cycles=0)


def test_state_is_the_global_state_of_the_game():
    env = chase.parallel_env(evader_start=(6.0, 7.0, 0.0))
    env.reset(seed=0)
    state = env.state()
    assert env.state_space.contains(state)
    np.testing.assert_allclose(state[:6], [0, 0, 0, 6, 7, 0], atol=1e-9)
    assert state[6] == pytest.approx(math.atan2(7, 6)) and state[10] == pytest.approx(math.hypot(6, 7))
    env.step({"pursuer_0": [0.5], "evader_0": [1.0]})
    assert env.state()[2] == pytest.approx(TURN_P, rel=1e-6) and env.state()[5] == pytest.approx(TURN_E, rel=1e-6)


@pytest.mark.parametrize("mode", MODES)
def test_reset_options_set_the_start_for_that_episode_only(mode):
    env = chase.parallel_env(mode=mode)
    observations, _ = env.reset(seed=3, options={"evader_start": (4.0, -3.0, 1.0)})
    np.testing.assert_allclose(observations["evader_0"][3:6], [4.0, -3.0, 1.0], atol=1e-6)
    assert observations["pursuer_0"][2] == pytest.approx(5.0)
    observations, _ = env.reset(seed=3)              # back to the random starts: 2 to 10 m, heading 0
    assert not np.allclose(observations["evader_0"][3:5], [4.0, -3.0])
    assert 2.0 <= observations["pursuer_0"][2] <= 10.0 and observations["evader_0"][5] == pytest.approx(0.0, abs=1e-6)
    with pytest.raises(ValueError, match="evader_start"):
        env.reset(options={"evader_start": (1.0, 2.0)})
    env.close()


def test_unknown_agents_and_keywords_are_named():
    env = chase.parallel_env()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"unknown agent.*'pilot'.*\['pursuer_0', 'evader_0'\]"):
        env.step({"pursuer_0": [0.0], "evader_0": [0.0], "pilot": [0.0]})
    with pytest.raises(KeyError, match="pilot"):
        env.action_space("pilot")
    for make in (chase.parallel_env, chase.env, chase.raw_env):
        with pytest.raises(TypeError, match=r"'time_limt' \(did you mean 'time_limit'\?\); allowed: .*max_cycles.*time_limit"):
            make(time_limt=5)
    with pytest.raises(TypeError, match=r"'normalise_actions' \(did you mean 'normalize_actions'\?\)"):
        pe_mujoco.gym.ChaseEnv(normalise_actions=True)
    chase.parallel_env(time_limit=5, capture_radius=0.2, control_timestep=0.05)     # real ones pass


@pytest.mark.parametrize("mode", MODES)
def test_use_after_close_is_refused_in_both_modes(mode):
    env = chase.parallel_env(mode=mode, time_limit=2.0)
    env.reset(seed=0)
    env.close()
    env.close()                                      # twice is fine
    for call in (lambda: env.reset(seed=0), lambda: env.step({"pursuer_0": [0.0], "evader_0": [0.0]}), env.state, env.render):
        with pytest.raises(RuntimeError, match=r"after close\(\)"):
            call()
    gym_env = pe_mujoco.gym.ChaseEnv(mode=mode)
    gym_env.close()
    with pytest.raises(RuntimeError, match=r"reset\(\) was called after close\(\)"):
        gym_env.reset()


@pytest.mark.parametrize("mode", MODES)
def test_no_cache_keeps_a_closed_env_alive(mode):
    env = chase.parallel_env(mode=mode)
    env.observation_space("pursuer_0"), env.action_space("evader_0")
    assert env.action_space("evader_0") is env.action_space("evader_0")       # stable, so seeding it works
    ref = weakref.ref(env)
    env.close()
    del env
    gc.collect()
    assert ref() is None


def test_render_fps_follows_the_control_period():
    assert chase.parallel_env(control_timestep=0.05).metadata["render_fps"] == pytest.approx(20.0)
    assert chase.parallel_env().metadata["render_fps"] == pytest.approx(10.0)
    assert pe_mujoco.gym.ChaseEnv(control_timestep=0.25).metadata["render_fps"] == pytest.approx(4.0)
    assert chase.ChaseParallelEnv.metadata["render_fps"] == 10     # the class's own is untouched


# -- 2. Options for learners -------------------------------------------------------------------------
def test_normalized_actions_scale_to_each_robots_limit():
    env = chase.parallel_env(normalize_actions=True, evader_start=(6.0, 7.0, 0.0))
    for agent in env.possible_agents:
        space = env.action_space(agent)
        assert space.low[0] == -1.0 and space.high[0] == 1.0
    env.reset(seed=0)
    env.step({"pursuer_0": [1.0], "evader_0": [-1.0]})
    state = env.state()
    assert state[2] == pytest.approx(TURN_P, rel=1e-6) and state[5] == pytest.approx(-TURN_E, rel=1e-6)
    env.step({"pursuer_0": [0.5], "evader_0": [0.5]})     # half of each limit: 0.25 rad, 0.5 rad
    state = env.state()
    assert state[2] == pytest.approx(TURN_P + math.tan(0.25) * T, rel=1e-6)
    assert state[5] == pytest.approx(-TURN_E + 0.5 * math.tan(0.5) * T, rel=1e-6)
    default = chase.parallel_env()
    assert default.action_space("pursuer_0").high[0] == 0.5 and default.action_space("evader_0").high[0] == 1.0


def test_relative_observations_are_egocentric():
    env = chase.parallel_env(observation="relative", evader_start=(6.0, 7.0, math.pi / 2))
    observations, _ = env.reset(seed=0)
    pursuer, evader = observations["pursuer_0"], observations["evader_0"]
    assert pursuer.shape == (4,) and env.observation_space("pursuer_0").contains(pursuer)
    assert pursuer[0] == pytest.approx(math.atan2(7, 6)) and pursuer[2] == pytest.approx(math.hypot(6, 7))
    assert pursuer[3] == pytest.approx(math.pi / 2) and evader[3] == pytest.approx(-math.pi / 2)
    shifted = chase.parallel_env(observation="relative", pursuer_start=(10.0, -5.0, 0.0), evader_start=(16.0, 2.0, math.pi / 2))
    moved, _ = shifted.reset(seed=0)
    for _ in range(5):
        actions = {"pursuer_0": [0.3], "evader_0": [-0.7]}
        observations, *_ = env.step(actions)
        moved, *_ = shifted.step(actions)
    for agent in env.possible_agents:                 # no absolute position in them: a shifted game looks the same
        np.testing.assert_allclose(observations[agent], moved[agent], atol=1e-9)
    with pytest.raises(ValueError, match="observation must be one of"):
        chase.parallel_env(observation="egocentric")


@pytest.mark.parametrize("mode", MODES)
def test_float32_observations_and_state(mode):
    env = chase.parallel_env(mode=mode, dtype=np.float32, normalize_actions=True)
    observations, _ = env.reset(seed=0)
    assert all(o.dtype == np.float32 for o in observations.values()) and env.state().dtype == np.float32
    observations, *_ = env.step({a: env.action_space(a).sample() for a in env.agents})
    assert all(env.observation_space(a).contains(o) for a, o in observations.items())
    assert env.action_space("pursuer_0").dtype == np.float32


def _vec_env(mode, copies, seed=0):
    ss = pytest.importorskip("supersuit")
    env = chase.parallel_env(mode=mode, normalize_actions=True, observation="relative", dtype=np.float32, time_limit=2.0)
    vec = ss.pettingzoo_env_to_vec_env_v1(env)
    return ss.concat_vec_envs_v1(vec, copies, num_cpus=0, base_class="gymnasium")


@pytest.mark.parametrize("mode", MODES)
def test_supersuit_pettingzoo_env_to_vec_env(mode):
    ss = pytest.importorskip("supersuit")
    env = chase.parallel_env(mode=mode, normalize_actions=True, observation="relative", dtype=np.float32, time_limit=2.0)
    vec = ss.pettingzoo_env_to_vec_env_v1(env)
    assert vec.num_envs == 2 and vec.observation_space.shape == (4,) and vec.action_space.high[0] == 1.0
    observations, _ = vec.reset(seed=0)
    reference = chase.parallel_env(mode=mode, normalize_actions=True, observation="relative", dtype=np.float32, time_limit=2.0)
    expected, _ = reference.reset(seed=0)
    for _ in range(4):
        observations, rewards, *_ = vec.step(np.array([[1.0], [-0.5]], np.float32))
        expected, expected_rewards, *_ = reference.step({"pursuer_0": [1.0], "evader_0": [-0.5]})
    np.testing.assert_allclose(observations, np.stack([expected["pursuer_0"], expected["evader_0"]]), rtol=1e-6)
    assert rewards[0] == pytest.approx(expected_rewards["pursuer_0"]) and rewards[0] == pytest.approx(-rewards[1])
    vec.close()


@pytest.mark.parametrize("mode", MODES)
def test_supersuit_concat_vec_envs(mode):           # concat_vec_envs copies the env: physics envs pickle
    vec = _vec_env(mode, copies=2)
    observations, _ = vec.reset(seed=0)
    assert observations.shape == (4, 4) and observations.dtype == np.float32
    done = np.zeros(4, bool)
    for _ in range(25):                                 # 2 s time limit = 20 periods, then it restarts
        observations, rewards, terminations, truncations, _ = vec.step(np.zeros((4, 1), np.float32))
        done |= np.asarray(truncations, bool)
    assert done.all() and observations.shape == (4, 4)
    vec.close()


# -- 3. The single-agent dm_control view ---------------------------------------------------------------
def test_single_agent_view_specs_and_a_classical_game():
    env = suite.load(mode="kinematic", agent="pursuer", opponent="classical", evader_start=(6.0, 7.0, 0.0))
    action_spec = env.action_spec()
    assert isinstance(action_spec, specs.BoundedArray) and action_spec.shape == (1,) and float(action_spec.maximum) == 0.5
    assert set(env.observation_spec()) == {"delta", "delta_rate", "distance", "pose", "opponent_position"}
    assert float(suite.load(agent="evader").action_spec().maximum) == 1.0
    timestep, steps = env.reset(), 0
    while not timestep.last():
        timestep = env.step(np.clip(timestep.observation["delta"], -0.5, 0.5))
        steps += 1
    assert timestep.discount == 0.0 and 180 <= steps <= 195 and timestep.reward > 0      # captured at about 18.4 s
    env.close()
    two_agent = suite.load()                           # without agent: the two-agent task as before
    assert isinstance(two_agent.action_spec(), list) and len(two_agent.action_spec()) == 2
    with pytest.raises(ValueError, match="agent"):
        suite.load(opponent="classical")
    with pytest.raises(ValueError, match="agent must be one of"):
        suite.load(agent="referee")


def test_single_agent_opponents_file_and_object(tmp_path):
    from pe_mujoco import GameConfig
    from pe_mujoco.control.policy_files import save_controller
    params = np.array([-1.0, 0.0, 1.0, -1.0, 0.0, 1.0] + [0.4] * 6 + [0.0] * 9)        # fuzzy controller that runs straight
    save_controller(tmp_path / "evader.json", 1, params, GameConfig(), "test")
    straight = lambda observation: np.zeros(len(observation.distance))               # noqa: E731
    for opponent in (str(tmp_path / "evader.json"), tmp_path / "evader.json", straight):
        env = suite.load(agent="pursuer", opponent=opponent, evader_start=(3.0, 0.0, 0.0))
        env.reset()
        for _ in range(5):
            timestep = env.step(np.zeros(1))
        np.testing.assert_allclose(timestep.observation["opponent_position"], [3.0 + 5 * 0.05, 0.0], atol=1e-6)
    with pytest.raises(ValueError, match="opponent"):
        suite.load(agent="pursuer", opponent=42)


class _SingleAgentConformance(test_utils.EnvironmentTestMixin):
    mode = "kinematic"

    def make_object_under_test(self):
        return suite.load(mode=self.mode, agent="evader", opponent="classical", time_limit=3.0)


class TestSingleAgentKinematic(_SingleAgentConformance, absltest.TestCase):
    mode = "kinematic"


class TestSingleAgentPhysics(_SingleAgentConformance, absltest.TestCase):
    mode = "physics"


@pytest.mark.parametrize("mode", MODES)
def test_dm_control_pixels_wrapper(mode):
    from dm_control.suite.wrappers import pixels
    env = pixels.Wrapper(suite.load(mode=mode, agent="pursuer", evader_start=(3.0, 2.0, 0.0)), pixels_only=False,
                         render_kwargs={"height": 48, "width": 64, "camera_id": "top"})
    spec = env.observation_spec()
    assert spec["pixels"].shape == (48, 64, 3) and "delta" in spec
    timestep = env.reset()
    frame = timestep.observation["pixels"]
    assert frame.shape == (48, 64, 3) and frame.dtype == np.uint8 and frame.std() > 5
    frame2 = env.step(np.zeros(1)).observation["pixels"]
    assert frame2.shape == frame.shape


def test_dm_control_action_scale_and_noise_wrappers():
    from dm_control.suite.wrappers import action_noise, action_scale
    env = action_scale.Wrapper(suite.load(agent="pursuer", evader_start=(6.0, 7.0, 0.0)), minimum=-1.0, maximum=1.0)
    env.reset()
    env.step(np.ones(1))                               # 1 of [-1, 1] -> the pursuer's 0.5 rad
    assert env.physics.car_pose("pursuer")[2] == pytest.approx(TURN_P, rel=1e-6)
    quiet = action_noise.Wrapper(suite.load(agent="evader", evader_start=(6.0, 7.0, 0.0), random=1), scale=0.0)
    noisy = action_noise.Wrapper(suite.load(agent="evader", evader_start=(6.0, 7.0, 0.0), random=1), scale=0.5)
    quiet.reset(), noisy.reset()
    for _ in range(3):
        quiet.step(np.full(1, 0.2)), noisy.step(np.full(1, 0.2))
    assert quiet.physics.car_pose("evader")[2] == pytest.approx(3 * 0.5 * math.tan(0.2) * T, rel=1e-6)
    assert noisy.physics.car_pose("evader")[2] != pytest.approx(quiet.physics.car_pose("evader")[2], rel=1e-3)
    assert abs(noisy.physics.car_pose("evader")[2]) <= 3 * 0.5 * math.tan(1.0) * T + 1e-9   # noise is clipped to the limit


# -- 4. Gymnasium after the end ----------------------------------------------------------------------
@pytest.mark.parametrize("mode", MODES)
def test_gymnasium_step_after_the_end_raises_until_reset(mode):
    import gymnasium
    env = gymnasium.make("pe_mujoco/PursuerChase-v0", mode=mode, time_limit=0.5).unwrapped
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(1))                          # before the first reset
    env.reset(seed=0)
    truncated = False
    for _ in range(5):
        _, _, terminated, truncated, _ = env.step(np.zeros(1))
    assert truncated and not terminated
    with pytest.raises(RuntimeError, match=r"episode ended.*call reset\(\)"):
        env.step(np.zeros(1))
    env.reset(seed=0)
    env.step(np.zeros(1))                              # playable again
    captured = gymnasium.make("pe_mujoco/PursuerChase-v0", evader_start=(0.5, 0.0, 0.0), time_limit=10.0).unwrapped
    captured.reset(seed=0)
    terminated = False
    while not terminated:
        _, _, terminated, truncated, _ = captured.step(np.zeros(1))
        assert not truncated
    with pytest.raises(RuntimeError, match="episode ended"):
        captured.step(np.zeros(1))


def test_gymnasium_learner_options():
    env = pe_mujoco.gym.ChaseEnv(learner="pursuer", normalize_actions=True, observation="relative", dtype=np.float32,
                                 evader_start=(6.0, 7.0, 0.0))
    observation, _ = env.reset(seed=0)
    assert observation.shape == (4,) and observation.dtype == np.float32 and env.action_space.high[0] == 1.0
    env.step(np.ones(1, np.float32))                   # 1 -> the pursuer's limit, 0.5 rad
    assert env.env.physics.car_pose("pursuer")[2] == pytest.approx(TURN_P, rel=1e-5)
    observation, _ = env.reset(options={"evader_start": (1.0, 1.0, 0.0)})
    assert observation[2] == pytest.approx(math.sqrt(2), rel=1e-6)


# -- 5. MuJoCo's viewer ------------------------------------------------------------------------------
def test_human_mode_without_a_display_fails_in_one_line(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    env = chase.parallel_env(render_mode="human")
    with pytest.raises(RuntimeError, match="DISPLAY is not set") as error:
        env.reset(seed=0)
    assert "\n" not in str(error.value)
    env.close()
    from pe_mujoco import GameConfig
    from pe_mujoco.control.policies import ClassicalPolicy
    from pe_mujoco.envs.viewer import run_viewer
    with pytest.raises(RuntimeError, match="DISPLAY"):
        run_viewer(ClassicalPolicy(0, GameConfig()), ClassicalPolicy(1, GameConfig()))


XVFB_SCRIPT = r'''
import os, sys, time, warnings
import numpy as np
from functools import partial
from PIL import ImageGrab
from pettingzoo.test import render_test
import gymnasium
from gymnasium.utils.env_checker import check_env
import pe_mujoco.gym
from pe_mujoco import pettingzoo as chase, GameConfig
from pe_mujoco.envs.viewer import run_viewer
from pe_mujoco.control.policies import ClassicalPolicy, SharpTurnEvader

for mode in sys.argv[1:]:
    render_test(partial(chase.env, mode=mode, time_limit=3.0))
    render_test(partial(chase.env, mode=mode, pursuers=2, evaders=2, time_limit=1.0))       # a team too
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        check_env(gymnasium.make("pe_mujoco/PursuerChase-v0", mode=mode, time_limit=1.0, render_mode="human").unwrapped)
    print("render tests passed", mode, flush=True)

game = GameConfig()
shots, stamps = [], {}
def grab(viewer, plays):
    stamps[plays] = time.perf_counter()
    if plays == 10:
        shots.append(np.asarray(ImageGrab.grab(xdisplay=os.environ["DISPLAY"]).convert("RGB")).astype(int))
        stamps[plays] = time.perf_counter()       # the grab's own time is not the viewer's
result = run_viewer(ClassicalPolicy(0, game), SharpTurnEvader(game), mode=sys.argv[1], evader_start=(3.0, 2.0, 0.0), game=game,
                    max_plays=20, on_step=grab)
elapsed = stamps[20] - stamps[10]
image = shots[0]
r, g, b = image[..., 0], image[..., 1], image[..., 2]
red = np.argwhere((r > g + 60) & (r > b + 60))
blue = np.argwhere((b > r + 60) & (b > g + 30))
print("plays", result["plays"], "elapsed", round(elapsed, 2), "red", len(red), "blue", len(blue), flush=True)
print("red_centre", *red.mean(axis=0), "blue_centre", *blue.mean(axis=0), flush=True)
os._exit(0)          # skip the GL teardown at interpreter exit (the viewer thread's context)
'''


@pytest.mark.parametrize("mode", ["kinematic", pytest.param("physics", marks=pytest.mark.slow)])
def test_viewer_under_xvfb_draws_the_chase(tmp_path, mode):
    if shutil.which("xvfb-run") is None:
        pytest.skip("Xvfb is not installed (apt-get install xvfb)")
    from PIL import features
    if not features.check("xcb"):
        pytest.skip("Pillow has no X11 screen grab here")
    script = tmp_path / "viewer_check.py"
    script.write_text(XVFB_SCRIPT)
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    result = subprocess.run(["xvfb-run", "-a", "-s", "-screen 0 800x600x24", sys.executable, str(script), mode],
                            capture_output=True, text=True, timeout=300, env=env)
    assert result.returncode == 0, result.stdout + result.stderr
    lines = dict((line.split()[0], line.split()[1:]) for line in result.stdout.splitlines() if line.strip())
    assert "render" in lines                                  # render_test and check_env passed with "human"
    values = dict(zip(lines["plays"][1::2], map(float, lines["plays"][2::2])))
    assert int(lines["plays"][0]) == 20
    assert 0.95 <= values["elapsed"] <= 3.0                 # real time: plays 10 to 20 are 10 periods of 0.1 s
    assert values["red"] > 200 and values["blue"] > 200      # both cars are drawn (pursuer red, evader blue)
    centre = lines["red_centre"]
    red_row, red_col = float(centre[0]), float(centre[1])
    blue_row, blue_col = float(centre[3]), float(centre[4])
    assert red_col < blue_col and red_row > blue_row         # top view: the evader is up and to the right (3, 2)


# -- 6. Gymnasium's RecordVideo (the [video] extra) ---------------------------------------------------
def test_gymnasium_record_video(tmp_path):
    pytest.importorskip("moviepy")
    import gymnasium
    from gymnasium.wrappers import RecordVideo
    env = gymnasium.make("pe_mujoco/PursuerChase-v0", render_mode="rgb_array", render_width=96, render_height=64,
                         time_limit=1.0)
    env = RecordVideo(env, str(tmp_path), episode_trigger=lambda episode: True, disable_logger=True)
    env.reset(seed=0)
    done = False
    while not done:
        _, _, terminated, truncated, _ = env.step(np.zeros(1))
        done = terminated or truncated
    env.close()
    videos = list(tmp_path.glob("*.mp4"))
    assert len(videos) == 1 and videos[0].stat().st_size > 1000
    import imageio.v3 as iio
    frames = iio.imread(videos[0])
    assert frames.shape[1:] == (64, 96, 3) and 10 <= len(frames) <= 12          # 1 s at 10 fps, plus the first


# -- 7. The deep-RL baseline (the [rl] extra) ---------------------------------------------------------
@pytest.mark.parametrize("observation", ["absolute", "relative"])
@pytest.mark.parametrize("learner", ["pursuer", "evader"])
def test_sb3_policy_sees_what_the_adapters_give(learner, observation):
    from pe_mujoco.control.sb3_policy import observation_vectors
    env = pe_mujoco.gym.ChaseEnv(learner=learner, observation=observation, evader_start=(6.0, 7.0, 0.5))
    seen, _ = env.reset(seed=0)
    role = 0 if learner == "pursuer" else 1
    for _ in range(3):
        np.testing.assert_allclose(observation_vectors(env.env.task.game.observation(), role, observation)[0], seen, atol=1e-12)
        seen, *_ = env.step(np.full(1, 0.3))


def test_sb3_exported_policy_acts_as_the_model(tmp_path):
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from pe_mujoco import GameConfig
    from pe_mujoco.control.policy_files import load_policy, save_sb3_policy
    make = lambda: pe_mujoco.gym.ChaseEnv(learner="evader", normalize_actions=True, observation="relative",   # noqa: E731
                                          dtype=np.float32, time_limit=2.0)
    venv = VecNormalize(DummyVecEnv([make, make]), norm_obs=True, norm_reward=True)
    model = PPO("MlpPolicy", venv, n_steps=32, batch_size=32, n_epochs=1, seed=0, device="cpu")
    model.learn(total_timesteps=64)
    path = save_sb3_policy(tmp_path / "ppo_evader.json", 1, model, GameConfig(), observation="relative",
                           normalize_actions=True, vec_normalize=venv)
    policy = load_policy(str(path), 1, GameConfig())
    env = make()
    observation, _ = env.reset(seed=5)
    for _ in range(10):
        expected, _ = model.predict(venv.normalize_obs(observation[None]), deterministic=True)
        steering = policy(env.env.task.game.observation())
        assert steering[0] == pytest.approx(float(expected[0, 0]) * 1.0, abs=1e-5)    # evader's limit is 1 rad
        observation, *_ = env.step(expected[0])
    from pe_mujoco.control.policy_files import PolicyFileError
    with pytest.raises(PolicyFileError, match="steers the evader"):
        load_policy(str(path), 0, GameConfig())


def test_sb3_ppo_script_at_a_tiny_scale(tmp_path):
    pytest.importorskip("stable_baselines3")
    out = tmp_path / "ppo_pursuer.json"
    result = subprocess.run([sys.executable, str(Path(__file__).resolve().parents[1] / "experiments" / "sb3_ppo.py"),
                             "--timesteps", "128", "--envs", "2", "--n-steps", "32", "--batch-size", "32",
                             "--time-limit", "2", "--eval-starts", "2", "--out", str(out)],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    assert "held-out (kinematic, 2 random starts, opponent classical): ppo: captured" in result.stdout and out.exists()
    assert "same starts: classical: captured" in result.stdout
    from pe_mujoco import GameConfig
    from pe_mujoco.control.policy_files import load_policy
    from pe_mujoco.core.game import BatchedGame
    policy = load_policy(str(out), 0, GameConfig())
    game = BatchedGame(GameConfig(), 3, "kinematic")
    game.reset(np.array([[5.0, 1.0, 0.0], [-3.0, 4.0, 0.0], [2.0, -6.0, 0.0]]), max_plays=5)
    steering = policy(game.observation())                       # batched, within the pursuer's limit
    assert steering.shape == (3,) and np.all(np.abs(steering) <= 0.5)
