"""Steady states of one car alone at constant steering and commanded speed, in MuJoCo.

Where the tyres grip, eq. (1) is the truth: the reference point (the rear axle centre) turns on
L / tan u at the commanded speed. Where they slide it is not, and the reference is the same car
with MuJoCo's step refined until the answer stops changing (the preset "converged",
:data:`~pe_mujoco.core.config.PHYSICS_PRESETS`). :func:`steady_states` drives cars and reads their
steady state; `pe-mujoco models --part steady` measures every model against the converged one on
:data:`GRID`.

Every world of a persistent ``mujoco.batch.Batch`` holds both cars far apart (200 m: they never
meet): the pursuer drives one point and the evader another, at the world's friction and
drive-force limit (a per-world model of the same scene). Each car starts on a straight line at its
commanded speed with the steering already set, and after `duration_s` the last `window_s` are read
(sampled every 0.1 s):

* the circle of the reference point and of the centre of mass (a fixed point of the chassis frame),
  least-squares fits (:func:`~pe_mujoco.core.geometry.fitted_circle`), and the speed of each;
* the **slip angle** at the rear axle centre: between the chassis heading and that point's velocity
  (0 in eq. (1), which never lets the rear axle move sideways);
* the rear wheels' surface speed (the drive servo's own velocity, the rear axle's rolling speed);
* the lateral acceleration of the centre of mass, v^2 / R, against Coulomb's bound mu g.

:func:`classify` names the steady state:

* ``grip``: a steady circle within 5% of eq. (1)'s radius L / tan u, at the commanded speed (5%);
* ``drift``: a steady circle off it (the tyres slide, the car still goes round);
* ``spin-out``: a steady motion with the rear-axle slip above 45 degrees and the rear wheels more
  than 10% faster than the car (power oversteer: the drive holds the wheels' speed, the rear axle
  breaks away, a "doughnut"; its centre wanders, so only its radius and speed must be steady);
* ``unsteady``: no steady state (radius or speed change by more than 5% between the halves of the
  window, or, but for a spin-out, the points lie off their circle by more than 15% of its radius, rms);
* ``failed``: the world diverged (an outcome of its own, never a steady state);
* ``refused``: the configuration refused to run this point (``physics.sliding = "refuse"``).
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from .config import ConfigError, G, GameConfig, PhysicsConfig
from .geometry import fitted_circle
from .scene import CHASSIS_HEIGHT, CarIndex, compile_model, mujoco

ROLES = ("pursuer", "evader")
CLASSES = ("grip", "drift", "spin-out", "unsteady", "failed", "refused")
STEADY_CLASSES = ("grip", "drift", "spin-out")         # a steady state: its radius and speed are the answer
GRIP_TOLERANCE = 0.05        # grip: radius within 5% of L / tan u and speed within 5% of the command
SPIN_SLIP_DEG = 45.0         # spin-out: rear-axle slip above this ...
SPIN_WHEEL_RATIO = 1.1       # ... and the rear wheels this much faster than the car
STEADY_SPREAD = 0.05         # steady: radius and speed differ by at most 5% between the window's halves
STEADY_RESIDUAL = 0.15       # ... and the points lie on their circle within 15% of its radius (rms: a spin wobbles)
STEADY_AGREEMENT = 0.05     # a model "gives the converged steady state": radius and speed within 5% of the reference's
SAMPLE_S = 0.1               # the track is sampled every 0.1 s
DURATION_S, WINDOW_S = 80.0, 20.0     # a spin-out settles in 60-80 s (radius and speed then move < 1% to 150 s)
STARTS = ((-100.0, 0.0), (100.0, 0.0))        # the two cars' starting points: 200 m apart


@dataclasses.dataclass(frozen=True)
class Drive:
    """One drive: a car (`role`) at steering `steer` [rad] and commanded `speed` [m/s] on tyre friction
    `friction`, with the drive-force limit `force_limit` [N] (None: unlimited)."""

    role: str
    friction: float
    speed: float
    steer: float
    force_limit: float | None = None

    def __post_init__(self) -> None:
        if self.role not in ROLES:
            raise ConfigError(f"Drive.role must be one of {list(ROLES)}, got {self.role!r}")
        for name in ("friction", "speed", "steer"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value) or value <= 0:
                raise ConfigError(f"Drive.{name} must be a finite number > 0, got {value!r}")
        if self.force_limit is not None and not (isinstance(self.force_limit, (int, float)) and self.force_limit > 0):
            raise ConfigError(f"Drive.force_limit must be a number > 0 or None (unlimited), got {self.force_limit!r}")


def _com_offset(model: mujoco.MjModel, car: CarIndex) -> np.ndarray:
    """(x, y) of the car's centre of mass in its chassis frame, from the reference point (rear axle centre)."""
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    root = car.chassis_body
    local = data.xmat[root].reshape(3, 3).T @ (data.subtree_com[root] - data.xpos[root])
    return np.array([local[0], local[1]])


