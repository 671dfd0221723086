"""The `physics` section of the run configuration: validation, config.json, --set, and that each
option reaches the compiled MuJoCo model."""
import json
import math
import re

import mujoco
import numpy as np
import pytest

from pe_mujoco.core.config import (
    ConfigError,
    GameConfig,
    PhysicsConfig,
    RunConfig,
    with_overrides,
)
from pe_mujoco.core.scene import compile_model, drive_range


def test_the_defaults_are_the_measured_cheap_model_and_exact_is_the_earlier_one():
    physics = PhysicsConfig()
    assert (physics.timestep, physics.friction, physics.chassis_mass, physics.impratio) == (0.02, 1.2, 20.0, 1.0)
    assert physics.steer_rate_limit is None and physics.drive_force_limit is None and physics.collide_cars is False
    model = compile_model()
    drive = model.actuator("pursuer/drive")
    assert not model.actuator_forcelimited[drive.id]                      # an unlimited drive, as before
    assert model.geom("pursuer/rear_left_contact").friction[0] == 1.2
    assert model.body("pursuer/front_left_knuckle").pos[0] == 1.0
    assert model.actuator("pursuer/front_left_steer").gainprm[0] == 200.0
    assert (model.opt.timestep, model.opt.impratio) == (0.02, 1.0)
    exact = compile_model(PhysicsConfig.preset("exact"))
    assert (exact.opt.timestep, exact.opt.impratio, exact.actuator("pursuer/front_left_steer").gainprm[0]) == (0.01, 10.0, 400.0)
    assert exact.actuator("pursuer/front_left_steer").biasprm[2] == -20.0            # kv of the exact servo


def test_a_preset_is_a_starting_point_for_other_options_and_unknown_presets_are_refused():
    from pe_mujoco.core.config import RunConfig, with_overrides
    physics = PhysicsConfig.coerce({"friction": 0.3, "preset": "exact"})
    assert (physics.timestep, physics.friction, physics.steer_kp) == (0.01, 0.3, 400.0)
    config = with_overrides(RunConfig(), {"physics.friction": 0.5, "physics.preset": "exact"})   # order does not matter
    assert (config.physics.timestep, config.physics.friction) == (0.01, 0.5)
    with pytest.raises(ConfigError, match=r"physics.preset must be one of \['default', 'exact', 'converged'\]"):
        PhysicsConfig.preset("precise")
    with pytest.raises(ConfigError, match="physics.preset"):
        with_overrides(RunConfig(), {"physics.preset": "precise"})
    with pytest.raises(ConfigError, match="physics.preset"):          # not a name at all: the same clear error
        PhysicsConfig.coerce({"preset": ["exact"]})


@pytest.mark.parametrize("name, value, allowed", [("cone", "round", "elliptic"), ("wheel_geometry", "box", "sphere"),
                                                  ("rear_axle", "split", "differential"), ("impratio", 0.5, ">= 1"),
                                                  ("solver_iterations", 0, ">= 1"), ("solver_tolerance", -1.0, "[0, 1)")])
def test_model_options_refuse_bad_values_naming_the_parameter(name, value, allowed):
    with pytest.raises(ConfigError, match=rf"physics\.{name}.*{re.escape(allowed)}"):
        PhysicsConfig(**{name: value})


def test_model_options_reach_the_compiled_model():
    model = compile_model(PhysicsConfig(cone="pyramidal", impratio=3.0, solver_iterations=7, solver_tolerance=1e-5))
    assert (model.opt.cone, model.opt.impratio, model.opt.iterations, model.opt.tolerance) == (
        mujoco.mjtCone.mjCONE_PYRAMIDAL, 3.0, 7, 1e-5)
    cylinder = compile_model(PhysicsConfig(wheel_geometry="cylinder"))
    assert cylinder.geom("evader/front_right_contact").type == mujoco.mjtGeom.mjGEOM_CYLINDER
    default, rigid = compile_model(), compile_model(PhysicsConfig(rear_axle="rigid"))
    assert (default.nbody - rigid.nbody, default.nv - rigid.nv, rigid.ntendon) == (2, 2, 0)   # one body and joint fewer per car
    assert rigid.geom("pursuer/rear_left_contact").bodyid == rigid.geom("pursuer/rear_right_contact").bodyid


