"""The traps a new user met with the third-party clients (issue 25, point 6), each closed."""
import contextlib
import copy
import socket
import subprocess
import sys
from pathlib import Path

import cloudpickle
import numpy as np
import pytest

import pe_mujoco.gym
from pe_mujoco import suite
from pe_mujoco.cli import main

ROOT = Path(__file__).resolve().parents[1]


def _evader_start(env) -> tuple:
    observation, _ = env.reset()
    return tuple(observation[6:8])                  # the evader's position (absolute observation)


def test_unseeded_copies_of_an_env_play_different_games():
    env = pe_mujoco.gym.ChaseEnv()
    before_reset = [cloudpickle.loads(cloudpickle.dumps(env)) for _ in range(4)]     # SuperSuit's copies
    assert len({_evader_start(copy_) for copy_ in before_reset}) == 4
    env.reset()                                               # an unseeded reset draws the generator
    after_reset = [copy.deepcopy(env) for _ in range(4)]
    assert len({_evader_start(copy_) for copy_ in after_reset}) == 4


def test_seeded_copies_replay_the_same_games():
    env = pe_mujoco.gym.ChaseEnv()
    env.reset(seed=3)
    copies = [copy.deepcopy(env) for _ in range(3)]
    assert len({_evader_start(copy_) for copy_ in copies}) == 1
    loaded = [suite.load(random=5) for _ in range(2)]
    starts = [env.reset().observation[1]["pose"].tolist() for env in loaded]
    assert starts[0] == starts[1]


def test_supersuit_copies_of_an_unseeded_env_start_different_games():
    ss = pytest.importorskip("supersuit")
    import pe_mujoco.pettingzoo
    vec = ss.pettingzoo_env_to_vec_env_v1(pe_mujoco.pettingzoo.parallel_env(normalize_actions=True))
    vec = ss.concat_vec_envs_v1(vec, 4, num_cpus=0, base_class="gymnasium")
    observations, _ = vec.reset()
    vec.close()
    evader_starts = {tuple(np.round(row[6:8], 9)) for row in observations[0::2]}   # the pursuers' rows
    assert len(evader_starts) == 4


def test_a_missing_policy_file_is_no_such_file(capsys):
    with pytest.raises(ValueError, match="no such file: 'runs/none/qlbgfc_pursuer.json'"):
        pe_mujoco.gym.ChaseEnv(learner="evader", opponent="runs/none/qlbgfc_pursuer.json")
    assert main(["play", "--pursuer", "runs/none/qlbgfc_pursuer.json", "--max-plays", "5"]) != 0
    assert "no such file" in capsys.readouterr().err
    with pytest.raises(ValueError, match="unknown policy 'genius'"):          # a name is still an unknown policy
        pe_mujoco.gym.ChaseEnv(opponent="genius")


def test_suite_load_names_the_allowed_keywords_once():
    with pytest.raises(TypeError) as error:
        suite.load(speed=2)
    message = str(error.value)
    assert message.startswith("suite.load() got an unknown keyword argument 'speed'")
    allowed = message.split("allowed: ")[1].split(", ")
    assert "pursuer_speed" in allowed and len(allowed) == len(set(allowed))
    with pytest.raises(TypeError) as error:
        pe_mujoco.gym.ChaseEnv(speed=2)
    allowed = str(error.value).split("allowed: ")[1].split(", ")
    assert allowed.count("pursuer_start") == 1


def test_sb3_ppo_checks_its_compare_files_before_training(tmp_path):
    script = ROOT / "experiments" / "sb3_ppo.py"
    result = subprocess.run([sys.executable, str(script), "--timesteps", "100000", "--compare", "classical",
                             str(tmp_path / "missing.json"), "--out", str(tmp_path / "ppo.json")],
                            capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert result.returncode != 0
    assert "no such file" in result.stderr          # checked before SB3 is even imported
    assert "trained PPO" not in result.stdout


# -- the viewer -------------------------------------------------------------------------------------
@contextlib.contextmanager
def _listening_x_server():
    """A TCP socket on localhost where an X display :N would be (port 6000 + N)."""
    server = socket.socket()
    for number in range(50, 90):
        try:
            server.bind(("127.0.0.1", 6000 + number))
            break
        except OSError:
            continue
    else:
        pytest.skip("no free port for a fake X display")
    server.listen(1)
    try:
        yield f"127.0.0.1:{number}.0"
    finally:
        server.close()


def test_a_stale_display_is_one_line(monkeypatch):
    from pe_mujoco.envs.viewer import ViewerUnavailable, check_display, x_server_answers
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    monkeypatch.setenv("DISPLAY", ":97")
    with pytest.raises(ViewerUnavailable, match="DISPLAY=:97: no X server answers there"):
        check_display()
    with _listening_x_server() as display:
        assert x_server_answers(display)
        monkeypatch.setenv("DISPLAY", display)
        check_display()                                   # a live server: no error
    assert not x_server_answers(display)


class _FakeHandle:
    """What LiveViewer uses of mujoco.viewer's passive handle."""

    def __init__(self, mujoco):
        self.cam = mujoco.MjvCamera()

    @contextlib.contextmanager
    def lock(self):
        yield

    def is_running(self):
        return True

    def sync(self):
        pass


def test_the_viewer_camera_follows_both_cars_until_the_user_moves_it():
    import mujoco

    from pe_mujoco.envs.render import follow_camera_target
    from pe_mujoco.envs.viewer import LiveViewer
    env = suite.load(evader_start=(6.0, 7.0, 0.0))
    env.reset()
    viewer = LiveViewer.__new__(LiveViewer)
    viewer.physics, viewer.period, viewer.realtime, viewer._mujoco = env.physics, 0.1, False, mujoco
    viewer._handle, viewer._last, viewer.following = _FakeHandle(mujoco), None, True
    viewer._place_camera()
    for _ in range(60):
        env.step([np.array([0.3]), np.array([0.0])])
        viewer.sync()
    cars = np.array([env.physics.car_pose(role)[:2] for role in ("pursuer", "evader")])
    center, _ = follow_camera_target(cars, 4 / 3)
    np.testing.assert_allclose(viewer._handle.cam.lookat[:2], center, atol=1e-9)
    assert viewer._handle.cam.elevation == -90.0
    viewer._handle.cam.lookat[:2] = [100.0, 100.0]          # the user drags the camera
    env.step([np.array([0.3]), np.array([0.0])])
    viewer.sync()
    assert not viewer.following and list(viewer._handle.cam.lookat[:2]) == [100.0, 100.0]
    env.close()