def world_game(pair: tuple[Drive, Drive], game: GameConfig) -> GameConfig:
    """The game whose run a world of `pair` steps as: `game` at the pair's two speeds."""
    return dataclasses.replace(game, pursuer_speed=pair[0].speed, evader_speed=pair[1].speed)


def world_physics(physics: PhysicsConfig, pair: tuple[Drive, Drive], game: GameConfig) -> PhysicsConfig:
    """The options a world of `pair` runs with: its friction and drive-force limit, and the step that a run
    of a game at its two speeds takes (:meth:`PhysicsConfig.for_game`; a ConfigError where it refuses)."""
    own = dataclasses.replace(physics, friction=pair[0].friction, drive_force_limit=pair[0].force_limit)
    return own.for_game(world_game(pair, game))


def world_options(physics: PhysicsConfig | dict | None, drives: list[tuple[Drive, Drive]],
                  game: GameConfig | None = None) -> list[PhysicsConfig | None]:
    """Each world's resolved options (:func:`world_physics`, with ``sliding = "allow"``: the step chosen), or
    None where the configuration refuses the world."""
    physics = PhysicsConfig.coerce(physics)
    game = game or GameConfig()
    out: list[PhysicsConfig | None] = []
    for pair in drives:
        if tuple(d.role for d in pair) != ROLES:
            raise ConfigError("each world is a (pursuer drive, evader drive) pair")
        if pair[1].friction != pair[0].friction or pair[1].force_limit != pair[0].force_limit:
            raise ConfigError("both drives of a world share its friction and drive-force limit")
        try:
            out.append(dataclasses.replace(world_physics(physics, pair, game), sliding="allow"))
        except ConfigError:
            out.append(None)
    return out


def drive_worlds(physics: PhysicsConfig | dict | None | list, drives: list[tuple[Drive, Drive]], *,
                 game: GameConfig | None = None, duration_s: float = DURATION_S, sample_s: float = SAMPLE_S) -> dict:
    """Drive every (pursuer drive, evader drive) pair in one world for `duration_s`, each world at the step
    :func:`world_physics` gives it (`physics` may also be :func:`world_options`' list: each world's own options,
    None for a refused one); worlds that differ only in friction and drive-force limit share one batch.
    Returns {"poses" (samples, worlds, 2, 3) of the reference points, "com" (samples, worlds, 2, 2),
    "com_velocity" and "axle_velocity" (samples, worlds, 2, 2), "wheel_speed" (samples, worlds, 2),
    "failed" and "refused" (worlds,), "timestep" (worlds,), "sample_s"}."""
    game = game or GameConfig()
    own = physics if isinstance(physics, list) else world_options(physics, drives, game)
    if len(own) != len(drives):
        raise ConfigError(f"{len(own)} world options for {len(drives)} worlds")
    top = dataclasses.replace(game, pursuer_speed=max(max(p[0].speed for p in drives), game.pursuer_speed),
                              evader_speed=max(max(p[1].speed for p in drives), game.evader_speed))
    groups: dict[PhysicsConfig, list[int]] = {}
    refused = np.array([options is None for options in own], dtype=bool)
    steps = np.array([np.nan if options is None else options.timestep for options in own])
    for w, options in enumerate(own):
        if options is not None:
            groups.setdefault(dataclasses.replace(options, friction=1.0, drive_force_limit=None), []).append(w)
    samples = int(round(duration_s / sample_s))
    shape = (samples, len(drives), 2)
    out = {"poses": np.full((*shape, 3), np.nan), "com": np.full((*shape, 2), np.nan),
           "com_velocity": np.full((*shape, 2), np.nan), "axle_velocity": np.full((*shape, 2), np.nan),
           "wheel_speed": np.full(shape, np.nan), "failed": refused.copy(), "refused": refused, "timestep": steps,
           "sample_s": sample_s}
    for key, members in groups.items():
        part = _drive_group([own[w] for w in members], [drives[w] for w in members], top, samples, sample_s, key.threads)
        for name in ("poses", "com", "com_velocity", "axle_velocity", "wheel_speed"):
            out[name][:, members] = part[name]
        out["failed"][members] = part["failed"]
    return out


