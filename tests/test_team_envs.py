"""Teams through the ecosystem's interfaces: dm_control, PettingZoo (its whole test set), Gymnasium."""
import math
from functools import partial

import numpy as np
import pytest

pytest.importorskip("pettingzoo")

from pettingzoo.test import api_test, max_cycles_test, parallel_api_test, parallel_seed_test, seed_test  # noqa: E402
from pettingzoo.test.state_test import state_test  # noqa: E402

from pe_mujoco import pettingzoo as chase  # noqa: E402
from pe_mujoco import suite  # noqa: E402

MODES = ["kinematic", "physics"]
SIZES = [(1, 1), (2, 1), (3, 1), (2, 2)]


def _greedy(observations, env):
    """Each live agent steers at its delta (the classical rule), clipped to its action space."""
    return {agent: np.clip(observations[agent][:1], env.action_space(agent).low, env.action_space(agent).high)
            for agent in env.agents}


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("size", SIZES)
def test_the_pettingzoo_test_set_passes_for_every_team_size(mode, size):
    pursuers, evaders = size
    options = dict(mode=mode, pursuers=pursuers, evaders=evaders, time_limit=2.0)
    api_test(chase.env(**options), num_cycles=20)
    seed_test(partial(chase.env, **options), num_cycles=20)
    parallel_api_test(chase.parallel_env(**options), num_cycles=20)
    parallel_seed_test(partial(chase.parallel_env, **options), num_cycles=20)
    state_test(chase.env(**options), chase.parallel_env(**options), num_cycles=5)


@pytest.mark.parametrize("mode", MODES)
def test_max_cycles_test_and_rgb_frames_of_every_car_for_a_team(mode):
    from types import SimpleNamespace
    module = SimpleNamespace(parallel_env=partial(chase.parallel_env, mode=mode, pursuers=3, evaders=1),
                             env=partial(chase.env, mode=mode, pursuers=3, evaders=1))
    max_cycles_test(module)
    # (render_test, which also opens the "human" viewer, runs under Xvfb in test_ecosystem)
    env = chase.parallel_env(mode=mode, pursuers=2, evaders=2, render_mode="rgb_array", render_width=160,
                             render_height=120, evader_start=[(0.0, 6.0, 0.0), (6.0, 6.0, 0.0)])
    env.reset(seed=0)
    frame = env.render().astype(int)
    assert frame.shape == (120, 160, 3)
    r, g, b = frame[..., 0], frame[..., 1], frame[..., 2]
    assert ((r > g + 60) & (r > b + 60)).sum() > 20 and ((b > r + 60) & (b > g + 30)).sum() > 20
    env.close()


def test_agent_names_do_not_change_with_the_team_size():
    assert chase.parallel_env(pursuers=1, evaders=1).possible_agents == ["pursuer_0", "evader_0"]
    assert chase.parallel_env(pursuers=3, evaders=2).possible_agents == [
        "pursuer_0", "pursuer_1", "pursuer_2", "evader_0", "evader_1"]
    assert chase.parallel_env().possible_agents == ["pursuer_0", "evader_0"]      # the 1v1 env: the same names


def test_a_captured_evader_leaves_the_agents_and_the_others_play_on():
    env = chase.parallel_env(pursuers=1, evaders=2, evader_start=[(3.0, 0.0, 0.0), (6.0, 8.0, 0.0)], time_limit=100.0)
    observations, _ = env.reset(seed=0)
    space = env.observation_space("evader_1")
    left = None
    while env.agents:
        observations, rewards, terminations, truncations, infos = env.step(_greedy(observations, env))
        for observation in observations.values():
            assert observation.shape == space.shape               # the same size all game long
        if terminations.get("evader_0") and left is None:
            left = list(env.agents)
            assert infos["evader_0"]["captured"] and "evader_0" not in env.agents
            assert "evader_1" in env.agents and "pursuer_0" in env.agents
    assert left is not None
    assert np.isfinite(env.env.task.capture_times).all() and env.env.task.captured_by.tolist() == [0, 0]


def test_observations_hold_every_other_robot_in_the_agents_own_frame():
    env = chase.parallel_env(pursuers=2, evaders=1, pursuer_start=[(0.0, 0.0, math.pi / 2), (4.0, 0.0, 0.0)],
                             evader_start=(0.0, 5.0, 0.0))
    observations, _ = env.reset(seed=0)
    first = observations["pursuer_0"]
    # pursuer_0 faces +y: pursuer_1 at (4, 0) is 4 m to its right (-y in its frame), heading -pi/2 relative
    np.testing.assert_allclose(first[9:13], [0.0, -4.0, -math.pi / 2, 1.0], atol=1e-12)
    np.testing.assert_allclose(first[13:17], [5.0, 0.0, -math.pi / 2, 1.0], atol=1e-12)   # the evader 5 m ahead
    assert first[0] == pytest.approx(0.0) and first[2] == pytest.approx(5.0)           # delta and distance to it
    assert env.state().shape == env.state_space.shape == (6 * 3 + 1,)


@pytest.mark.parametrize("mode", MODES)
def test_dm_control_team_task_lists_every_agent_and_reports_each_capture(mode):
    env = suite.load(task="chase", mode=mode, pursuers=3, evaders=1, evader_start=(6.0, 7.0, 0.0))
    assert len(env.action_spec()) == len(env.observation_spec()) == len(env.reward_spec()) == 4
    step = env.reset()
    names = [spec.name for spec in env.action_spec()]
    assert names == ["pursuer_0_steering", "pursuer_1_steering", "pursuer_2_steering", "evader_0_steering"]
    limits = [0.5, 0.5, 0.5, 1.0]
    while not step.last():
        step = env.step([np.clip(o["delta"], -u, u) for o, u in zip(step.observation, limits)])
    assert step.discount == 0.0 and np.isfinite(env.task.capture_times[0]) and env.task.captured_by[0] >= 0
    assert env.physics.car_pose("pursuer_2").shape == (3,)
    assert env.physics.robot_names() == ["pursuer_0", "pursuer_1", "pursuer_2", "evader_0"]
    with pytest.raises(ValueError, match="list of 4"):
        env.reset()
        env.step([np.zeros(1)] * 2)


