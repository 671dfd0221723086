"""Assemble the MuJoCo world: models/arena.xml with two copies of models/car.xml named
"pursuer" (red) and "evader" (blue), each on a free joint. Also the Ackermann steering map.

Each car is built from its own game parameters (wheelbase, speed) and the physics options
(:class:`~pe_mujoco.core.config.PhysicsConfig`: tyre friction, chassis mass, servo gains, the
drive-force limit). This module is the one compile path: the batched worlds of the learners,
the dm_control task's `Physics` and the renderer all compile `arena_mjcf(...)`.
"""
from __future__ import annotations

import math
import warnings
from importlib import resources
from pathlib import Path

import mujoco  # the GL back-end was chosen before this, by `import pe_mujoco` (envs/gl.py)
import numpy as np
from dm_control import mjcf

from .config import ConfigError, GameConfig, PhysicsConfig


# models/ sits at the top of the source tree and is installed as the package data pe_mujoco.models
def _models_dir() -> Path:
    try:
        return Path(str(resources.files("pe_mujoco.models")))
    except ModuleNotFoundError:       # the source tree's pe_mujoco/ imported beside a non-editable install
        return Path(__file__).resolve().parents[2] / "models"


MODELS_DIR = _models_dir()
ROLE_COLORS = {"pursuer": (0.85, 0.15, 0.15, 1.0), "evader": (0.15, 0.35, 0.9, 1.0)}
WHEELBASE = 1.0          # m, the paper's R: the default; each car's comes from GameConfig
TRACK = 0.8              # m
WHEEL_RADIUS = 0.2       # m
CHASSIS_HEIGHT = 0.2     # m, height of the reference site (rear axle centre)
STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS
MIN_DRIVE_RANGE = 3.0    # m/s: the drive's ctrlrange is at least +-this, and always covers the car's speed


class SlidingNotice(UserWarning):
    """A run whose physics steps finer than configured, because a car's full-lock circle slides (physics.sliding)."""


def drive_range(speed: float) -> float:
    """Half-width of the drive servo's ctrlrange (m/s) for a car commanded at `speed`."""
    return max(MIN_DRIVE_RANGE, 1.5 * abs(speed))


def _car_mjcf(role: str, wheelbase: float, speed: float, physics: PhysicsConfig, *, name: str | None = None,
              rgba=None, contact_bits: tuple[int, int] | None = None) -> mjcf.RootElement:
    """One car of `role`, named `name` (default the role), coloured `rgba` (default the role's);
    with physics.collide_cars its chassis takes `contact_bits` (contype, conaffinity) (default: it
    touches the other role's chassis only)."""
    car = mjcf.from_path(str(MODELS_DIR / "car.xml"))
    car.model = name or role
    body = car.find("geom", "body")
    body.rgba = ROLE_COLORS[role] if rgba is None else rgba
    body.mass = physics.chassis_mass
    # the chassis spans from 0.25 m behind the rear axle to 0.25 m ahead of the front one
    body.size = [0.5 * wheelbase + 0.25, 0.32, 0.12]
    body.pos = [0.5 * wheelbase, 0.0, 0.2]
    car.find("geom", "nose").pos = [wheelbase + 0.3, 0.0, 0.22]
    for side in ("left", "right"):
        knuckle = car.find("body", f"front_{side}_knuckle")
        knuckle.pos = [wheelbase, knuckle.pos[1], knuckle.pos[2]]
        servo = car.find("actuator", f"front_{side}_steer")
        servo.kp, servo.kv = physics.steer_kp, physics.steer_kv
    if physics.rear_axle == "rigid":
        _rigid_rear_axle(car)
    for wheel in ("rear_left", "rear_right", "front_left", "front_right"):
        geom = car.find("geom", f"{wheel}_contact")
        geom.friction = [physics.friction, 0.005, 0.0001]
        if physics.wheel_geometry == "cylinder":         # the visual tyre as the collision shape too
            geom.type, geom.size, geom.euler = "cylinder", [WHEEL_RADIUS, 0.06], [math.pi / 2, 0.0, 0.0]
    drive = car.find("actuator", "drive")
    drive.kv = physics.drive_kv
    limit = drive_range(speed)
    drive.ctrlrange = [-limit, limit]
    if physics.drive_force_limit is not None:
        drive.forcerange = [-physics.drive_force_limit, physics.drive_force_limit]
    if physics.collide_cars:       # chassis-chassis contacts only (off by default: a car is far larger than l)
        own, other = contact_bits or ((4, 8) if role == "pursuer" else (8, 4))
        body.contype, body.conaffinity = own, other
    return car