def _drive_group(physics: list[PhysicsConfig], drives: list[tuple[Drive, Drive]], game: GameConfig, samples: int,
                 sample_s: float, threads: int) -> dict:
    """The worlds of one step (`physics`: each world's options, one timestep) in one persistent batch."""
    from mujoco import batch as mujoco_batch
    variants: dict[PhysicsConfig, mujoco.MjModel] = {}
    for options in physics:
        if options not in variants:
            variants[options] = compile_model(options, game)
    base = variants[physics[0]]
    cars = [CarIndex(base, role) for role in ROLES]
    offsets = np.array([_com_offset(base, car) for car in cars])            # (2, 2)
    worlds = mujoco_batch.Batch(base, nsim=len(drives), nthread=threads or 0, persistent=True)
    worlds.set_models([variants[options] for options in physics])
    qpos, qvel, ctrl = (worlds.bind(name) for name in ("qpos", "qvel", "ctrl"))
    worlds.reset(stage=mujoco.mjtStage.mjSTAGE_NONE.value)
    for w, pair in enumerate(drives):
        for car, drive, (x, y) in zip(cars, pair, STARTS):
            car.write_pose(qpos[w], qvel[w], x, y, 0.0, drive.speed, drive.steer)
            left, right = car.wheel_angles(drive.steer)
            ctrl[w, car.actuator_steer[0]], ctrl[w, car.actuator_steer[1]] = left, right
            ctrl[w, car.actuator_drive] = drive.speed
    worlds.forward()
    timestep = float(base.opt.timestep)
    per_sample = int(round(sample_s / timestep))
    if abs(per_sample * timestep - sample_s) > 1e-9 * sample_s:
        raise ConfigError(f"physics.timestep = {timestep:g} s must divide the sampling interval {sample_s:g} s")
    columns = np.array([[car.qpos_root + k for k in range(7)] for car in cars])
    poses = np.empty((samples, len(drives), 2, 3))
    omega = np.empty((samples, len(drives), 2))
    linear = np.empty((samples, len(drives), 2, 2))
    wheels = np.empty((samples, len(drives), 2))
    drive_velocity = worlds.bind("actuator_velocity")
    before = np.array(worlds.warning)[:, :, 1].sum(axis=1)
    for s in range(samples):
        worlds.step(nstep=per_sample, stage=mujoco.mjtStage.mjSTAGE_VEL.value)
        root = np.asarray(qpos)[:, columns]                                     # (worlds, 2, 7)
        w_, x_, y_, z_ = root[..., 3], root[..., 4], root[..., 5], root[..., 6]
        poses[s, ..., 0] = root[..., 0] + CHASSIS_HEIGHT * 2 * (x_ * z_ + w_ * y_)
        poses[s, ..., 1] = root[..., 1] + CHASSIS_HEIGHT * 2 * (y_ * z_ - w_ * x_)
        poses[s, ..., 2] = np.arctan2(2 * (x_ * y_ + w_ * z_), 1 - 2 * (y_ * y_ + z_ * z_))
        v = np.asarray(qvel)
        velocity = np.asarray(drive_velocity)
        for r, car in enumerate(cars):
            linear[s, :, r] = v[:, car.qvel_root: car.qvel_root + 2]          # the free body's world velocity
            omega[s, :, r] = v[:, car.qvel_root + 5]                             # yaw rate (body z ~ world z)
            wheels[s, :, r] = velocity[:, car.actuator_drive]
    failed = (np.array(worlds.warning)[:, :, 1].sum(axis=1) != before) | ~np.isfinite(poses).all(axis=(0, 2, 3))
    heading = poses[..., 2]
    cos, sin = np.cos(heading), np.sin(heading)
    ox, oy = offsets[None, None, :, 0], offsets[None, None, :, 1]
    rx, ry = cos * ox - sin * oy, sin * ox + cos * oy
    com = np.stack([poses[..., 0] + rx, poses[..., 1] + ry], axis=-1)
    # the centre of mass's velocity: the reference point's plus omega x (R(theta) offset), in the plane
    com_velocity = np.stack([linear[..., 0] - omega * ry, linear[..., 1] + omega * rx], axis=-1)
    return {"poses": poses, "com": com, "com_velocity": com_velocity, "axle_velocity": linear, "wheel_speed": wheels,
            "failed": failed}