@pytest.mark.parametrize("mode", MODES)
def test_gymnasium_team_view_passes_check_env_for_a_pursuer_and_an_evader(mode):
    import gymnasium
    from gymnasium.utils.env_checker import check_env

    import pe_mujoco.gym  # noqa: F401
    for learner in ("pursuer_1", "evader_0"):
        env = gymnasium.make("pe_mujoco/TeamChase-v0", pursuers=2, evaders=1, learner=learner, mode=mode,
                             time_limit=2.0, opponent="classical", teammates="classical")
        check_env(env.unwrapped, skip_render_check=True)
        env.close()


def test_gymnasium_team_view_plays_the_classical_team_game_to_the_same_capture():
    import gymnasium

    import pe_mujoco.gym  # noqa: F401
    from pe_mujoco.control.policies import ClassicalPolicy
    from pe_mujoco.control.teams import TeamPlayers, play_team_games
    from pe_mujoco.core.config import EVADER, PURSUER, GameConfig
    from pe_mujoco.core.team_game import TeamGame
    game = GameConfig(pursuers=3)
    expected = play_team_games(TeamGame(game, 1), TeamPlayers(game, ClassicalPolicy(PURSUER, game),
                                                              ClassicalPolicy(EVADER, game)), None, 3000)
    env = gymnasium.make("pe_mujoco/TeamChase-v0", pursuers=3, evaders=1, learner="pursuer_2",
                         evader_start=(6.0, 7.0, 0.0), time_limit=300.0)
    observation, _ = env.reset(seed=0)
    done, steps = False, 0
    while not done:
        observation, reward, terminated, truncated, info = env.step(np.clip(observation[:1], -0.5, 0.5))
        done, steps = terminated or truncated, steps + 1
    assert terminated and env.unwrapped.env.task.capture_times[0] == expected.team_time[0]


def test_cli_plays_a_team_game_in_both_modes_with_files_and_a_video(tmp_path):
    import json
    import subprocess
    import sys

    import imageio.v2 as imageio
    out, video = tmp_path / "play", tmp_path / "teams.mp4"
    result = subprocess.run([sys.executable, "-m", "pe_mujoco", "play", "--pursuers", "3", "--evaders", "1",
                             "--compare-modes", "--out", str(out), "--video", str(video), "--width", "96", "--height", "64",
                             "--set", "physics.collide_cars=true"], capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr
    played = json.loads((out / "play.json").read_text())
    assert played["pursuers"] == 3 and len(played["starts"]) == 4
    from pe_mujoco.control.policies import ClassicalPolicy
    from pe_mujoco.control.teams import TeamPlayers, play_team_games
    from pe_mujoco.core.config import EVADER, PURSUER, GameConfig
    from pe_mujoco.core.team_game import TeamGame
    game = GameConfig(pursuers=3)
    expected = play_team_games(TeamGame(game, 1), TeamPlayers(game, ClassicalPolicy(PURSUER, game),
                                                              ClassicalPolicy(EVADER, game)), None, 6000)
    assert played["capture_time_s"]["kinematic"] == [float(expected.capture_time[0, 0])]
    assert played["captured_by"]["kinematic"] == [int(expected.captured_by[0, 0])]
    assert "evader_0 by pursuer_" in result.stdout and "3v1" in result.stdout
    paths = np.load(out / "trajectory.npz")
    assert paths["physics"].shape[1:] == (4, 3)
    reader = imageio.get_reader(video)
    assert tuple(reader.get_meta_data()["size"]) == (2 * 96 + 4, 64)


def test_the_1v1_commands_refuse_a_team_game_in_one_line():
    import subprocess
    import sys
    for command in (["compare", "--dry-run"], ["sweep", "--dry-run"]):        # the ideal-vs-physics study: 1v1
        result = subprocess.run([sys.executable, "-m", "pe_mujoco", *command, "--scale", "quick", "--set", "game.pursuers=2"],
                                capture_output=True, text=True, timeout=120)
        assert result.returncode == 2 and len(result.stderr.strip().splitlines()) == 1, result.stderr
        assert "game.pursuers = 2" in result.stderr and "pe-mujoco play --pursuers" in result.stderr


def test_a_team_of_members_with_their_own_speeds_plays_from_the_cli():
    import json
    import subprocess
    import sys
    result = subprocess.run([sys.executable, "-m", "pe_mujoco", "play", "--pursuers", "3", "--max-plays", "50",
                             "--set", "game.pursuer_speeds=[1, 1, 1.2]"], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    result = subprocess.run([sys.executable, "-m", "pe_mujoco", "play", "--pursuers", "3", "--max-plays", "50",
                             "--set", "game.pursuer_speeds=[1, 2]"], capture_output=True, text=True, timeout=120)
    assert result.returncode == 2 and "one value for each of the 3 pursuers, got 2" in result.stderr
    json.dumps(result.stderr)


def test_bad_team_starts_in_suite_load_name_the_parameter():
    from pe_mujoco.core.config import ConfigError
    for bad in ("x", [(6, 7), (1, 2, 3, 4)], (np.nan, 7.0, 0.0)):
        with pytest.raises((ConfigError, ValueError), match="evader_start"):
            suite.load(task="chase", pursuers=2, evaders=2 if isinstance(bad, list) else 1, evader_start=bad)
