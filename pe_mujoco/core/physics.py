"""Physics mode: MuJoCo worlds of two cars, advanced one control period at a time.

Each period the steering angles (rate-limited if ``physics.steer_rate_limit`` is set) become
Ackermann wheel targets, each car's drive servo holds its paper speed, and the worlds still in
play are stepped `substeps` times, recording each world's qpos after every substep. The
reference points follow from qpos exactly, so capture is checked on every substep and between
them, as in kinematic mode.

Two simulators share that logic:

* :class:`PhysicsSimulator`: B worlds of one ``mujoco.batch.Batch`` on its thread pool (the
  learners' populations);
* :class:`SingleWorldSimulator`: one world stepping a given ``MjModel``/``MjData`` in place (the
  dm_control task's ``env.physics``, so what a user edits there acts on the next step), bit for
  bit as a batch world, with as little Python as can be between its substeps.

Both take the model compiled by :func:`pe_mujoco.core.scene.compile_model` from the game and
physics options, or a user's own ``MjModel`` of the same scene. Both pickle and deep-copy: a
copy rebuilds its MuJoCo worlds from the saved model and state and steps exactly like the original.

``poses (B, 2, 3)``: (game, robot [pursuer, evader], x/y/theta) of the reference points.
"""
from __future__ import annotations

import dataclasses
import math
import os
import time
import warnings

import numpy as np
from numba import njit

from .config import ConfigError, GameConfig, PhysicsConfig
from .geometry import first_hit_along
from .scene import CHASSIS_HEIGHT, CarIndex, ackermann_angles, compile_model, mujoco, physics_as_run

BATCH_STATE = mujoco.mjtState.mjSTATE_INTEGRATION      # what a mujoco.batch row holds
ROLES = ("pursuer", "evader")


class StepCount:
    """MuJoCo's work in this process, for a benchmark to read before and after a run (see
    :func:`pe_mujoco.study.bench.speed.physics_pipeline_time`): the steps of one world stepped by a
    SingleWorldSimulator (`single`, sequential, one core) and of the worlds of PhysicsSimulator
    batches (`batched`, on their thread pool), and the wall seconds spent in those calls
    (`single_s`: the substep loop of `mj_step` calls; `batched_s`: ``mujoco.batch``'s rollouts)."""

    single = 0
    batched = 0
    single_s = 0.0
    batched_s = 0.0

    @classmethod
    def now(cls) -> dict:
        return {"single": cls.single, "batched": cls.batched, "single_s": cls.single_s, "batched_s": cls.batched_s}

    @classmethod
    def since(cls, before: dict) -> dict:
        return {key: value - before[key] for key, value in cls.now().items()}


