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
from .model import CarIndex, ackermann_angles, compile_model, mujoco

STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS


class PhysicsSimulator:
    mode = "physics"

    def __init__(self, config: GameConfig, batch_size: int, *, timestep: float = 0.005, threads: int | None = None,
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
        self._rollout = rollout.Rollout(nthread=threads) if hasattr(rollout, "Rollout") else None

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

    def _poses_from_sensors(self, sensors: np.ndarray) -> np.ndarray:
        """(..., 2, 3) reference-point poses from sensor rows (..., nsensordata)."""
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
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            if self._rollout is not None:
                self._rollout.rollout(self.model, self.datas, self.state, self._control, nstep=self.substeps,
                                      state=self._states, sensordata=self._sensors)
            else:
                from mujoco import rollout
                rollout.rollout(self.model, self.datas, self.state, self._control, nstep=self.substeps,
                                state=self._states, sensordata=self._sensors, persistent_pool=True)
        end_state = self._states[:, -1]
        track = self._poses_from_sensors(self._sensors)                 # (B, substeps, 2, 3)
        finite = np.isfinite(end_state).all(axis=1) & np.isfinite(track).all(axis=(1, 2, 3))
        newly_failed = active & ~finite
        if newly_failed.any():
            warnings.warn(f"physics diverged in {int(newly_failed.sum())} game(s); they end as failures", RuntimeWarning)
            self.failed |= newly_failed
        keep = active & finite
        self.state[keep] = end_state[keep]
        self.poses[keep] = track[keep, -1]
        relative = np.concatenate([start[:, None, 1, :2] - start[:, None, 0, :2],
                                   track[:, :, 1, :2] - track[:, :, 0, :2]], axis=1)   # (B, substeps + 1, 2)
        first_hit_along(np.nan_to_num(relative, nan=1e9), self.config.capture_radius, keep, self._fraction)
        return self.poses, self._fraction

    def close(self) -> None:
        if self._rollout is not None:
            self._rollout.close()
            self._rollout = None
