"""Physics mode against the ideal model it replaces: turning radius, speed, agreement."""
import math
import warnings

import numpy as np
import pytest

from pe_mujoco import BatchedGame, GameConfig
from pe_mujoco.control.policies import ClassicalPolicy
from pe_mujoco.control.rollout import play_games
from pe_mujoco.core.config import ConfigError, PhysicsConfig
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


def test_same_open_loop_steering_keeps_both_modes_within_the_documented_bound():
    from pe_mujoco.study.studies.fidelity import BOUNDS, open_loop_gaps
    gaps = open_loop_gaps(GameConfig(), PhysicsConfig(), sequences=64)   # 20 s of random steering each, both modes
    assert np.isfinite(gaps).all()
    assert np.median(gaps) < BOUNDS["open_loop"]     # measured 0.34 m (the preset "exact": 0.34 m, 2 ms steps: 0.31 m)
    assert gaps.min() > 0.01          # it is physics, not the integrator again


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
    pairs = [{model.body(model.geom_bodyid[g]).name.split("/")[0] for g in (c.geom1, c.geom2)}
             for c in data.contact[: data.ncon]]
    assert len(pairs) >= 8                          # the loop has contacts to check: 4 wheels of each car on the floor
    assert {"pursuer", "evader"} not in pairs
    # the same placement with collide_cars does give car-car contacts: the check above can fail
    model = compile_model(collide_cars=True)
    data = mujoco.MjData(model)
    data.qpos[model.jnt_qposadr[evader_root]: model.jnt_qposadr[evader_root] + 3] = [0.3, 0.1, 0.0]
    mujoco.mj_forward(model, data)
    pairs = [{model.body(model.geom_bodyid[g]).name.split("/")[0] for g in (c.geom1, c.geom2)}
             for c in data.contact[: data.ncon]]
    assert {"pursuer", "evader"} in pairs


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


# --- the physics a user sets (issue 10): expectations from mechanics, not from the code -----------
G = 9.81


def circle_run(config, physics, u, periods, settle=50):
    """The pursuer at constant steering u: (fitted radius, mean chord speed) after `settle` periods."""
    game = BatchedGame(config, 1, "physics", physics)
    game.reset(np.array([[40.0, 40.0]]), max_plays=10 ** 6)
    poses = []
    for _ in range(periods):
        game.step([u], [0.0])
        poses.append(game.simulator.poses[0, 0].copy())
    game.close()
    track = np.array(poses)[settle:]
    speed = np.linalg.norm(np.diff(track[:, :2], axis=0), axis=1).mean() / config.control_period
    return fitted_radius(track[:, :2]), speed


def test_with_friction_well_above_the_lateral_demand_the_radius_stays_ideal():
    # v = 1 m/s, u = 0.3: a = v^2 tan u / L = 0.31 m/s^2 against mu g = 2.9 m/s^2 at mu = 0.3
    radius, _ = circle_run(GameConfig(), {"friction": 0.3}, 0.3, 300)
    assert radius == pytest.approx(1.0 / math.tan(0.3), rel=0.01)


# Where the tyres slide eq. (1) is not the reference: tests/test_steady.py checks the sliding points against
# the converged preset (an earlier test here asserted a drift onto the friction circle at mu = 0.1, 3 m/s,
# u = 0.3, which was the 10 ms step's artefact: converged physics spins out there).


def test_a_wheelbase_of_two_metres_turns_on_a_radius_of_two_over_tan_u():
    radius, _ = circle_run(GameConfig(pursuer_wheelbase=2.0), None, 0.5, 300)
    assert radius == pytest.approx(2.0 / math.tan(0.5), rel=0.01)


def test_a_speed_above_the_old_three_metre_cap_is_held():
    # the drive's ctrlrange used to clip every command to 3 m/s without a word
    _, speed = circle_run(GameConfig(pursuer_speed=5.0), None, 0.1, 150)
    assert speed == pytest.approx(5.0, rel=0.01)


def unwrapped_heading(physics, u, periods):
    game = BatchedGame(GameConfig(), 1, "physics", physics)
    game.reset(np.array([[40.0, 40.0]]), max_plays=10 ** 6)
    heading = []
    for _ in range(periods):
        game.step([u], [0.0])
        heading.append(game.simulator.poses[0, 0, 2])
    game.close()
    return np.unwrap(np.array(heading))