class _CarWorlds:
    """What both simulators share: the model's cars, the steering ramp, poses and capture."""

    mode = "physics"

    def _setup(self, config: GameConfig, batch_size: int, physics, model) -> None:
        physics = PhysicsConfig.coerce(physics)
        self.config = config
        self.physics = physics
        self.batch_size = batch_size
        self.speeds = config.speeds
        self.model = model if model is not None else compile_model(physics_as_run(physics, config), config)
        self._index_model()
        self.poses = np.zeros((batch_size, 2, 3))
        self.failed = np.zeros(batch_size, dtype=bool)
        self.steer_now = np.zeros((batch_size, 2))         # the steering u the servos are ramping through
        self._fraction = np.empty(batch_size)

    def _index_model(self) -> None:
        model = self.model
        self.cars = [CarIndex(model, role) for role in ROLES]
        self._root_columns = np.array([[car.qpos_root + k for k in range(7)] for car in self.cars])
        self._roots = np.array([car.qpos_root for car in self.cars], dtype=np.intp)   # each free joint's qpos address
        cars = self.cars
        # ctrl columns in the order of the kernels' servo targets: left (pursuer, evader), right (pursuer, evader), drive
        self._ctrl_columns = np.array([cars[0].actuator_steer[0], cars[1].actuator_steer[0],
                                       cars[0].actuator_steer[1], cars[1].actuator_steer[1],
                                       cars[0].actuator_drive, cars[1].actuator_drive], dtype=np.intp)
        self._geometry = np.array([[car.wheelbase, car.track] for car in cars])
        self._speeds = np.array(self.speeds, dtype=float)
        self.collide_cars = any(model.sensor(i).name == "cars_touch" for i in range(model.nsensor))
        self.touch_sensor = int(model.sensor_adr[model.sensor("cars_touch").id]) if self.collide_cars else None
        self.timestep = float(model.opt.timestep)
        self.substeps = dataclasses.replace(self.physics, timestep=self.timestep).substeps(self.config.control_period)
        self._check_drive(model)

    def _check_drive(self, model) -> None:
        """Refuse a speed the drive cannot hold (never clip it silently)."""
        for role, car, speed in zip(ROLES, self.cars, self.speeds):
            low, high = model.actuator_ctrlrange[car.actuator_drive]
            if model.actuator_ctrllimited[car.actuator_drive] and not (low <= speed <= high):
                raise ConfigError(f"game.{role}_speed = {speed:g} m/s is outside the drive servo's ctrlrange "
                                  f"[{low:g}, {high:g}] m/s of this model: the drive cannot command it")
            if model.actuator_forcelimited[car.actuator_drive]:
                force = float(model.actuator_forcerange[car.actuator_drive, 1])
                # rolling losses at speed v: each spin joint's damping d gives d * (v / r) / r at the ground
                damping = float(sum(model.dof_damping[dof] for dof in car.qvel_spin))
                needed = damping * speed / car.wheel_radius ** 2
                if force <= needed:
                    raise ConfigError(f"physics.drive_force_limit = {force:g} N cannot hold game.{role}_speed = "
                                      f"{speed:g} m/s against the wheels' rolling damping ({needed:.3g} N)")

    def _steering_ramp(self, steering: np.ndarray, rows: np.ndarray) -> np.ndarray | None:
        """(n, 2, substeps) the steering u on each substep of rows, or None without a rate limit."""
        rate = self.physics.steer_rate_limit
        if rate is None:
            self.steer_now[rows] = steering[rows]
            return None
        # each substep holds the continuous ramp's value at its midpoint (its mean over the substep)
        reach = rate * self.timestep * (np.arange(1, self.substeps + 1) - 0.5)
        now = self.steer_now[rows]
        change = steering[rows] - now
        ramp = now[:, :, None] + np.clip(change[:, :, None], -reach, reach)
        self.steer_now[rows] = now + np.clip(change, -rate * self.timestep * self.substeps,
                                             rate * self.timestep * self.substeps)
        return ramp

    def _write_controls(self, ctrl: np.ndarray, steering: np.ndarray) -> None:
        """ctrl (..., nu) from steering (..., 2)."""
        for r, car in enumerate(self.cars):
            left, right = car.wheel_angles(steering[..., r])
            ctrl[..., car.actuator_steer[0]] = left
            ctrl[..., car.actuator_steer[1]] = right
            ctrl[..., car.actuator_drive] = self.speeds[r]

    def servo_targets(self, steering: np.ndarray, ctrl: np.ndarray) -> np.ndarray:
        """(steps, substeps, nu) the servo targets this simulator writes on each substep when one
        world, from rest (no steering yet), is given `steering` (steps, 2) period by period; `ctrl`
        (nu,) fills the columns it does not write. Its own ramp state is left as it was."""
        saved = self.steer_now
        self.steer_now = np.zeros((1, 2))
        try:
            steps, rows = len(steering), np.zeros(1, dtype=np.intp)
            out = np.repeat(np.repeat(np.asarray(ctrl, dtype=float)[None, None], steps, axis=0), self.substeps, axis=1)
            for k in range(steps):
                ramp = self._steering_ramp(steering[k][None], rows)
                held = np.broadcast_to(steering[k], (self.substeps, 2)) if ramp is None else ramp[0].T
                self._write_controls(out[k], held)
            return out
        finally:
            self.steer_now = saved

    def _poses_from_qpos(self, qpos: np.ndarray) -> np.ndarray:
        """(..., 2, 3) reference-point poses from qpos (..., nq): the site sits at (0, 0, CHASSIS_HEIGHT)
        in the free body's frame, so it follows from the free joint's position and quaternion exactly."""
        root = qpos[..., self._root_columns]                                    # (..., 2, 7): x y z w qx qy qz
        w, x, y, z = root[..., 3], root[..., 4], root[..., 5], root[..., 6]
        out = np.empty(qpos.shape[:-1] + (2, 3))
        out[..., 0] = root[..., 0] + CHASSIS_HEIGHT * 2 * (x * z + w * y)
        out[..., 1] = root[..., 1] + CHASSIS_HEIGHT * 2 * (y * z - w * x)
        out[..., 2] = np.arctan2(2 * (x * y + w * z), 1 - 2 * (y * y + z * z))          # the body x axis
        return out

    def _lateral_slip(self, qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
        """(..., 2) sideways speed [m/s] of each car's reference point (the rear axle centre, which
        eq. (1) never lets move sideways): the free body's world velocity across its heading."""
        heading = self._poses_from_qpos(qpos)[..., 2]
        out = np.empty(qpos.shape[:-1] + (2,))
        for r, car in enumerate(self.cars):
            vx, vy = qvel[..., car.qvel_root], qvel[..., car.qvel_root + 1]
            out[..., r] = -np.sin(heading[..., r]) * vx + np.cos(heading[..., r]) * vy
        return out

    def _finish(self, rows, start, track, diverged, sensordata) -> tuple[np.ndarray, np.ndarray]:
        """Poses and capture fractions of rows from their substep track (n, substeps, 2, 3); `diverged`
        (n,): worlds MuJoCo stopped or warned about, or whose track is not all finite."""
        if diverged.any():
            warnings.warn(f"physics diverged in {int(diverged.sum())} game(s); they end as failures", RuntimeWarning,
                          stacklevel=3)
            self.failed[rows[diverged]] = True
        finite = ~diverged
        self.poses[rows[finite]] = track[finite, -1]
        relative = np.concatenate([start[:, None, 1, :2] - start[:, None, 0, :2],
                                   track[:, :, 1, :2] - track[:, :, 0, :2]], axis=1)   # (n, substeps + 1, 2)
        fraction = np.empty(rows.size)
        if not finite.all():
            relative = np.nan_to_num(relative, nan=1e9)
        first_hit_along(relative, self.config.capture_radius, finite, fraction)
        if self.touch_sensor is not None:                                       # car-car contact also captures
            touching = sensordata[:, :, self.touch_sensor] > 0                 # row k: k substeps into the period
            first_touch = np.where(touching.any(axis=1), touching.argmax(axis=1) / self.substeps, np.inf)
            fraction = np.where(finite & np.isfinite(first_touch),
                                np.where(fraction >= 0, np.minimum(fraction, first_touch), first_touch), fraction)
        self._fraction[rows] = fraction
        return self.poses, self._fraction


class PhysicsSimulator(_CarWorlds):
    """B worlds of one mujoco.batch.Batch. `model`: a compiled scene to use (e.g. one a user
    edited); by default it is compiled from `config` (wheelbases, speeds) and `physics`."""

    def __init__(self, config: GameConfig, batch_size: int, physics: PhysicsConfig | dict | None = None, *,
                 model: mujoco.MjModel | None = None):
        self._setup(config, batch_size, physics, model)
        self.threads = self.physics.threads or min(os.cpu_count() or 1, max(1, batch_size))
        self._build()

    def _build(self) -> None:
        from mujoco import batch as mujoco_batch
        self.worlds = mujoco_batch.Batch(self.model, nsim=self.batch_size, nthread=self.threads)
        self._qpos, self._qvel, self._ctrl = (self.worlds.bind(name) for name in ("qpos", "qvel", "ctrl"))
        self._ctrl_targets = np.array(self._ctrl)                              # C-contiguous scratch of ctrl's shape
        self._record = ("qpos", "sensordata") if self.touch_sensor is not None else ("qpos",)

    # -- copies: the Batch is rebuilt from the model and each world's integration state ------------
    def __getstate__(self) -> dict:
        state = {k: v for k, v in self.__dict__.items() if k not in ("worlds", "_qpos", "_qvel", "_ctrl", "_ctrl_targets")}
        state["_world_state"] = None if self.worlds is None else np.array(self.worlds.state)
        return state

    def __setstate__(self, state: dict) -> None:
        world_state = state.pop("_world_state")
        self.__dict__.update(state)
        if world_state is None:
            self.worlds = None
            return
        self._build()
        self.worlds.state[:] = world_state
        self.worlds.forward()

    @property
    def state(self) -> np.ndarray:
        """(B, nstate) each world's mjSTATE_INTEGRATION row (a live view)."""
        return self.worlds.state

    def lateral_slip(self) -> np.ndarray:
        """(B, 2) each car's sideways speed at its reference point now (0 in the ideal model)."""
        return self._lateral_slip(np.asarray(self._qpos), np.asarray(self._qvel))

    # -- state -------------------------------------------------------------------------------
    def set_poses(self, poses: np.ndarray) -> None:
        self.worlds.reset(stage=mujoco.mjtStage.mjSTAGE_NONE.value)
        for b in range(self.batch_size):
            for car, pose, speed in zip(self.cars, poses[b], self.speeds):
                car.write_pose(self._qpos[b], self._qvel[b], pose[0], pose[1], pose[2], speed, 0.0)
        self.worlds.forward()
        self.poses[:] = poses
        self.failed[:] = False
        self.steer_now[:] = 0.0

    def set_poses_at(self, rows: np.ndarray, poses: np.ndarray) -> None:
        """Start the worlds `rows` (n,) anew at poses (n, 2, 3), as :meth:`set_poses` starts every
        world; the other worlds are not touched."""
        rows = np.asarray(rows, dtype=np.intp)
        self.worlds.reset(ids=rows, stage=mujoco.mjtStage.mjSTAGE_NONE.value)
        qpos, qvel = self._qpos, self._qvel
        for row, pose in zip(rows.tolist(), poses):
            for car, car_pose, speed in zip(self.cars, pose, self.speeds):
                car.write_pose(qpos[row], qvel[row], car_pose[0], car_pose[1], car_pose[2], speed, 0.0)
        self.worlds.forward(ids=rows)
        self.poses[rows] = poses
        self.failed[rows] = False
        self.steer_now[rows] = 0.0

    # -- one control period -------------------------------------------------------------------
    def advance(self, steering: np.ndarray, active: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """steering (B, 2) held for one period; returns poses (B, 2, 3) and capture fraction (B,), -1 = none."""
        from mujoco.batch import SimulationError
        self._fraction[:] = -1.0
        rows = np.flatnonzero(active)                     # finished games cost nothing
        if rows.size == 0:
            return self.poses, self._fraction
        ids = None if rows.size == self.batch_size else rows
        ramp = self._steering_ramp(steering, rows)
        control = None
        if ramp is None and LIBM_IS_NUMPY:                # the servo targets in scalar arithmetic, bit for bit numpy's
            targets = self._ctrl_targets                   # (B, nu) C-contiguous: the kernel compiles for one layout
            targets[:] = self._ctrl
            _batch_servo_targets(np.ascontiguousarray(steering, dtype=np.float64), self._geometry, self._speeds,
                                 self._ctrl_columns, targets)
            self._ctrl[:] = targets
        elif ramp is None:
            self._write_controls(self._ctrl, steering)
        else:                                             # a new servo target on every substep
            control = np.repeat(np.asarray(self._ctrl)[rows][:, None, :], self.substeps, axis=1)
            self._write_controls(control, ramp.transpose(0, 2, 1))
        warnings_before = self.worlds.warning[rows, :, 1].sum(axis=1)        # mjWarningStat.number per world
        start = self.poses[rows].copy()
        records = {"qpos": np.empty((rows.size, self.substeps, self.model.nq))}
        if self.touch_sensor is not None:
            records["sensordata"] = np.empty((rows.size, self.substeps, self.model.nsensordata))
        raised = np.zeros(rows.size, dtype=bool)
        started = time.perf_counter()
        try:
            if control is None:
                self.worlds.rollout(self.substeps, record=self._record, ids=ids, out=records)
            else:
                self.worlds.rollout(self.substeps, control=control, control_spec=mujoco.mjtState.mjSTATE_CTRL.value,
                                    record=self._record, ids=ids, out=records)
        except SimulationError as error:              # those worlds kept their state; the others ran
            raised = np.isin(rows, error.ids)
        StepCount.batched += rows.size * self.substeps
        StepCount.batched_s += time.perf_counter() - started
        # (n, substeps, 2, 3) the poses after each substep, and which worlds' are all finite
        if LIBM_IS_NUMPY:
            track, finite = np.empty((rows.size, self.substeps, 2, 3)), np.empty(rows.size, dtype=np.bool_)
            _track_poses(records["qpos"], self._roots, track, finite)
        else:                                               # the heading through numpy's arctan2 (see LIBM_IS_NUMPY)
            track = self._poses_from_qpos(records["qpos"])
            finite = np.isfinite(track).all(axis=(1, 2, 3))
        # MuJoCo warns (and the batch stops the world) when its state blows up
        diverged = raised | (self.worlds.warning[rows, :, 1].sum(axis=1) > warnings_before)
        return self._finish(rows, start, track, diverged | ~finite, records.get("sensordata"))

    def close(self) -> None:
        self.worlds = None


@njit(cache=True)
def _scalar_functions(u, v, out):
    """tan(u), atan(v) and atan2(u, v) element by element in a kernel's scalar arithmetic, into out (3, n)."""
    for i in range(u.shape[0]):
        out[0, i] = math.tan(u[i])
        out[1, i] = math.atan(v[i])
        out[2, i] = math.atan2(u[i], v[i])


def _libm_is_numpy() -> bool:
    """Whether numpy's float64 tan, arctan and arctan2 return what the compiled kernels' scalar
    math does here (checked on a sample; numpy builds with SIMD versions of them, such as
    AVX-512's, differ in the last bit). Where they do, one world's servo targets and headings
    are computed in a kernel, bit for bit the batch's numpy; elsewhere through numpy."""
    rng = np.random.default_rng(20240614)
    u = rng.uniform(-1.6, 1.6, 512)
    # arctan's inputs include tan of a wheel angle (unbounded): sample far beyond [-3, 3] too
    v = np.concatenate([rng.uniform(-3.0, 3.0, 256), np.tan(rng.uniform(-1.5707, 1.5707, 256))])
    out = np.empty((3, u.size))
    _scalar_functions(u, v, out)
    return bool(np.array_equal(out[0], np.tan(u)) and np.array_equal(out[1], np.arctan(v))
                and np.array_equal(out[2], np.arctan2(u, v)))


LIBM_IS_NUMPY = _libm_is_numpy()


@njit(cache=True)
def _wheel_targets(steer, wheelbase, track_width):
    """(left, right) front-wheel angles of :func:`~pe_mujoco.core.scene.ackermann_angles` for one
    steering angle, operation for operation (numpy's own where LIBM_IS_NUMPY)."""
    tan_u = math.tan(steer)
    half = 0.5 * track_width * tan_u
    left = math.atan2(wheelbase * tan_u, wheelbase - half)
    right = math.atan2(wheelbase * tan_u, wheelbase + half)
    return math.atan(math.tan(left)), math.atan(math.tan(right))


@njit(cache=True)
def _batch_servo_targets(steering, geometry, speeds, columns, ctrl):
    """The batch's ctrl (B, nu) for steering (B, 2): in the columns of _ctrl_columns, each car's
    wheel angles (:func:`_wheel_targets`) and drive speed."""
    for b in range(steering.shape[0]):
        for r in range(2):
            ctrl[b, columns[r]], ctrl[b, columns[2 + r]] = _wheel_targets(steering[b, r], geometry[r, 0], geometry[r, 1])
            ctrl[b, columns[4 + r]] = speeds[r]


@njit(cache=True)
def _track_poses(qpos, roots, out, finite):
    """The batch's track: out (n, substeps, 2, 3) the reference points' poses from qpos (n,
    substeps, nq), :meth:`_CarWorlds._poses_from_qpos` term by term (the heading by the kernel's
    atan2: numpy's own where LIBM_IS_NUMPY); finite (n,) whether all of a world's are finite."""
    for i in range(qpos.shape[0]):
        ok = True
        for k in range(qpos.shape[1]):
            for r in range(2):
                c = roots[r]
                w, x, y, z = qpos[i, k, c + 3], qpos[i, k, c + 4], qpos[i, k, c + 5], qpos[i, k, c + 6]
                px = qpos[i, k, c] + CHASSIS_HEIGHT * 2 * (x * z + w * y)
                py = qpos[i, k, c + 1] + CHASSIS_HEIGHT * 2 * (y * z - w * x)
                heading = math.atan2(2 * (x * y + w * z), 1 - 2 * (y * y + z * z))
                out[i, k, r, 0], out[i, k, r, 1], out[i, k, r, 2] = px, py, heading
                if not (math.isfinite(px) and math.isfinite(py) and math.isfinite(heading)):
                    ok = False
        finite[i] = ok


@njit(cache=True)
def _start_period(steering, steer_now, geometry, speeds, columns, ctrl, qpos, track):
    """Hold steering (1, 2) (into steer_now (1, 2)) for a period: its servo targets into
    ctrl[columns], the wheel angles of :func:`~pe_mujoco.core.scene.ackermann_angles`,
    operation for operation (geometry (2, 2): each car's wheelbase and track), and the drive
    speeds; and qpos into track row 0."""
    for r in range(2):
        steer_now[0, r] = steering[0, r]
        ctrl[columns[r]], ctrl[columns[2 + r]] = _wheel_targets(steering[0, r], geometry[r, 0], geometry[r, 1])
        ctrl[columns[4 + r]] = speeds[r]
    for i in range(qpos.shape[0]):
        track[0, i] = qpos[i]


@njit(cache=True)
def _single_period(track, roots, radius, touch_track, touch, poses, scratch, headings):
    """Capture fraction of one world's period from its qpos track (substeps + 1, nq), row 0 the
    state at the period's start: -1.0 when not captured, -2.0 when a pose is not finite (the world
    diverged; poses are left as they are). Otherwise poses (2, 3) become the reference points'
    poses after the period: x and y, and the heading when `headings` (else the caller takes it
    through numpy from scratch[:4], each robot's atan2 numerator and denominator). `touch` >= 0:
    the sensordata column of the cars' contact sensor in touch_track (substeps, nsensordata),
    which captures too. scratch: (2 (substeps + 1) + 9,) floats of workspace (the caller allocates it so).

    The arithmetic is :meth:`_CarWorlds._poses_from_qpos` and :meth:`_CarWorlds._finish` for one
    world, term by term (so the poses are bit for bit the batch's), and the capture check is
    :func:`~pe_mujoco.core.geometry.first_hit_along` itself."""
    substeps = track.shape[0] - 1
    quarter = scratch[0:4]
    xy = scratch[4:8]
    fraction = scratch[8:9]
    relative = scratch[9:9 + 2 * (substeps + 1)].reshape((1, substeps + 1, 2))
    finite = True
    for k in range(substeps + 1):
        for r in range(2):
            c = roots[r]
            w, x, y, z = track[k, c + 3], track[k, c + 4], track[k, c + 5], track[k, c + 6]
            px = track[k, c] + CHASSIS_HEIGHT * 2 * (x * z + w * y)
            py = track[k, c + 1] + CHASSIS_HEIGHT * 2 * (y * z - w * x)
            numerator = 2 * (x * y + w * z)
            denominator = 1 - 2 * (y * y + z * z)
            # the heading atan2(numerator, denominator) is finite unless one of them is NaN
            if k > 0 and not (math.isfinite(px) and math.isfinite(py) and not math.isnan(numerator)
                              and not math.isnan(denominator)):
                finite = False
            xy[2 * r], xy[2 * r + 1] = px, py
            quarter[2 * r], quarter[2 * r + 1] = numerator, denominator
        relative[0, k, 0] = xy[2] - xy[0]
        relative[0, k, 1] = xy[3] - xy[1]
    if not finite:
        return -2.0
    first_hit_along(relative, radius, _ONE_ACTIVE, fraction)
    hit = fraction[0]
    if touch >= 0:                                       # car-car contact also captures
        for k in range(substeps):                        # row k: k substeps into the period
            if touch_track[k, touch] > 0:
                first_touch = k / substeps
                hit = min(hit, first_touch) if hit >= 0 else first_touch
                break
    for r in range(2):
        poses[r, 0], poses[r, 1] = xy[2 * r], xy[2 * r + 1]
        if headings:
            poses[r, 2] = math.atan2(quarter[2 * r], quarter[2 * r + 1])      # the body x axis
    return hit


_ONE_ACTIVE = np.ones(1, dtype=np.bool_)        # first_hit_along's `active` for one world (read only)


class SingleWorldSimulator(_CarWorlds):
    """One game stepping `data` of `model` in place: whatever is changed in them (geom_friction,
    body_mass, actuator gains, data.xfrc_applied, the state itself) acts from the first substep
    of the next period (each substep is a whole ``mj_step``). With `consistent` (the dm_control
    task's, set by :meth:`bind`) the data is left after a period as dm_control's ``Physics.step``
    leaves it (``mj_step1`` on the new state): positions, velocities, contacts and the position
    and velocity sensors are the new state's, forces and accelerations those of the period's last
    substep (``mj_forward`` gives the state's own). Without it (a training game, whose data nobody
    else reads) that ``mj_step1`` is skipped: the state (qpos, qvel, ...) is the same, bit for
    bit, and the derived quantities stay those of the last substep's start (as in a batch world;
    so are its checks: a state gone huge but finite in the last substep is caught by the next
    period's ``mj_step``, one period later than the dm task's world catches it). Any
    MuJoCo warning in a period (a blow-up, after which MuJoCo resets the data and the period runs
    on from there, or any other) makes the world diverged: the game ends as a failure.

    `model`/`data` default to a fresh compile of the scene and a new MjData; :meth:`bind` moves the
    simulator onto another model and data of the same scene (the dm_control task binds it to
    its `Physics`).

    A period is the batch's, step for step (``mj_step`` per substep, the same servo targets, the
    same poses and capture check, bit for bit), with the per-period Python held to a minimum: the
    views of `data` and the substep track are held, and the poses and capture fraction come from
    one compiled kernel (:func:`_single_period`).
    """

    def __init__(self, config: GameConfig, physics: PhysicsConfig | dict | None = None, *,
                 model: mujoco.MjModel | None = None, data: mujoco.MjData | None = None, consistent: bool = True):
        self._setup(config, 1, physics, model)
        self.data = data if data is not None else mujoco.MjData(self.model)
        self.threads = 1
        self.consistent = bool(consistent)       # leave the data position-consistent after a period (mj_step1)
        self._hold_data()

    consistent = True          # (a copy pickled before the attribute existed left its data consistent)

    # -- what is held: the model's layout and the data's views ---------------------------------------
    _HELD = ("_warning_numbers", "_qpos", "_ctrl", "_sensordata", "_opt")

    def _index_model(self) -> None:
        super()._index_model()
        model = self.model
        self._opt = model.opt                              # held: model.opt builds a new wrapper each time
        self._ctrl_values = np.empty(6)
        self._ctrl_values[4:] = self.speeds
        self._wheelbases = np.array([car.wheelbase for car in self.cars])
        self._tracks = np.array([car.track for car in self.cars])
        self._held_steering = None                         # the steering whose servo targets _ctrl_values hold
        self._unlimited_steering = self.physics.steer_rate_limit is None
        self._track = np.empty((self.substeps + 1, model.nq))
        self._touch_track = np.empty((self.substeps, model.nsensordata)) if self.touch_sensor is not None else np.empty((1, 1))
        self._scratch = np.empty(2 * (self.substeps + 1) + 9)

    def _hold_data(self) -> None:
        data = self.data
        self._warning_numbers = data.warning.number      # a live view of every mjWarningStat.number
        self._qpos, self._ctrl, self._sensordata = data.qpos, data.ctrl, data.sensordata
        self._opt = self.model.opt

    def __getstate__(self) -> dict:
        return {k: v for k, v in self.__dict__.items() if k not in self._HELD}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._hold_data()

    def bind(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """Step `data` of `model` from now on (the same scene: both cars named as this one's),
        leaving it position-consistent after each period (others read it: `consistent`)."""
        self.consistent = True
        if model is not self.model:
            self.model = model
            self._index_model()
        self.data = data
        self._hold_data()

    @property
    def state(self) -> np.ndarray:
        """(1, nstate) this world's mjSTATE_INTEGRATION row, as PhysicsSimulator.state has it (a copy:
        the live state is `data` itself)."""
        state = np.empty((1, mujoco.mj_stateSize(self.model, BATCH_STATE)))
        mujoco.mj_getState(self.model, self.data, state[0], BATCH_STATE)
        return state

    def lateral_slip(self) -> np.ndarray:
        """(1, 2) each car's sideways speed at its reference point now (0 in the ideal model)."""
        return self._lateral_slip(self.data.qpos[None], self.data.qvel[None])

    def _retime_if_edited(self) -> None:
        if self._opt.timestep != self.timestep:      # the user changed model.opt.timestep
            self._index_model()

    def _servo_targets(self, steering: np.ndarray) -> np.ndarray:
        """(..., 6) ctrl values of the columns _ctrl_columns for steering (..., 2): the wheel
        angles of :meth:`CarIndex.wheel_angles`, element for element, and the drive speeds."""
        out = np.empty(steering.shape[:-1] + (6,))
        left, right = ackermann_angles(steering, self._wheelbases, self._tracks)
        out[..., 0:2], out[..., 2:4], out[..., 4:6] = left, right, self.speeds
        return out

    def set_poses(self, poses: np.ndarray) -> None:
        model, data = self.model, self.data
        self._retime_if_edited()
        mujoco.mj_resetData(model, data)
        for car, pose, speed in zip(self.cars, poses[0], self.speeds):
            car.write_pose(data.qpos, data.qvel, pose[0], pose[1], pose[2], speed, 0.0)
        self._write_controls(data.ctrl, np.zeros(2))
        mujoco.mj_forward(model, data)
        self.poses[:] = poses
        self.failed[:] = False
        self.steer_now[:] = 0.0

    def advance(self, steering: np.ndarray, active: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """steering (1, 2) held for one period; returns poses (1, 2, 3) and capture fraction (1,), -1 = none."""
        fraction = self._fraction
        if not active[0]:
            fraction[0] = -1.0
            return self.poses, fraction
        model, data = self.model, self.data
        if self._opt.timestep != self.timestep:            # the user changed model.opt.timestep
            self._index_model()
        ctrl, columns = self._ctrl, self._ctrl_columns
        track, qpos = self._track, self._qpos
        targets = None
        if self._unlimited_steering:
            if LIBM_IS_NUMPY:                              # the servo targets in scalar arithmetic, bit for bit numpy's
                steering = np.ascontiguousarray(steering, dtype=np.float64)     # (1, 2): one layout, one compile
                _start_period(steering, self.steer_now, self._geometry, self._speeds, columns, ctrl, qpos, track)
            else:
                now = self.steer_now[0]
                now[:] = steering[0]
                key = now.tobytes()                        # exact, signed zeros included
                if key != self._held_steering:
                    self._ctrl_values[:] = self._servo_targets(now)
                    self._held_steering = key
                ctrl[columns] = self._ctrl_values
                track[0] = qpos
        else:                                              # a new servo target on every substep
            ramp = self._steering_ramp(steering, np.zeros(1, dtype=np.intp))
            targets = self._servo_targets(ramp[0].T)         # (substeps, 6)
            track[0] = qpos
        n = self.substeps
        started = time.perf_counter()
        touch_track = self._touch_track if self.touch_sensor is not None else None
        numbers = self._warning_numbers
        before = numbers.tolist()
        step = mujoco.mj_step
        if targets is None and touch_track is None:        # the plain period: as little as can be between the steps
            for k in range(1, n + 1):
                step(model, data)
                track[k] = qpos
        else:
            sensordata = self._sensordata
            for k in range(1, n + 1):
                if targets is not None:
                    ctrl[columns] = targets[k - 1]
                step(model, data)
                track[k] = qpos
                if touch_track is not None:
                    touch_track[k - 1] = sensordata
        if self.consistent:
            # positions, velocities, contacts and the position and velocity sensors of the state now
            # (dm_control's convention: forces and accelerations stay those of the last substep)
            mujoco.mj_step1(model, data)
        StepCount.single += n
        StepCount.single_s += time.perf_counter() - started
        # any MuJoCo warning (a blow-up, after which MuJoCo resets the data, or any other) is a divergence
        diverged = numbers.tolist() != before
        if diverged:
            track[-1] = np.nan
        poses, scratch = self.poses, self._scratch
        hit = _single_period(track, self._roots, self.config.capture_radius, self._touch_track,
                             -1 if touch_track is None else self.touch_sensor, poses[0], scratch, LIBM_IS_NUMPY)
        if diverged or hit == -2.0:
            warnings.warn("physics diverged in 1 game(s); they end as failures", RuntimeWarning, stacklevel=2)
            self.failed[0] = True
            fraction[0] = -1.0
            return poses, fraction
        if not LIBM_IS_NUMPY:                              # the body x axis, as the batch's numpy
            poses[0, :, 2] = np.arctan2(scratch[[0, 2]], scratch[[1, 3]])
        fraction[0] = hit
        return poses, fraction

    def close(self) -> None:
        pass
