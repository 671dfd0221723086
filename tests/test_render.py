"""Off-screen rendering: frames show what they should, videos read back, both GL back-ends."""
import ctypes.util
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from pe_mujoco import GameConfig
from pe_mujoco.envs.render import FIELD_OF_VIEW, ChaseRenderer, follow_camera_target, side_by_side, write_video

W, H = 320, 240


def project(point, center, distance):
    """Pixel (column, row) of a floor point under the straight-down follow camera."""
    scale = (H / 2) / (distance * math.tan(math.radians(FIELD_OF_VIEW / 2)))
    return int(round(W / 2 + (point[0] - center[0]) * scale)), int(round(H / 2 - (point[1] - center[1]) * scale))


def colour_near(frame, pixel, test, radius=12):
    column, row = pixel
    patch = frame[max(0, row - radius): row + radius, max(0, column - radius): column + radius].astype(int)
    return test(patch[..., 0], patch[..., 1], patch[..., 2]).sum()


def red(r, g, b):
    return (r > 150) & (g < 110) & (b < 110)


def reddish(r, g, b):
    """The chassis red under the top light, which washes it towards pink (255, 140, 140) at the front."""
    return (r > 150) & (r - g > 80) & (r - b > 80)


def blue(r, g, b):
    return (b > 150) & (r < 130)


def test_top_view_shows_both_cars_where_they_project():
    poses = np.array([[0.0, 0.0, 0.0], [4.0, 3.0, math.pi / 2]])
    with ChaseRenderer(width=W, height=H) as renderer:
        renderer.set_poses(poses)
        frame = renderer.scene_frame()
    assert frame.shape == (H, W, 3) and frame.dtype == np.uint8
    assert frame.std() > 10                                           # not blank
    center, distance = follow_camera_target(poses[:, :2], W / H)
    # the chassis centre is 0.5 m ahead of the reference point
    pursuer = project(poses[0, :2] + [0.5, 0.0], center, distance)
    evader = project(poses[1, :2] + [0.0, 0.5], center, distance)
    assert colour_near(frame, pursuer, red) > 20 and colour_near(frame, pursuer, blue) == 0
    assert colour_near(frame, evader, blue) > 20 and colour_near(frame, evader, red) == 0


def test_the_chase_camera_draws_the_distant_floor_without_black_streaks():
    poses = np.array([[0.0, 0.0, 0.0], [6.0, 7.0, 0.0]])
    with ChaseRenderer(width=640, height=480, quality="default", camera="chase") as renderer:
        renderer.set_poses(poses)
        frame = renderer.scene_frame()
    # the floor from 10 m to the horizon, right of the evader and above the pursuer: only the grey checker
    band = frame[60:110, 200:].astype(int)
    assert band.mean() > 60                                          # the floor is there, lit
    assert (band.max(axis=2) < 40).sum() == 0                        # no near-black pixel on it
    with ChaseRenderer(width=W, height=H, quality="default") as renderer:
        assert renderer._shadows                                     # views from above keep their shadows


def test_capture_is_marked_and_trails_are_drawn():
    config = GameConfig()
    trajectory = np.zeros((21, 2, 3))
    trajectory[:, 0, 0] = np.linspace(0, 2.0, 21)
    trajectory[:, 1, 0] = np.linspace(4.0, 2.05, 21)
    trajectory[:, 1, 2] = math.pi
    with ChaseRenderer(width=W, height=H, game=config) as renderer:
        frames = list(renderer.trajectory_frames(trajectory, capture_time=2.0, labels=("a", "b"), mode="kinematic"))
    assert len(frames) == 21                                           # one frame per period: real time
    yellow = lambda r, g, b: (r > 170) & (g > 150) & (b < 120)         # noqa: E731
    assert yellow(*np.moveaxis(frames[-1].astype(int), -1, 0)).sum() > yellow(*np.moveaxis(frames[0].astype(int), -1, 0)).sum() + 50


