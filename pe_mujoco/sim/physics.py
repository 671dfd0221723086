"""Physics mode: B MuJoCo worlds of two cars, advanced one control period at a time.

Each period the steering angles become Ackermann wheel targets, each car's drive servo holds
its paper speed, and all B worlds are stepped `substeps` times by ``mujoco.rollout`` on a
persistent thread pool (one MjData per thread). The reference sites' positions at every
substep give capture between samples, exactly as in kinematic mode.

``poses (B, 2, 3)``: (game, robot [pursuer, evader], x/y/theta) of the reference points.
"""
from __future__ import annotations

import os
import warnings

import numpy as np

from ..config import ConfigError, GameConfig
from ..geometry import first_hit_along
from .model import CHASSIS_HEIGHT, STATE_SPEC, CarIndex, ackermann_angles, compile_model, mujoco


class PhysicsSimulator:
    mode = "physics"

    def __init__(self, config: GameConfig, batch_size: int, *, timestep: float = 0.01, threads: int | None = None,
                 collide_cars: bool = False):
        if not (isinstance(timestep, (int, float)) and 0 < timestep <= config.control_period):
            raise ConfigError(f"timestep must be in (0, control_period], got {timestep!r}")
        substeps = config.control_period / timestep
        if abs(substeps - round(substeps)) > 1e-9:
            raise ConfigError(f"control_period / timestep must be a whole number, got {substeps:g}")
        self.config = config
        self.batch_size = batch_size
        self.substeps = int(round(substeps))
        self.model = compile_model(timestep=timestep, collide_cars=collide_cars)
        self.cars = [CarIndex(self.model, role) for role in ("pursuer", "evader")]
        self.touch_sensor = int(self.model.sensor_adr[self.model.sensor("cars_touch").id]) if collide_cars else None
        threads = threads or min(os.cpu_count() or 1, max(1, batch_size))
        self.datas = [mujoco.MjData(self.model) for _ in range(threads)]
        self.nstate = mujoco.mj_stateSize(self.model, STATE_SPEC)
        self.state = np.zeros((batch_size, self.nstate))
        self.poses = np.zeros((batch_size, 2, 3))
        self.failed = np.zeros(batch_size, dtype=bool)
        self.speeds = config.speeds
        self._control = np.zeros((batch_size, 1, self.model.nu))
        self._sensors = np.zeros((batch_size, self.substeps, self.model.nsensordata))
        self._states = np.zeros((batch_size, self.substeps, self.nstate))
        self._fraction = np.empty(batch_size)
        from mujoco import rollout
        self._rollout = rollout.Rollout(nthread=threads)

    # -- state -------------------------------------------------------------------------------
    def set_poses(self, poses: np.ndarray) -> None:
        data = self.datas[0]
        for b in range(self.batch_size):
            mujoco.mj_resetData(self.model, data)
            for car, pose, speed in zip(self.cars, poses[b], self.speeds):
                car.write_pose(data.qpos, data.qvel, pose[0], pose[1], pose[2], speed, 0.0)
            mujoco.mj_forward(self.model, data)
            mujoco.mj_getState(self.model, data, self.state[b], STATE_SPEC)
        self.poses[:] = poses
        self.failed[:] = False

    def _poses_from_states(self, states: np.ndarray) -> np.ndarray:
        """(n, 2, 3) reference-point poses from full-physics states (n, nstate): the site sits at
        (0, 0, CHASSIS_HEIGHT) in the free body's frame, so it follows from qpos exactly."""
        out = np.empty((states.shape[0], 2, 3))
        for r, car in enumerate(self.cars):
            start = 1 + car.qpos_root                     # state = [time, qpos, qvel, ...]
            position, (w, x, y, z) = states[:, start: start + 3], states[:, start + 3: start + 7].T
            h = CHASSIS_HEIGHT
            out[:, r, 0] = position[:, 0] + h * 2 * (x * z + w * y)
            out[:, r, 1] = position[:, 1] + h * 2 * (y * z - w * x)
            out[:, r, 2] = np.arctan2(2 * (x * y + w * z), 1 - 2 * (y * y + z * z))     # the body x axis
        return out

    def _poses_from_sensors(self, sensors: np.ndarray) -> np.ndarray:
        """(..., 2, 3) reference-point poses from sensor rows (..., nsensordata). Sensors of a step
        are evaluated before it integrates: row k holds the pose k substeps into the period."""
        out = np.empty(sensors.shape[:-1] + (2, 3))
        for r, car in enumerate(self.cars):
            p, h = car.sensor_position, car.sensor_heading
            out[..., r, 0] = sensors[..., p]
            out[..., r, 1] = sensors[..., p + 1]
            out[..., r, 2] = np.arctan2(sensors[..., h + 1], sensors[..., h])
        return out

    # -- one control period -------------------------------------------------------------------
    def advance(self, steering: np.ndarray, active: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """steering (B, 2) held for one period; returns poses (B, 2, 3) and capture fraction (B,), -1 = none."""
        control = self._control[:, 0]
        for r, car in enumerate(self.cars):
            left, right = ackermann_angles(steering[:, r])
            control[:, car.actuator_steer[0]] = left
            control[:, car.actuator_steer[1]] = right
            control[:, car.actuator_drive] = self.speeds[r]
        start = self.poses.copy()
        # step only the games still being played: finished ones cost nothing
        rows = np.flatnonzero(active)
        self._fraction[:] = -1.0
        if rows.size == 0:
            return self.poses, self._fraction
        every = rows.size == self.batch_size
        state = self.state if every else self.state[rows]
        control = self._control if every else self._control[rows]
        states = self._states if every else np.empty((rows.size,) + self._states.shape[1:])
        sensors = self._sensors if every else np.empty((rows.size,) + self._sensors.shape[1:])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            self._rollout.rollout(self.model, self.datas, state, control, nstep=self.substeps,
                                  state=states, sensordata=sensors)
        end_state = states[:, -1]
        track = self._poses_from_sensors(sensors)                       # (n, substeps, 2, 3) at t0 + k dt
        track = np.concatenate([track[:, 1:], self._poses_from_states(end_state)[:, None]], axis=1)   # t0 + (k + 1) dt
        # MuJoCo resets a world whose state blew up (its clock restarts), or leaves NaN behind
        expected_time = state[:, 0] + self.substeps * self.model.opt.timestep
        finite = (np.isfinite(end_state).all(axis=1) & np.isfinite(track).all(axis=(1, 2, 3))
                  & np.isclose(end_state[:, 0], expected_time, atol=1e-9))
        if not finite.all():
            warnings.warn(f"physics diverged in {int((~finite).sum())} game(s); they end as failures", RuntimeWarning)
            self.failed[rows[~finite]] = True
        good = rows[finite]
        self.state[good] = end_state[finite]
        self.poses[good] = track[finite, -1]
        relative = np.concatenate([start[rows, None, 1, :2] - start[rows, None, 0, :2],
                                   track[:, :, 1, :2] - track[:, :, 0, :2]], axis=1)   # (n, substeps + 1, 2)
        fraction = np.empty(rows.size)
        first_hit_along(np.nan_to_num(relative, nan=1e9), self.config.capture_radius, finite, fraction)
        if self.touch_sensor is not None:                               # car-car contact also captures
            touching = sensors[:, :, self.touch_sensor] > 0             # row k: k substeps into the period
            first_touch = np.where(touching.any(axis=1), touching.argmax(axis=1) / self.substeps, np.inf)
            fraction = np.where(finite & np.isfinite(first_touch),
                                np.where(fraction >= 0, np.minimum(fraction, first_touch), first_touch), fraction)
        self._fraction[rows] = fraction
        return self.poses, self._fraction

    def write_scene(self, model, data, b: int, steering) -> None:
        """Copy world b's full MuJoCo state into another MjData of the same scene (for rendering)."""
        mujoco.mj_setState(model, data, self.state[b], STATE_SPEC)

    def close(self) -> None:
        if self._rollout is not None:
            self._rollout.close()
            self._rollout = None