def _rigid_rear_axle(car: mjcf.RootElement) -> None:
    """Both rear wheels on one body spinning on one joint (no differential: they cannot turn at
    different speeds, so they scrub in a turn), driven directly: a body, a joint and a tendon fewer."""
    chassis = car.find("body", "chassis")
    axle = chassis.add("body", name="rear_axle", pos=[0.0, 0.0, 0.0])
    spin = axle.add("joint", name="rear_axle_spin", dclass=car.find("default", "spin"))
    for side, y in (("left", TRACK / 2), ("right", -TRACK / 2)):
        car.find("body", f"rear_{side}_wheel").remove()
        axle.add("geom", name=f"rear_{side}_contact", dclass=car.find("default", "wheel_collision"), pos=[0.0, y, 0.0])
        axle.add("geom", name=f"rear_{side}_visual", dclass=car.find("default", "wheel_visual"), pos=[0.0, y, 0.0])
    car.find("tendon", "rear_differential").remove()
    drive = car.find("actuator", "drive")
    drive.tendon = None
    drive.joint = spin


def physics_as_run(physics: PhysicsConfig | dict | None, game: GameConfig) -> PhysicsConfig:
    """The options a simulation of `game` steps with: the configured step must divide the control
    period; then :meth:`PhysicsConfig.for_game` (physics.sliding: a finer step where a car's
    full-lock circle slides, with a :class:`SlidingNotice`, or a refusal). Only for scenes that are
    simulated: a kinematic game's scene and a renderer's are never integrated."""
    physics = PhysicsConfig.coerce(physics)
    physics.substeps(game.control_period)
    notice = physics.sliding_notice(game)
    if notice:
        warnings.warn(notice, SlidingNotice, stacklevel=3)
    return physics.for_game(game)


def arena_mjcf(physics: PhysicsConfig | dict | None = None, game: GameConfig | None = None,
               **options) -> mjcf.RootElement:
    """The arena with both cars attached, as a dm_control MJCF element. `options` are
    PhysicsConfig fields (e.g. timestep=0.005, collide_cars=True) on top of `physics`;
    each car takes its wheelbase and speed from `game` (default: the paper's). The options are
    used as given: a scene that is simulated takes them through :func:`physics_as_run` first."""
    physics = PhysicsConfig.coerce(physics)
    if options:
        import dataclasses
        physics = PhysicsConfig.coerce({**dataclasses.asdict(physics), **options})
    game = game or GameConfig()
    arena = mjcf.from_path(str(MODELS_DIR / "arena.xml"))
    arena.option.timestep = physics.timestep
    arena.option.cone, arena.option.impratio = physics.cone, physics.impratio
    arena.option.iterations, arena.option.tolerance = physics.solver_iterations, physics.solver_tolerance
    for role, wheelbase, speed in zip(ROLE_COLORS, game.wheelbases, game.speeds):
        frame = arena.attach(_car_mjcf(role, wheelbase, speed, physics))
        frame.add("freejoint", name="root")
    if physics.collide_cars:       # contact between the cars counts as capture: a sensor reports it
        arena.sensor.add("contact", name="cars_touch", subtree1=arena.find("body", "pursuer/chassis"),
                         subtree2=arena.find("body", "evader/chassis"), data="found", num=1)
    return arena


def robot_names(game: GameConfig) -> list[str]:
    """The cars of a team game, [pursuers..., evaders...]: pursuer_0 ... and evader_0 ...."""
    return [f"pursuer_{i}" for i in range(game.pursuers)] + [f"evader_{j}" for j in range(game.evaders)]


def member_color(role: str, member: int, members: int) -> tuple[float, float, float, float]:
    """The team colour of `role` (red pursuers, blue evaders), a lighter shade for each later member."""
    red, green, blue, alpha = ROLE_COLORS[role]
    light = 0.4 * member / max(members - 1, 1) if members > 1 else 0.0
    return (red + (1 - red) * light, green + (1 - green) * light, blue + (1 - blue) * light, alpha)


def team_arena_mjcf(physics: PhysicsConfig | dict | None = None, game: GameConfig | None = None) -> mjcf.RootElement:
    """The arena with the n + m cars of a team game (:func:`robot_names`), each built from its
    own wheelbase and speed (:meth:`GameConfig.robot_values`). With physics.collide_cars every pair of chassis collides
    (pursuer-pursuer and evader-evader too), and a contact sensor for each pursuer-evader pair,
    "touch_pursuer_i_evader_j", makes a touch a capture."""
    physics = PhysicsConfig.coerce(physics)
    game = game or GameConfig()
    arena = mjcf.from_path(str(MODELS_DIR / "arena.xml"))
    arena.option.timestep = physics.timestep
    arena.option.cone, arena.option.impratio = physics.cone, physics.impratio
    arena.option.iterations, arena.option.tolerance = physics.solver_iterations, physics.solver_tolerance
    names = robot_names(game)
    for k, (name, wheelbase, speed) in enumerate(zip(names, game.robot_values("wheelbase"), game.robot_values("speed"))):
        role, member, members = (("pursuer", k, game.pursuers) if k < game.pursuers
                                 else ("evader", k - game.pursuers, game.evaders))
        car = _car_mjcf(role, wheelbase, speed, physics, name=name, rgba=member_color(role, member, members),
                        contact_bits=(4, 4))
        arena.attach(car).add("freejoint", name="root")
    if physics.collide_cars:
        for pursuer in names[:game.pursuers]:
            for evader in names[game.pursuers:]:
                arena.sensor.add("contact", name=f"touch_{pursuer}_{evader}", subtree1=arena.find("body", f"{pursuer}/chassis"),
                                 subtree2=arena.find("body", f"{evader}/chassis"), data="found", num=1)
    return arena