def _circle(xy: np.ndarray) -> tuple[float, float]:
    """(radius, rms distance of the points from that circle) of the least-squares circle through xy."""
    cx, cy, radius = fitted_circle(xy)
    return radius, float(np.sqrt(np.mean((np.hypot(xy[:, 0] - cx, xy[:, 1] - cy) - radius) ** 2)))


def summarise(track: dict, world: int, robot: int, drive: Drive, wheelbase: float, window_s: float = WINDOW_S) -> dict:
    """The steady state of one car of one world of :func:`drive_worlds`' track, and its class."""
    sample_s = track["sample_s"]
    timestep = None if track["refused"][world] else float(track["timestep"][world])
    n = max(8, int(round(window_s / sample_s)))
    entry = {"role": drive.role, "friction": drive.friction, "speed_command": drive.speed, "steer": drive.steer,
             "force_limit": drive.force_limit, "radius_ideal_m": wheelbase / math.tan(drive.steer), "timestep": timestep,
             "lateral_demand_over_mu_g": drive.speed ** 2 * math.tan(drive.steer) / (wheelbase * drive.friction * G)}
    empty = dict.fromkeys(("radius_m", "speed_m_s", "com_radius_m", "com_speed_m_s", "slip_deg", "wheel_speed_m_s",
                           "lateral_accel_m_s2", "coulomb_ratio", "spread", "residual"))
    if track["failed"][world]:
        return {**entry, **empty, "class": "refused" if track["refused"][world] else "failed"}
    ref = track["poses"][-n:, world, robot, :2]
    com = track["com"][-n:, world, robot]
    heading = track["poses"][-n:, world, robot, 2]
    axle = track["axle_velocity"][-n:, world, robot]
    com_velocity = track["com_velocity"][-n:, world, robot]
    radius, residual = _circle(ref)
    com_radius, com_residual = _circle(com)
    speeds = np.linalg.norm(axle, axis=1)
    slip = np.degrees(np.abs(np.angle(np.exp(1j * (np.arctan2(axle[:, 1], axle[:, 0]) - heading)))))
    halves = [(_circle(ref[part])[0], float(speeds[part].mean())) for part in np.array_split(np.arange(n), 2)]
    spread = max(abs(halves[0][0] - halves[1][0]) / max(radius, 1e-9),
                 abs(halves[0][1] - halves[1][1]) / max(float(speeds.mean()), 1e-9))
    com_speed = float(np.linalg.norm(com_velocity, axis=1).mean())
    lateral = com_speed ** 2 / com_radius if com_radius > 0 else math.inf
    entry.update(radius_m=radius, speed_m_s=float(speeds.mean()), com_radius_m=com_radius, com_speed_m_s=com_speed,
                 slip_deg=float(slip.mean()), wheel_speed_m_s=float(np.abs(track["wheel_speed"][-n:, world, robot]).mean()),
                 lateral_accel_m_s2=lateral, coulomb_ratio=lateral / (drive.friction * G), spread=float(spread),
                 residual=float(max(residual / max(radius, 1e-9), com_residual / max(com_radius, 1e-9))))
    entry["class"] = classify(entry)
    return entry


def point_label(point: dict) -> str:
    """A steady state's drive in words: "pursuer, μ = 0.4, 4 m/s, u = 0.5, unlimited drive"."""
    force = "unlimited drive" if point["force_limit"] is None else f"drive ≤ {point['force_limit']:g} N"
    return f"{point['role']}, μ = {point['friction']:g}, {point['speed_command']:g} m/s, u = {point['steer']:g}, {force}"


