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