def test_a_steering_rate_limit_delays_the_heading_as_the_ramp_predicts():
    # u steps from 0 to u1; rate-limited it ramps u(t) = r t for t < u1 / r. Heading rate v tan(u) / L, so the
    # ramp loses (v / L) (tan(u1) u1 / r + ln(cos u1) / r) of heading for good. The servos' and chassis'
    # lags are the same in both runs and cancel to first order; what is left is second order (a few %).
    v, length, u1, rate = 1.0, 1.0, 0.4, 0.5
    expected = v / length * (math.tan(u1) * u1 / rate + math.log(math.cos(u1)) / rate)       # 0.174 rad
    free = unwrapped_heading(None, u1, 30)
    limited = unwrapped_heading({"steer_rate_limit": rate}, u1, 30)
    delay = free - limited
    assert delay[-1] == pytest.approx(expected, rel=0.05)
    assert delay[-1] == pytest.approx(delay[-5], abs=1e-3)         # after the ramp (0.8 s) it no longer grows


def test_the_drive_force_limit_gives_the_acceleration_F_over_m_from_rest():
    from pe_mujoco.core.physics import SingleWorldSimulator
    force = 10.0
    config = GameConfig()
    simulator = SingleWorldSimulator(config, {"drive_force_limit": force})
    model, data = simulator.model, simulator.data
    game = BatchedGame(config, 1, "physics", simulator=simulator)
    game.reset(np.array([[40.0, 40.0]]), max_plays=10 ** 6)
    data.qvel[:] = 0.0                                     # both cars from rest
    mujoco.mj_forward(model, data)
    car = simulator.cars[0]
    # mass the force accelerates: the car's bodies, plus each rolling wheel's spin inertia / r^2
    mass = float(model.body_subtreemass[car.chassis_body])
    for dof in car.qvel_spin:
        body = model.dof_bodyid[dof]
        mass += (model.body_inertia[body, 1] + model.dof_armature[dof]) / car.wheel_radius ** 2
    times, speeds = [], []
    for k in range(10):
        game.step([0.0], [0.0])
        times.append((k + 1) * config.control_period)
        speeds.append(np.hypot(*data.qvel[car.qvel_root: car.qvel_root + 2]))
    slope = np.polyfit(times[2:], speeds[2:], 1)[0]
    assert slope == pytest.approx(force / mass, rel=0.02)          # 0.33 m/s^2 (30.3 kg)
    assert speeds[-1] < 0.5                                         # far from the 1 m/s it is commanded


def test_a_speed_the_drive_cannot_command_or_hold_is_refused():
    from pe_mujoco.core.physics import PhysicsSimulator
    with pytest.raises(ConfigError, match="ctrlrange"):             # a model built for 1 m/s, asked for 4.5 m/s
        PhysicsSimulator(GameConfig(pursuer_speed=4.5), 1, model=compile_model())
    with pytest.raises(ConfigError, match="physics.drive_force_limit"):
        PhysicsSimulator(GameConfig(pursuer_speed=2.0), 1, {"drive_force_limit": 0.05})


def test_a_user_model_is_what_the_batched_worlds_step():
    from pe_mujoco.core.physics import PhysicsSimulator
    config = GameConfig(pursuer_speed=3.0)
    exact = {"preset": "exact", "sliding": "allow"}          # one step for both models: the edit alone differs
    model = compile_model(PhysicsConfig.coerce(exact), config)
    model.geom_friction[:, 0] = 0.1                          # every tyre on ice, edited in the compiled model
    game = BatchedGame(config, 1, "physics", simulator=PhysicsSimulator(config, 1, model=model))
    game.reset(np.array([[40.0, 40.0]]), max_plays=10 ** 6)
    poses = []
    for _ in range(300):
        game.step([0.3], [0.0])
        poses.append(game.simulator.poses[0, 0, :2].copy())
    radius = fitted_radius(np.array(poses[50:]))
    on_grip, _ = circle_run(config, exact, 0.3, 300)
    assert abs(radius / on_grip - 1) > 0.5                   # the edit changes the motion ...
    # ... exactly as a model compiled with physics.friction = 0.1 (the tyres carry the tyre-floor friction)
    assert radius == pytest.approx(circle_run(config, {**exact, "friction": 0.1}, 0.3, 300)[0], rel=1e-9)


# --- the dm_control task: env.physics is the simulation --------------------------------------------
def physics_env(**options):
    from pe_mujoco import suite
    env = suite.load(mode="physics", evader_start=(6.0, 7.0, 0.0), random=0, **options)
    env.reset()
    return env