def classify(entry: dict) -> str:
    """grip, drift, spin-out or unsteady (see the module's docstring) from :func:`summarise`'s measures."""
    if entry["spread"] > STEADY_SPREAD:
        return "unsteady"
    if entry["slip_deg"] > SPIN_SLIP_DEG and entry["wheel_speed_m_s"] > SPIN_WHEEL_RATIO * entry["speed_m_s"]:
        return "spin-out"          # a doughnut's centre wanders: its points need not lie on one circle
    if entry["residual"] > STEADY_RESIDUAL:
        return "unsteady"
    if (abs(entry["radius_m"] / entry["radius_ideal_m"] - 1) <= GRIP_TOLERANCE
            and abs(entry["speed_m_s"] / entry["speed_command"] - 1) <= GRIP_TOLERANCE):
        return "grip"
    return "drift"


def steady_states(physics: PhysicsConfig | dict | None, drives: list[tuple[Drive, Drive]], *, game: GameConfig | None = None,
                  duration_s: float = DURATION_S, window_s: float = WINDOW_S) -> list[dict]:
    """The steady state (:func:`summarise`) of every drive: a flat list, pursuer and evader of each world in turn.
    Each world steps as a run of a game at its two speeds on `physics` would (``physics.sliding``); the
    wheelbases come from `game` (default: the paper's)."""
    game = game or GameConfig()
    if not window_s < duration_s:
        raise ConfigError(f"window_s = {window_s!r} must be shorter than duration_s = {duration_s!r}")
    track = drive_worlds(physics, drives, game=game, duration_s=duration_s)
    return [summarise(track, w, r, drive, game.wheelbases[r], window_s)
            for w, pair in enumerate(drives) for r, drive in enumerate(pair)]


GRID = {"friction": (1.2, 0.8, 0.4, 0.2, 0.1), "speed_scale": (1, 2, 3, 4), "steer": (0.3, 0.5, "full lock"),
        "force_limit": (None, 5.0)}


def grid_drives(game: GameConfig | None = None, grid: dict | None = None) -> tuple[list[tuple[Drive, Drive]], list[tuple[bool, bool]]]:
    """The worlds of the grid (each a pursuer and an evader drive at the same friction, speed scale, steering
    and force limit; a steering above a car's limit is its full lock) and, per world, which of its two drives
    to report (each drive once: the pursuer's full lock is its 0.5 rad at the paper's limits)."""
    game = game or GameConfig()
    grid = {**GRID, **(grid or {})}
    worlds, report, seen = [], [], set()
    for friction in grid["friction"]:
        for scale in grid["speed_scale"]:
            for steer in grid["steer"]:
                for force in grid["force_limit"]:
                    pair, keep = [], []
                    for r, role in enumerate(ROLES):
                        u = game.steer_limits[r] if steer == "full lock" else min(float(steer), game.steer_limits[r])
                        drive = Drive(role, float(friction), game.speeds[r] * scale, u, force)
                        pair.append(drive)
                        keep.append(drive not in seen)
                        seen.add(drive)
                    worlds.append(tuple(pair))
                    report.append(tuple(keep))
    return worlds, report


def grid_steady_states(physics: PhysicsConfig | dict | None, *, game: GameConfig | None = None, grid: dict | None = None,
                       duration_s: float = DURATION_S, window_s: float = WINDOW_S) -> list[dict]:
    """The steady state of every drive of the grid (:func:`grid_drives`), each reported once, with its
    speed scale and steering label ("steer_label": 0.3, 0.5 or "full lock")."""
    game = game or GameConfig()
    grid = {**GRID, **(grid or {})}
    worlds, report = grid_drives(game, grid)
    track = drive_worlds(physics, worlds, game=game, duration_s=duration_s)
    out = []
    for w, (pair, keep) in enumerate(zip(worlds, report)):
        for r, drive in enumerate(pair):
            if keep[r]:
                point = summarise(track, w, r, drive, game.wheelbases[r], window_s)
                point["speed_scale"] = drive.speed / game.speeds[r]
                out.append(point)
    return out
