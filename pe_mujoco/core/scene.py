"""Assemble the MuJoCo world: models/arena.xml with two copies of models/car.xml named
"pursuer" (red) and "evader" (blue), each on a free joint. Also the Ackermann steering map."""
from __future__ import annotations

import math
import os
from importlib import resources
from pathlib import Path

import numpy as np

# The GL back-end must be chosen before mujoco or dm_control is imported anywhere (see gl.py);
# PyOpenGL's platform must agree with MuJoCo's.
os.environ.setdefault("MUJOCO_GL", "egl")
if os.environ["MUJOCO_GL"] in ("egl", "osmesa"):
    os.environ["PYOPENGL_PLATFORM"] = os.environ["MUJOCO_GL"]

import mujoco  # noqa: E402
from dm_control import mjcf  # noqa: E402

# models/ sits at the top of the source tree and is installed as the package data pe_mujoco.models
MODELS_DIR = Path(str(resources.files("pe_mujoco.models")))
ROLE_COLORS = {"pursuer": (0.85, 0.15, 0.15, 1.0), "evader": (0.15, 0.35, 0.9, 1.0)}
WHEELBASE = 1.0          # m, the paper's R
TRACK = 0.8              # m
WHEEL_RADIUS = 0.2       # m
CHASSIS_HEIGHT = 0.2     # m, height of the reference site (rear axle centre)
STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS


def arena_mjcf(*, timestep: float = 0.01, collide_cars: bool = False) -> mjcf.RootElement:
    """The arena with both cars attached, as a dm_control MJCF element."""
    arena = mjcf.from_path(str(MODELS_DIR / "arena.xml"))
    arena.option.timestep = timestep
    for role, rgba in ROLE_COLORS.items():
        car = mjcf.from_path(str(MODELS_DIR / "car.xml"))
        car.model = role
        car.find("geom", "body").rgba = rgba
        if collide_cars:           # chassis-chassis contacts only (off by default: a car is far larger than l)
            own, other = (4, 8) if role == "pursuer" else (8, 4)
            car.find("geom", "body").contype = own
            car.find("geom", "body").conaffinity = other
        frame = arena.attach(car)
        frame.add("freejoint", name="root")
    if collide_cars:               # contact between the cars counts as capture: a sensor reports it
        arena.sensor.add("contact", name="cars_touch", subtree1=arena.find("body", "pursuer/chassis"),
                         subtree2=arena.find("body", "evader/chassis"), data="found", num=1)
    return arena


def compile_model(**options) -> mujoco.MjModel:
    arena = arena_mjcf(**options)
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
    """Addresses of one car's joints, actuators and sensors in the compiled model."""

    def __init__(self, model: mujoco.MjModel, role: str):
        def joint(name):
            return model.joint(f"{role}/{name}")
        root = next(i for i in range(model.njnt) if model.jnt_type[i] == mujoco.mjtJoint.mjJNT_FREE
                    and model.joint(i).name.startswith(f"{role}/"))
        self.qpos_root = int(model.jnt_qposadr[root])
        self.qvel_root = int(model.jnt_dofadr[root])
        self.qpos_steer = [int(joint(f"front_{s}_steer").qposadr[0]) for s in ("left", "right")]
        self.qvel_spin = [int(joint(f"{w}_spin").dofadr[0]) for w in ("rear_left", "rear_right", "front_left", "front_right")]
        self.actuator_steer = [int(model.actuator(f"{role}/front_{s}_steer").id) for s in ("left", "right")]
        self.actuator_drive = int(model.actuator(f"{role}/drive").id)
        self.sensor_position = int(model.sensor_adr[model.sensor(f"{role}/reference_pos").id])
        self.sensor_heading = int(model.sensor_adr[model.sensor(f"{role}/heading").id])

    def write_pose(self, qpos: np.ndarray, qvel: np.ndarray, x: float, y: float, heading: float, speed: float,
                   steer: float) -> None:
        """Place the car with its reference point at (x, y), heading `heading`, already rolling at `speed`."""
        qpos[self.qpos_root: self.qpos_root + 7] = [x, y, 0.0, math.cos(heading / 2), 0.0, 0.0, math.sin(heading / 2)]
        qpos[self.qpos_steer] = ackermann_angles(steer)
        qvel[self.qvel_root: self.qvel_root + 6] = [speed * math.cos(heading), speed * math.sin(heading), 0, 0, 0, 0]
        qvel[self.qvel_spin] = speed / WHEEL_RADIUS