TURN = [np.array([0.5]), np.array([0.0])]


def velocity_direction(env):
    root = env.task.game.simulator.cars[0].qvel_root
    vx, vy = env.physics.data.qvel[root: root + 2]
    return math.atan2(vy, vx), math.hypot(vx, vy)


def test_editing_env_physics_friction_changes_the_very_next_step():
    plain, iced = physics_env(), physics_env()
    for _ in range(5):                                       # both turning at u = 0.5
        plain.step(TURN)
        iced.step(TURN)
    iced.physics.model.geom_friction[:, 0] = 0.01
    before = velocity_direction(plain)[0], velocity_direction(iced)[0]
    plain.step(TURN)
    iced.step(TURN)
    turned_plain = velocity_direction(plain)[0] - before[0]
    turned_iced = velocity_direction(iced)[0] - before[1]
    speed = velocity_direction(iced)[1]
    # ideal: v tan(u) / L * T = 0.055 rad; on mu = 0.01 the velocity turns at most mu g / v * T = 0.0097 rad
    assert turned_plain == pytest.approx(math.tan(0.5) * 0.1, rel=0.05)
    assert 0 < turned_iced <= 1.02 * 0.01 * G / speed * 0.1
    plain.close()
    iced.close()


def test_xfrc_applied_pushes_the_car_and_contact_forces_can_be_read():
    env = physics_env()
    for _ in range(3):
        env.step(TURN)
    model, data = env.physics.model.ptr, env.physics.data.ptr
    assert data.ncon == 8                                    # four wheels of each car on the floor
    normal, force = 0.0, np.zeros(6)
    for i in range(data.ncon):
        mujoco.mj_contactForce(model, data, i, force)
        normal += force[0]
    cars = [model.body(f"{role}/chassis").id for role in ("pursuer", "evader")]
    weight = sum(model.body_subtreemass[b] for b in cars) * G
    assert normal == pytest.approx(weight, rel=0.01)         # the floor carries both cars
    # lift the pursuer with twice its weight: it rises at g; after n steps of dt (semi-implicit Euler,
    # MuJoCo's integrator) by g dt^2 n (n + 1) / 2, which tends to 1/2 g t^2 = 0.196 m in t = 0.2 s
    z0 = env.physics.named.data.xpos["pursuer/chassis"][2]
    env.physics.data.xfrc_applied[cars[0], 2] = 2 * model.body_subtreemass[cars[0]] * G
    env.step(TURN)
    env.step(TURN)
    rise = env.physics.named.data.xpos["pursuer/chassis"][2] - z0
    dt = model.opt.timestep
    n = round(0.2 / dt)
    assert rise == pytest.approx(G * dt ** 2 * n * (n + 1) / 2, rel=0.05)
    assert env.physics.named.data.xpos["evader/chassis"][2] == pytest.approx(z0, abs=1e-3)     # the other stays
    env.close()


def test_env_physics_advances_by_one_control_period_per_step_and_its_state_is_the_observation():
    env = physics_env()
    for k in range(1, 4):
        step = env.step(TURN)
        assert env.physics.data.time == pytest.approx(0.1 * k, abs=1e-12)
        np.testing.assert_allclose(env.physics.car_pose("pursuer"), step.observation[0]["pose"], atol=1e-12)
    env.close()


@pytest.mark.parametrize("mode", ["physics", "kinematic"])
@pytest.mark.parametrize("how", ["pickle", "deepcopy"])
def test_a_copied_environment_steps_exactly_like_the_original(mode, how):
    import copy
    import pickle

    from pe_mujoco import suite
    env = suite.load(mode=mode, evader_start=(6.0, 7.0, 0.0), random=0, physics={"steer_rate_limit": 2.0})
    env.reset()
    actions = np.random.default_rng(1).uniform(-1, 1, (40, 2)) * [0.5, 1.0]
    for u_p, u_e in actions[:20]:
        env.step([np.array([u_p]), np.array([u_e])])
    twin = pickle.loads(pickle.dumps(env)) if how == "pickle" else copy.deepcopy(env)
    for u_p, u_e in actions[20:]:
        action = [np.array([u_p]), np.array([u_e])]
        a, b = env.step(action), twin.step(action)
        assert a.reward == b.reward and a.discount == b.discount
        for x, y in zip(a.observation, b.observation):
            for key in x:
                np.testing.assert_array_equal(x[key], y[key])
    assert twin.physics.data.ptr is not env.physics.data.ptr
    if mode == "physics":                                    # the copy steps its own physics
        assert twin.task.game.simulator.data is twin.physics.data.ptr
    env.close()
    twin.close()