@pytest.mark.parametrize("name, value", [
    ("friction", 0.0), ("friction", -0.3), ("friction", math.nan), ("chassis_mass", 0), ("chassis_mass", "20"),
    ("steer_rate_limit", -1.0), ("steer_rate_limit", 0.0), ("steer_rate_limit", True), ("drive_force_limit", "a"),
    ("drive_force_limit", -5.0), ("steer_kp", 0.0), ("steer_kv", -1.0), ("drive_kv", math.inf), ("timestep", 0.0),
    ("threads", -1), ("collide_cars", 1)])
def test_invalid_values_are_refused_with_the_parameter_named(name, value):
    with pytest.raises(ConfigError, match=f"physics.{name}"):
        PhysicsConfig(**{name: value})


def test_an_infinite_limit_means_no_limit_and_stays_json():
    physics = PhysicsConfig(steer_rate_limit=math.inf, drive_force_limit=math.inf)
    assert physics.steer_rate_limit is None and physics.drive_force_limit is None


def test_coerce_takes_a_dict_or_the_object_and_names_unknown_fields():
    assert PhysicsConfig.coerce({"friction": 0.3}).friction == 0.3
    physics = PhysicsConfig(friction=0.4)
    assert PhysicsConfig.coerce(physics) is physics
    with pytest.raises(ConfigError, match="frction"):
        PhysicsConfig.coerce({"frction": 0.3})


def test_physics_is_saved_in_config_json_and_set_by_dotted_overrides():
    config = with_overrides(RunConfig(), {"physics.friction": 0.4, "physics.steer_rate_limit": 1.5,
                                          "physics.drive_force_limit": 50.0})
    text = json.dumps(config.to_dict(), allow_nan=False)          # as core.files.write_json writes it
    again = RunConfig.from_dict(json.loads(text))
    assert again == config and again.physics.friction == 0.4 and again.physics.steer_rate_limit == 1.5
    with pytest.raises(ConfigError, match="physics.friction"):
        with_overrides(RunConfig(), {"physics.friction": -1.0})
    with pytest.raises(ConfigError, match="physics.grip"):
        with_overrides(RunConfig(), {"physics.grip": 1.0})


def test_each_option_reaches_the_compiled_model():
    physics = PhysicsConfig(friction=0.25, chassis_mass=35.0, drive_force_limit=80.0, steer_kp=900.0, steer_kv=45.0,
                            drive_kv=500.0, timestep=0.005, sliding="allow")      # allow: the step as set
    game = GameConfig(pursuer_wheelbase=2.0, evader_wheelbase=0.7, pursuer_speed=6.0, evader_speed=3.0)
    model = compile_model(physics, game)
    assert model.opt.timestep == 0.005
    for role, wheelbase, speed in (("pursuer", 2.0, 6.0), ("evader", 0.7, 3.0)):
        for wheel in ("rear_left", "rear_right", "front_left", "front_right"):
            assert model.geom(f"{role}/{wheel}_contact").friction[0] == 0.25
        assert model.body(f"{role}/front_right_knuckle").pos[0] == wheelbase
        assert model.body(f"{role}/chassis").mass[0] == pytest.approx(35.5)          # with the 0.5 kg nose
        drive = model.actuator(f"{role}/drive")
        low, high = drive.ctrlrange
        assert low <= -speed and high >= speed                                       # never clips the command
        assert model.actuator_forcelimited[drive.id] and tuple(drive.forcerange) == (-80.0, 80.0)
        assert drive.gainprm[0] == 500.0
        assert model.actuator(f"{role}/front_left_steer").gainprm[0] == 900.0
        assert model.actuator(f"{role}/front_left_steer").biasprm[2] == -45.0
    # the chassis box spans the wheelbase: from 0.25 m behind the rear axle to 0.25 m past the front one
    box = model.geom("pursuer/body")
    assert box.pos[0] - box.size[0] == pytest.approx(-0.25) and box.pos[0] + box.size[0] == pytest.approx(2.25)