def front_axle_centre(renderer, role):
    data = renderer.data
    return 0.5 * (data.body(f"{role}/front_left_knuckle").xpos + data.body(f"{role}/front_right_knuckle").xpos)


def test_a_2m_wheelbase_game_is_drawn_with_its_front_wheels_2m_ahead_and_the_default_keeps_1m():
    # the reference point is the rear axle's centre: the front axle is L ahead of it along the heading
    poses = np.array([[1.0, -2.0, 0.6], [7.0, 1.0, -2.0]])
    game = GameConfig(pursuer_wheelbase=2.0, evader_wheelbase=1.5)
    for config, wheelbases in ((game, (2.0, 1.5)), (None, (1.0, 1.0))):
        with ChaseRenderer(width=W, height=H, game=config) as renderer:
            renderer.set_poses(poses)
            for role, pose, length in zip(("pursuer", "evader"), poses, wheelbases):
                reference = renderer.data.site(f"{role}/reference").xpos
                assert reference[:2] == pytest.approx(pose[:2], abs=1e-9)
                expected = pose[:2] + length * np.array([math.cos(pose[2]), math.sin(pose[2])])
                assert front_axle_centre(renderer, role)[:2] == pytest.approx(expected, abs=1e-6)
                knuckles = [renderer.data.body(f"{role}/front_{s}_knuckle").xpos for s in ("left", "right")]
                assert np.linalg.norm(knuckles[0] - knuckles[1]) == pytest.approx(0.8, abs=1e-6)   # track unchanged


def test_the_longer_car_is_what_the_frame_shows():
    # the red chassis reaches 0.25 m past the front axle: at 1.8 m ahead of the reference point
    # there is red for a 2 m car and floor for the paper's 1 m car (chassis to 1.25 m, nose to 1.4 m)
    poses = np.array([[0.0, 0.0, 0.0], [6.0, 0.0, math.pi / 2]])
    center, distance = follow_camera_target(poses[:, :2], W / H)
    ahead = project(poses[0, :2] + [1.8, 0.0], center, distance)
    counts = {}
    for wheelbase in (1.0, 2.0):
        with ChaseRenderer(width=W, height=H, game=GameConfig(pursuer_wheelbase=wheelbase)) as renderer:
            renderer.set_poses(poses)
            counts[wheelbase] = colour_near(renderer.scene_frame(), ahead, reddish, radius=5)
    assert counts[2.0] > 40 and counts[1.0] == 0


def test_physics_options_and_a_compiled_model_build_the_simulations_scene():
    from pe_mujoco.core import scene
    from pe_mujoco.core.config import PhysicsConfig
    game = GameConfig(pursuer_wheelbase=2.0)
    with ChaseRenderer(width=W, height=H, game=game, physics={"friction": 0.3}) as renderer:
        assert renderer.model.geom("pursuer/rear_left_contact").friction[0] == pytest.approx(0.3)
        assert renderer.model.body("pursuer/front_left_knuckle").pos[0] == pytest.approx(2.0)
    with ChaseRenderer(width=W, height=H, physics=PhysicsConfig(collide_cars=True)) as renderer:
        assert renderer.model.sensor("cars_touch") is not None
    model = scene.compile_model({"friction": 0.3}, game)
    samples = model.vis.quality.offsamples
    with ChaseRenderer(width=W, height=H, model=model, quality="high") as renderer:     # the game follows the model
        assert renderer.game.wheelbases == (2.0, 1.0)
        assert renderer.model.body("pursuer/front_left_knuckle").pos[0] == pytest.approx(2.0)
    assert model.vis.quality.offsamples == samples                                    # the caller's model is not touched
    with pytest.raises(ValueError, match="pursuer has a 2 m wheelbase but game.pursuer_wheelbase is 1 m"):
        ChaseRenderer(width=W, height=H, model=model, game=GameConfig())
    with pytest.raises(ValueError, match="not both"):
        ChaseRenderer(width=W, height=H, model=model, physics={"friction": 0.3})