def test_batched_physics_simulators_pickle_and_step_like_the_original():
    import pickle
    config = GameConfig()
    game = BatchedGame(config, 3, "physics", {"steer_rate_limit": 1.0})
    game.reset(np.array([[5.0, 5.0], [6.0, 7.0], [-4.0, 3.0]]), max_plays=100)
    for _ in range(10):
        game.step([0.3, -0.2, 0.5], [0.5, 1.0, -1.0])
    twin = pickle.loads(pickle.dumps(game))
    for _ in range(20):
        a = game.step([0.1, -0.4, 0.5], [-0.5, 1.0, 0.2])
        b = twin.step([0.1, -0.4, 0.5], [-0.5, 1.0, 0.2])
        np.testing.assert_array_equal(a.observation.poses, b.observation.poses)
    game.close()
    twin.close()


def test_suite_load_physics_options_act_in_the_environment():
    from pe_mujoco.core.physics import SingleWorldSimulator
    for physics in ({"friction": 0.3, "chassis_mass": 40.0}, PhysicsConfig(friction=0.3, chassis_mass=40.0)):
        env = physics_env(physics=physics, pursuer_wheelbase=1.5)
        model = env.physics.model.ptr
        assert isinstance(env.task.game.simulator, SingleWorldSimulator)
        assert model.geom("pursuer/rear_left_contact").friction[0] == 0.3
        assert model.body("pursuer/chassis").mass[0] == pytest.approx(40.5)          # with the 0.5 kg nose
        assert model.body("pursuer/front_left_knuckle").pos[0] == 1.5
        env.close()


def test_a_single_physics_game_steps_one_world_in_place_exactly_as_the_batch_does():
    from pe_mujoco.core.physics import PhysicsSimulator, SingleWorldSimulator
    config = GameConfig()
    single = BatchedGame(config, 1, "physics")
    batch = BatchedGame(config, 1, "physics", simulator=PhysicsSimulator(config, 1))
    assert isinstance(single.simulator, SingleWorldSimulator)
    steering = np.random.default_rng(3).uniform(-1, 1, (60, 2)) * config.steer_limits
    for game in (single, batch):
        game.reset(np.array([[3.0, 2.0]]), max_plays=60)
    for u_p, u_e in steering:
        a, b = single.step([u_p], [u_e]), batch.step([u_p], [u_e])
        np.testing.assert_array_equal(a.observation.poses, b.observation.poses)
        np.testing.assert_array_equal(a.reward, b.reward)
    single.close()
    batch.close()


def test_a_training_world_skips_the_closing_position_stage_and_keeps_the_same_state():
    """The dm_control task's world is left position-consistent after a period (mj_step1: what a
    user reads of the data is the new state's); a training game's is not (nobody else reads it),
    and its state is the same bit for bit."""
    import mujoco

    from pe_mujoco.core.physics import SingleWorldSimulator
    config = GameConfig()
    consistent, training = SingleWorldSimulator(config), SingleWorldSimulator(config, consistent=False)
    steering = np.random.default_rng(5).uniform(-1, 1, (30, 2)) * config.steer_limits
    for simulator in (consistent, training):
        simulator.set_poses(np.array([[[0.0, 0.0, 0.0], [4.0, 3.0, 0.5]]]))
        for row in steering:
            simulator.advance(row[None], np.ones(1, dtype=bool))
    for field in ("qpos", "qvel", "qacc_warmstart", "act"):
        np.testing.assert_array_equal(getattr(consistent.data, field), getattr(training.data, field))
    assert consistent.consistent and not training.consistent
    game = BatchedGame(config, 1, "physics")                   # a training game's world: not consistent
    assert game.simulator.consistent is False
    game.simulator.bind(game.simulator.model, game.simulator.data)   # bound by a dm task: consistent again
    assert game.simulator.consistent is True
    positions = consistent.data.xpos.copy()
    mujoco.mj_forward(consistent.model, consistent.data)
    np.testing.assert_array_equal(consistent.data.xpos, positions)                    # already the new state's
    assert not np.array_equal(training.data.xpos, consistent.data.xpos)              # the last substep's start