def test_the_drive_range_covers_any_speed():
    for speed in (0.5, 1.0, 3.0, 4.0, 12.0):
        assert drive_range(speed) >= speed


def test_a_car_without_its_parts_is_refused_by_name():
    import mujoco

    from pe_mujoco.core.physics import PhysicsSimulator
    empty = mujoco.MjModel.from_xml_string("<mujoco><worldbody><geom type='plane' size='1 1 1'/></worldbody></mujoco>")
    with pytest.raises(ConfigError, match="pursuer"):
        PhysicsSimulator(GameConfig(), 1, model=empty)


def test_kinematic_mode_ignores_physics_options():
    from pe_mujoco import BatchedGame
    tracks = []
    for physics in (None, {"friction": 0.05, "steer_rate_limit": 0.1}):
        game = BatchedGame(GameConfig(), 1, "kinematic", physics)
        game.reset(np.array([[6.0, 7.0]]), max_plays=20)
        for _ in range(20):
            game.step([0.5], [1.0])
        tracks.append(game.simulator.poses.copy())
    np.testing.assert_array_equal(tracks[0], tracks[1])


def test_the_command_lines_set_takes_a_preset_and_resume_sees_no_conflict_with_the_same_flags():
    from pe_mujoco.study.runs import outdir
    from pe_mujoco.study.runs.validation import apply_overrides
    given = {"physics.friction": 0.5, "physics.preset": "exact"}
    config = apply_overrides(RunConfig(), given)                      # what every subcommand's --set goes through
    assert (config.physics.timestep, config.physics.friction, config.physics.impratio) == (0.01, 0.5, 10.0)
    with pytest.raises(ConfigError, match=r"--set physics.preset must be one of \['default', 'exact', 'converged'\], got 'fast'"):
        apply_overrides(RunConfig(), {"physics.preset": "fast"})
    assert outdir.resume_conflicts(config, {"--set": given}) == []
    conflicts = outdir.resume_conflicts(config, {"--set": {"physics.preset": "default", "physics.friction": 0.5}})
    assert len(conflicts) == 1 and "physics.timestep" in conflicts[0] and "physics.preset=default" in conflicts[0]
    assert outdir.resume_conflicts(config, {"--set": {"physics.friction": 0.7}}) == [
        "--set physics.friction=0.7 (the run has 0.5)"]


def test_a_config_json_round_trips_to_the_model_it_names():
    assert RunConfig.from_dict(RunConfig().to_dict()).physics == PhysicsConfig()
    saved = RunConfig(physics=PhysicsConfig.preset("exact")).to_dict()
    assert RunConfig.from_dict(saved).physics == PhysicsConfig.preset("exact")


@pytest.mark.parametrize("field, value, message", [
    ("drive_kv", 1e-9, r"physics.drive_kv = 1e-09 N/\(m/s\) cannot hold a car's speed.*set physics.drive_kv >= 20"),
    ("drive_kv", 19.0, "cannot hold a car's speed"),
    ("solver_iterations", 99_999_999_999, r"physics.solver_iterations must be an integer in \[1, 100000\]"),
])
def test_physics_options_a_car_cannot_run_on_are_refused_naming_the_option(field, value, message):
    with pytest.raises(ConfigError, match=message):
        PhysicsConfig(**{field: value})
    PhysicsConfig(drive_kv=20.0, solver_iterations=100_000)         # the bounds themselves are allowed
