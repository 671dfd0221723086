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
  dm_control task's ``env.physics``, so what a user edits there acts on the next step).

Both take the model compiled by :func:`pe_mujoco.core.scene.compile_model` from the game and
physics options, or a user's own ``MjModel`` of the same scene. Both pickle and deep-copy: a
copy rebuilds its MuJoCo worlds from the saved model and state and steps exactly like the original.

``poses (B, 2, 3)``: (game, robot [pursuer, evader], x/y/theta) of the reference points.
"""
from __future__ import annotations

import dataclasses
import os
import warnings

import numpy as np

from .config import ConfigError, GameConfig, PhysicsConfig
from .geometry import first_hit_along
from .scene import CHASSIS_HEIGHT, CarIndex, compile_model, mujoco

BATCH_STATE = mujoco.mjtState.mjSTATE_INTEGRATION      # what a mujoco.batch row holds
ROLES = ("pursuer", "evader")


class _CarWorlds:
    """What both simulators share: the model's cars, the steering ramp, poses and capture."""

    mode = "physics"

    def _setup(self, config: GameConfig, batch_size: int, physics, model) -> None:
        physics = PhysicsConfig.coerce(physics)
        self.config = config
        self.physics = physics
        self.batch_size = batch_size
        self.speeds = config.speeds
        self.model = model if model is not None else compile_model(physics, config)
        self._index_model()
        self.poses = np.zeros((batch_size, 2, 3))
        self.failed = np.zeros(batch_size, dtype=bool)
        self.steer_now = np.zeros((batch_size, 2))         # the steering u the servos are ramping through
        self._fraction = np.empty(batch_size)

    def _index_model(self) -> None:
        model = self.model
        self.cars = [CarIndex(model, role) for role in ROLES]
        self._root_columns = np.array([[car.qpos_root + k for k in range(7)] for car in self.cars])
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
        """Poses and capture fractions of rows from their substep track (n, substeps, 2, 3)."""
        diverged = diverged | ~np.isfinite(track).all(axis=(1, 2, 3))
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
        self._record = ("qpos", "sensordata") if self.touch_sensor is not None else ("qpos",)

    # -- copies: the Batch is rebuilt from the model and each world's integration state ------------
    def __getstate__(self) -> dict:
        state = {k: v for k, v in self.__dict__.items() if k not in ("worlds", "_qpos", "_qvel", "_ctrl")}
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
        if ramp is None:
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
        try:
            if control is None:
                self.worlds.rollout(self.substeps, record=self._record, ids=ids, out=records)
            else:
                self.worlds.rollout(self.substeps, control=control, control_spec=mujoco.mjtState.mjSTATE_CTRL.value,
                                    record=self._record, ids=ids, out=records)
        except SimulationError as error:              # those worlds kept their state; the others ran
            raised = np.isin(rows, error.ids)
        track = self._poses_from_qpos(records["qpos"])                        # (n, substeps, 2, 3) after each substep
        # MuJoCo warns (and the batch stops the world) when its state blows up
        diverged = raised | (self.worlds.warning[rows, :, 1].sum(axis=1) > warnings_before)
        return self._finish(rows, start, track, diverged, records.get("sensordata"))

    def write_scene(self, model, data, b: int, steering) -> None:
        """Copy world b's MuJoCo state into another MjData of the same scene (for rendering)."""
        mujoco.mj_setState(model, data, self.worlds.state[b], BATCH_STATE)
        mujoco.mj_forward(model, data)

    def close(self) -> None:
        self.worlds = None


class SingleWorldSimulator(_CarWorlds):
    """One game stepping `data` of `model` in place: whatever is changed in them (geom_friction,
    body_mass, actuator gains, data.xfrc_applied, the state itself) acts on the next step, and
    contacts and forces can be read after it (data is left mj_forward-consistent).

    `model`/`data` default to a fresh compile of the scene and a new MjData; :meth:`bind` moves the
    simulator onto another model and data of the same scene (the dm_control task binds it to
    its `Physics`).
    """

    def __init__(self, config: GameConfig, physics: PhysicsConfig | dict | None = None, *,
                 model: mujoco.MjModel | None = None, data: mujoco.MjData | None = None):
        self._setup(config, 1, physics, model)
        self.data = data if data is not None else mujoco.MjData(self.model)
        self.threads = 1
        self._hold_warnings()

    def _hold_warnings(self) -> None:
        warning = self.data.warning        # held once: reading a held mjWarningStat is cheap, indexing is not
        self._warnings = [warning[i] for i in range(mujoco.mjtWarning.mjNWARNING.value)]
        self._blowups = [warning[int(w)] for w in (mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL,
                                                   mujoco.mjtWarning.mjWARN_BADQACC)]

    def __getstate__(self) -> dict:
        return {k: v for k, v in self.__dict__.items() if k not in ("_warnings", "_blowups")}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._hold_warnings()

    def bind(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """Step `data` of `model` from now on (the same scene: both cars named as this one's)."""
        if model is not self.model:
            self.model = model
            self._index_model()
        self.data = data
        self._hold_warnings()

    def lateral_slip(self) -> np.ndarray:
        """(1, 2) each car's sideways speed at its reference point now (0 in the ideal model)."""
        return self._lateral_slip(self.data.qpos[None], self.data.qvel[None])

    def _retime_if_edited(self) -> None:
        if self.model.opt.timestep != self.timestep:      # the user changed model.opt.timestep
            self._index_model()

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
        self._fraction[:] = -1.0
        if not active[0]:
            return self.poses, self._fraction
        model, data = self.model, self.data
        self._retime_if_edited()
        rows = np.zeros(1, dtype=np.intp)
        ramp = self._steering_ramp(steering, rows)
        if ramp is None:
            self._write_controls(data.ctrl, steering[0])
        n = self.substeps
        qpos = np.empty((1, n + 1, model.nq))          # row 0: the state as it is now (a user may have moved it)
        qpos[0, 0] = data.qpos
        sensordata = np.empty((1, n, model.nsensordata)) if self.touch_sensor is not None else None
        blowups = self._blowups
        before = sum(w.number for w in self._warnings)
        blown = sum(w.number for w in blowups)
        diverged = False
        for k in range(1, n + 1):
            if ramp is not None:
                self._write_controls(data.ctrl, ramp[0, :, k - 1])
            mujoco.mj_step(model, data)
            if blowups[0].number + blowups[1].number + blowups[2].number > blown:   # MuJoCo reset the data
                diverged = True
                qpos[0, k:] = np.nan
                break
            qpos[0, k] = data.qpos
            if sensordata is not None:
                sensordata[0, k - 1] = data.sensordata
        if not diverged and sum(w.number for w in self._warnings) > before:     # any other warning, as the batch
            diverged = True
            qpos[0, -1] = np.nan
        if not diverged:
            mujoco.mj_forward(model, data)       # positions, contacts and forces of the state now (one per period)
        track = self._poses_from_qpos(qpos)
        return self._finish(rows, track[:, 0], track[:, 1:], np.array([diverged]), sensordata)

    def write_scene(self, model, data, b: int, steering) -> None:
        """Copy this world's state into another MjData of the same scene (for rendering)."""
        if data is self.data:
            return
        state = np.empty(mujoco.mj_stateSize(self.model, BATCH_STATE))
        mujoco.mj_getState(self.model, self.data, state, BATCH_STATE)
        mujoco.mj_setState(model, data, state, BATCH_STATE)
        mujoco.mj_forward(model, data)

    def close(self) -> None:
        pass