def test_the_step_count_adds_each_period_of_every_world_in_play():
    from pe_mujoco.core.physics import PhysicsSimulator, StepCount
    config = GameConfig()
    single = BatchedGame(config, 1, "physics")
    batch = BatchedGame(config, 3, "physics", simulator=PhysicsSimulator(config, 3))
    substeps = single.simulator.substeps
    single.reset(np.array([[30.0, 0.0]]), max_plays=10)
    # the third game starts inside the capture radius: over at once, it is never stepped
    batch.reset(np.array([[30.0, 0.0], [0.0, 30.0], [0.1, 0.0]]), max_plays=10)
    assert batch.done.tolist() == [False, False, True]
    before = StepCount.now()
    for _ in range(4):
        single.step([0.1], [0.2])
        batch.step([0.1, 0.0, 0.0], [0.2, 0.0, 0.0])
    work = StepCount.since(before)
    assert work["single"] == 4 * substeps
    assert work["batched"] == 4 * 2 * substeps
    assert work["single_s"] > 0 and work["batched_s"] > 0
    single.close()
    batch.close()


def test_the_batch_kernels_compute_the_numpy_poses_and_servo_targets_bit_for_bit():
    """The batch's compiled track and servo targets are _poses_from_qpos and _write_controls
    term by term (exactly where numpy's arctan2/tan agree with libm here, LIBM_IS_NUMPY; the
    simulator takes numpy's own elsewhere)."""
    from pe_mujoco.core import physics as physics_module
    simulator = physics_module.PhysicsSimulator(GameConfig(), 3)
    rng = np.random.default_rng(11)
    qpos = rng.normal(size=(3, simulator.substeps, simulator.model.nq))
    for root in simulator._roots:                                  # unit quaternions, as MuJoCo keeps them
        q = qpos[..., root + 3:root + 7]
        q /= np.linalg.norm(q, axis=-1, keepdims=True)
    qpos[2, 1, simulator._roots[1]] = np.nan                       # one world's track not finite
    track, finite = np.empty((3, simulator.substeps, 2, 3)), np.empty(3, dtype=bool)
    physics_module._track_poses(qpos, simulator._roots, track, finite)
    expected = simulator._poses_from_qpos(qpos)
    assert finite.tolist() == [True, True, False] == np.isfinite(expected).all(axis=(1, 2, 3)).tolist()
    steering = rng.uniform(-1, 1, (3, 2)) * GameConfig().steer_limits
    ctrl, expected_ctrl = np.zeros((3, simulator.model.nu)), np.zeros((3, simulator.model.nu))
    physics_module._batch_servo_targets(steering, simulator._geometry, simulator._speeds, simulator._ctrl_columns, ctrl)
    simulator._write_controls(expected_ctrl, steering)
    if physics_module.LIBM_IS_NUMPY:
        np.testing.assert_array_equal(track[:2], expected[:2])
        np.testing.assert_array_equal(ctrl, expected_ctrl)
    else:
        np.testing.assert_allclose(track[:2], expected[:2], rtol=0, atol=1e-12)
        np.testing.assert_allclose(ctrl, expected_ctrl, rtol=0, atol=1e-12)
    simulator.close()


@pytest.mark.parametrize("batch_size", [1, 3])
def test_the_numpy_fallback_steps_as_the_kernels_where_they_agree(monkeypatch, batch_size):
    """Where numpy's transcendental functions differ from libm (LIBM_IS_NUMPY False) the simulators
    take numpy's; here, where they agree, both ways give the same games bit for bit."""
    from pe_mujoco.core import physics as physics_module
    if not physics_module.LIBM_IS_NUMPY:
        pytest.skip("numpy's tan/arctan2 differ from libm on this machine: the kernels are not used")
    config = GameConfig()
    steering = np.random.default_rng(4).uniform(-1, 1, (25, 2)) * config.steer_limits
    starts = np.array([[3.0, 2.0], [-4.0, 1.0], [0.5, 6.0]])[:batch_size]
    runs = []
    for libm in (True, False):
        monkeypatch.setattr(physics_module, "LIBM_IS_NUMPY", libm)
        game = BatchedGame(config, batch_size, "physics")
        game.reset(starts, max_plays=25)
        poses = [game.step(np.full(batch_size, u_p), np.full(batch_size, u_e)).observation.poses for u_p, u_e in steering]
        runs.append(np.array(poses))
        game.close()
    np.testing.assert_array_equal(runs[0], runs[1])
