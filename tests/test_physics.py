"""Physics mode against the ideal model it replaces: turning radius, speed, agreement."""
import math
import warnings

import numpy as np
import pytest

from pe_mujoco import BatchedGame, GameConfig
from pe_mujoco.control.policies import ClassicalPolicy
from pe_mujoco.control.rollout import play_games
from pe_mujoco.core.scene import ackermann_angles, compile_model

mujoco = pytest.importorskip("mujoco")


def fitted_radius(xy):
    """Least-squares circle through points (N, 2)."""
    a = np.c_[2 * xy[:, 0], 2 * xy[:, 1], np.ones(len(xy))]
    cx, cy, k = np.linalg.lstsq(a, (xy ** 2).sum(axis=1), rcond=None)[0]
    return math.sqrt(k + cx * cx + cy * cy)


@pytest.fixture(scope="module")
def circles():
    """Constant steering in 4 worlds: pursuer u in {0.1, 0.3, 0.5, 0.5}, evader u in {0.2, 0.6, 1.0, -1.0}."""
    config = GameConfig()
    u_p, u_e = np.array([0.1, 0.3, 0.5, 0.5]), np.array([0.2, 0.6, 1.0, -1.0])
    game = BatchedGame(config, 4, "physics")
    game.reset(np.array([[40.0, 40.0]] * 4), max_plays=10_000)
    poses = []
    for _ in range(320):
        game.step(u_p, u_e)
        poses.append(game.simulator.poses.copy())
    game.close()
    return u_p, u_e, np.array(poses)[20:]          # after 2 s of settling


@pytest.mark.parametrize("world, robot, tolerance", [(0, 0, 0.01), (1, 0, 0.01), (2, 0, 0.01),
                                                      (0, 1, 0.01), (1, 1, 0.01), (2, 1, 0.02), (3, 1, 0.02)])
def test_constant_steering_gives_a_circle_of_radius_R_over_tan_u(circles, world, robot, tolerance):
    u_p, u_e, poses = circles
    steer = (u_p, u_e)[robot][world]
    expected = 1.0 / math.tan(abs(steer))          # wheelbase 1 m
    assert fitted_radius(poses[:, world, robot, :2]) == pytest.approx(expected, rel=tolerance)


def test_speed_settles_within_one_percent_of_the_command(circles):
    _, _, poses = circles
    speed = np.linalg.norm(np.diff(poses[..., :2], axis=0), axis=-1) / 0.1     # chord speed over a period
    np.testing.assert_allclose(speed[-50:, :, 0], 1.0, rtol=0.01)
    np.testing.assert_allclose(speed[-50:, :, 1], 0.5, rtol=0.01)


def test_ackermann_angles_share_the_turning_centre():
    steer = np.array([0.3, 1.0, -0.6])
    left, right = ackermann_angles(steer)
    radius = 1.0 / np.tan(steer)                   # centre at (0, radius) in the car frame
    np.testing.assert_allclose(np.tan(left), 1.0 / (radius - 0.4), rtol=1e-12)
    np.testing.assert_allclose(np.tan(right), 1.0 / (radius + 0.4), rtol=1e-12)
    assert math.degrees(left[1]) == pytest.approx(76.3, abs=0.2)     # inner wheel at the evader's full lock


def test_classical_capture_in_physics_is_within_one_second_of_kinematic():
    config = GameConfig()
    times = {}
    for mode in ("kinematic", "physics"):
        game = BatchedGame(config, 1, mode)
        times[mode] = play_games(game, ClassicalPolicy(0, config), ClassicalPolicy(1, config), np.array([6.0, 7.0]), 600).capture_time[0]
        game.close()
    assert abs(times["physics"] - times["kinematic"]) < 1.0


# Measured: 0.21 m (pursuer) and 0.20 m (evader) for this sequence at the 10 ms timestep.
OPEN_LOOP_BOUND_M = 0.4


def test_same_open_loop_steering_keeps_both_modes_within_the_documented_bound():
    config = GameConfig()
    sequence = np.random.default_rng(0).uniform(-1, 1, (200, 2)) * [0.5, 1.0]      # a new angle every period, 20 s
    tracks = {}
    for mode in ("kinematic", "physics"):
        game = BatchedGame(config, 1, mode)
        game.reset(np.array([[5.0, 5.0]]), max_plays=200)
        poses = []
        for u_p, u_e in sequence:
            game.step([u_p], [u_e])
            poses.append(game.simulator.poses[0].copy())
        tracks[mode] = np.array(poses)
        game.close()
    gap = np.linalg.norm(tracks["kinematic"][..., :2] - tracks["physics"][..., :2], axis=-1)
    assert gap.max() < OPEN_LOOP_BOUND_M
    assert gap.max() > 0.01          # it is physics, not the integrator again


def test_a_diverged_world_ends_as_a_failure_with_a_warning():
    config = GameConfig()
    game = BatchedGame(config, 2, "physics")
    game.reset(np.array([[5.0, 5.0], [6.0, 7.0]]), max_plays=50)
    game.simulator.state[0, 5] = np.nan
    with pytest.warns(RuntimeWarning, match="diverged"):
        result = game.step([0.1, 0.1], [0.0, 0.0])
    assert result.done[0] and not result.captured[0] and not result.done[1]
    assert np.isnan(game.capture_time[0])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        game.step([0.1, 0.1], [0.0, 0.0])          # the failed game stays frozen, quietly
    game.close()


def test_every_element_of_the_scene_is_named_and_there_are_two_cameras():
    model = compile_model()
    for kind, count in (("body", model.nbody), ("joint", model.njnt), ("geom", model.ngeom), ("site", model.nsite),
                        ("camera", model.ncam), ("actuator", model.nu), ("sensor", model.nsensor)):
        for i in range(1 if kind == "body" else 0, count):
            assert getattr(model, kind)(i).name, f"unnamed {kind} {i}"
    cameras = {model.camera(i).name for i in range(model.ncam)}
    assert {"top", "pursuer/chase", "evader/chase"} <= cameras
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST


def test_cars_do_not_collide_by_default():
    model = compile_model()
    data = mujoco.MjData(model)
    # put the evader right on top of the pursuer
    mujoco.mj_forward(model, data)
    evader_root = next(i for i in range(model.njnt) if model.jnt_type[i] == 0 and model.joint(i).name.startswith("evader/"))
    data.qpos[model.jnt_qposadr[evader_root]: model.jnt_qposadr[evader_root] + 3] = [0.3, 0.1, 0.0]
    mujoco.mj_forward(model, data)
    for c in data.contact[: data.ncon]:
        names = {model.body(model.geom_bodyid[g]).name.split("/")[0] for g in (c.geom1, c.geom2)}
        assert names != {"pursuer", "evader"}


def test_with_collide_cars_contact_counts_as_capture():
    config = GameConfig(capture_radius=0.01)       # far smaller than the cars: only contact can capture
    start = np.array([[3.0, 0.0, np.pi]])          # head-on, 3 m apart, closing at 1.5 m/s
    times = {}
    for collide in (False, True):
        game = BatchedGame(config, 1, "physics", {"collide_cars": collide})
        game.reset(start, max_plays=30)
        while not game.done[0]:
            game.step([0.0], [0.0])
        times[collide] = game.capture_time[0]
        game.close()
    # the chassis boxes (1.25 m ahead of each reference point) meet when the reference points are 2.5 m apart
    assert times[True] == pytest.approx((3.0 - 2.5) / 1.5, abs=0.02)
    assert times[False] == pytest.approx((3.0 - 0.01) / 1.5, abs=0.02)   # they pass through each other