def compile_team_model(physics: PhysicsConfig | dict | None = None, game: GameConfig | None = None) -> mujoco.MjModel:
    """The compiled scene of a team game (see :func:`team_arena_mjcf`)."""
    arena = team_arena_mjcf(physics, game)
    return mujoco.MjModel.from_xml_string(arena.to_xml_string(), arena.get_assets())


def compile_model(physics: PhysicsConfig | dict | None = None, game: GameConfig | None = None,
                  **options) -> mujoco.MjModel:
    """The compiled scene (see :func:`arena_mjcf`)."""
    arena = arena_mjcf(physics, game, **options)
    return mujoco.MjModel.from_xml_string(arena.to_xml_string(), arena.get_assets())


def ackermann_angles(steer, wheelbase: float = WHEELBASE, track: float = TRACK):
    """Left and right front-wheel angles for a steering angle u of the bicycle model: both
    wheels' axes pass through the turning centre at L / tan(u) beside the rear axle centre."""
    tan_u = np.tan(steer)
    left = np.arctan2(wheelbase * tan_u, wheelbase - 0.5 * track * tan_u)
    right = np.arctan2(wheelbase * tan_u, wheelbase + 0.5 * track * tan_u)
    # arctan2 with a negative denominator (beyond full lock) would flip the wheel; keep it in (-pi/2, pi/2)
    return np.arctan(np.tan(left)), np.arctan(np.tan(right))


class CarIndex:
    """Addresses of one car's joints, actuators and sensors in the compiled model, and its
    geometry (wheelbase, track, wheel radius) as the model has it."""

    def __init__(self, model: mujoco.MjModel, role: str):
        def joint(name):
            return model.joint(f"{role}/{name}")
        try:
            root = next(i for i in range(model.njnt) if model.jnt_type[i] == mujoco.mjtJoint.mjJNT_FREE
                        and model.joint(i).name.startswith(f"{role}/"))
            self.qpos_root = int(model.jnt_qposadr[root])
            self.qvel_root = int(model.jnt_dofadr[root])
            self.qpos_steer = [int(joint(f"front_{s}_steer").qposadr[0]) for s in ("left", "right")]
            self.qvel_spin = [int(model.jnt_dofadr[j]) for j in range(model.njnt)      # every wheel's spin joint
                              if model.joint(j).name.startswith(f"{role}/") and model.joint(j).name.endswith("_spin")]
            self.actuator_steer = [int(model.actuator(f"{role}/front_{s}_steer").id) for s in ("left", "right")]
            self.actuator_drive = int(model.actuator(f"{role}/drive").id)
            self.sensor_position = int(model.sensor_adr[model.sensor(f"{role}/reference_pos").id])
            self.sensor_heading = int(model.sensor_adr[model.sensor(f"{role}/heading").id])
            knuckle = model.body(f"{role}/front_left_knuckle")
            self.chassis_body = int(model.body(f"{role}/chassis").id)
            self.wheel_radius = float(model.geom(f"{role}/rear_left_contact").size[0])
        except (StopIteration, KeyError) as error:
            raise ConfigError(f"the model has no complete car {role!r} (models/car.xml attached as {role!r}): {error}") from None
        self.wheelbase = float(knuckle.pos[0])
        self.track = 2.0 * float(knuckle.pos[1])

    def wheel_angles(self, steer):
        return ackermann_angles(steer, self.wheelbase, self.track)

    def write_pose(self, qpos: np.ndarray, qvel: np.ndarray, x: float, y: float, heading: float, speed: float,
                   steer: float) -> None:
        """Place the car with its reference point at (x, y), heading `heading`, already rolling at `speed`."""
        qpos[self.qpos_root: self.qpos_root + 7] = [x, y, 0.0, math.cos(heading / 2), 0.0, 0.0, math.sin(heading / 2)]
        qpos[self.qpos_steer] = self.wheel_angles(steer)
        qvel[self.qvel_root: self.qvel_root + 6] = [speed * math.cos(heading), speed * math.sin(heading), 0, 0, 0, 0]
        qvel[self.qvel_spin] = speed / self.wheel_radius