def test_for_env_draws_the_environments_own_cars():
    from pe_mujoco import suite
    env = suite.load(mode="kinematic", evader_start=(6.0, 7.0, 0.0), pursuer_wheelbase=2.0, random=0)
    try:
        env.reset()
        for _ in range(5):
            env.step([np.array([0.3]), np.array([0.0])])
        with ChaseRenderer.for_env(env, width=W, height=H) as renderer:
            frame = renderer.env_frame(env)
            assert frame.shape == (H, W, 3) and frame.std() > 10
            pose = env.physics.car_pose("pursuer")
            expected = np.asarray(pose[:2]) + 2.0 * np.array([math.cos(pose[2]), math.sin(pose[2])])
            assert front_axle_centre(renderer, "pursuer")[:2] == pytest.approx(expected, abs=1e-3)
    finally:
        env.close()


def test_mp4_and_gif_read_back_with_count_size_and_rate(tmp_path):
    import imageio.v2 as imageio
    frames = [np.full((H, W, 3), 10 * k, dtype=np.uint8) for k in range(12)]
    path, count = write_video(tmp_path / "v.mp4", frames, fps=10)
    reader = imageio.get_reader(path)
    meta = reader.get_meta_data()
    assert count == 12 and reader.count_frames() == 12 and meta["fps"] == 10 and tuple(meta["size"]) == (W, H)
    reader.close()
    path, count = write_video(tmp_path / "v.gif", frames, fps=10)
    gif = imageio.mimread(path)
    assert len(gif) == 12 and gif[0].shape[:2] == (H, W)
    assert imageio.get_reader(path).get_meta_data()["duration"] == pytest.approx(100, abs=1)
    with pytest.raises(ValueError, match="mp4 or .gif"):
        write_video(tmp_path / "v.avi", frames, fps=10)


def test_side_by_side_has_two_panes_of_the_requested_size():
    left, right = np.zeros((H, W, 3), np.uint8), np.full((H, W, 3), 255, np.uint8)
    both = side_by_side([left, right])
    assert both.shape == (H, 2 * W + 4, 3)
    assert (both[:, :W] == 0).all() and (both[:, -W:] == 255).all()


def test_cli_play_writes_side_by_side_video(tmp_path):
    import imageio.v2 as imageio
    video = tmp_path / "sbs.mp4"
    result = subprocess.run([sys.executable, "-m", "pe_mujoco", "play", "--compare-modes", "--max-plays", "30",
                             "--video", str(video), "--width", str(W), "--height", str(H)],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    reader = imageio.get_reader(video)
    assert tuple(reader.get_meta_data()["size"]) == (2 * W + 4, H) and reader.count_frames() == 31


SNIPPET = """
import pe_mujoco.envs.gl as gl
{patch}
print(gl.configure("auto"))
import numpy as np
from pe_mujoco.envs.render import ChaseRenderer
with ChaseRenderer(width=64, height=48) as r:
    r.set_poses(np.array([[0, 0, 0], [3, 0, 0.0]]))
    print(r.scene_frame().std() > 5)
"""


def run_snippet(patch, **env):
    environment = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    environment.update(env)
    return subprocess.run([sys.executable, "-c", SNIPPET.format(patch=patch)], capture_output=True, text=True,
                          env=environment, timeout=300)


needs_osmesa = pytest.mark.skipif(ctypes.util.find_library("OSMesa") is None, reason="libOSMesa not installed")


@needs_osmesa
def test_osmesa_renders():
    result = run_snippet("", MUJOCO_GL="osmesa")
    assert result.returncode == 0, result.stderr
    assert result.stdout.split() == ["osmesa", "True"]


@needs_osmesa
def test_falls_back_to_osmesa_when_egl_cannot_start():
    result = run_snippet("gl._works = lambda backend: backend == 'osmesa'")
    assert result.returncode == 0, result.stderr
    assert result.stdout.split() == ["osmesa", "True"]


def test_neither_back_end_gives_one_clear_error():
    result = run_snippet("gl._works = lambda backend: False")
    assert result.returncode != 0
    assert "libosmesa6" in result.stderr and "RenderingUnavailable" in result.stderr
