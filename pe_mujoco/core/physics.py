"""Physics mode: B MuJoCo worlds of two cars, advanced one control period at a time.

Each period the steering angles become Ackermann wheel targets, each car's drive servo holds
its paper speed, and the worlds still in play are stepped `substeps` times by
``mujoco.batch.Batch`` on its thread pool, recording each world's qpos after every substep.
The reference points follow from qpos exactly, so capture is checked on every substep and
between them, as in kinematic mode.

``poses (B, 2, 3)``: (game, robot [pursuer, evader], x/y/theta) of the reference points.
"""
from __future__ import annotations

import os
import warnings

import numpy as np

from .config import GameConfig, PhysicsConfig
from .geometry import first_hit_along
from .scene import CHASSIS_HEIGHT, CarIndex, ackermann_angles, compile_model, mujoco

BATCH_STATE = mujoco.mjtState.mjSTATE_INTEGRATION      # what a mujoco.batch row holds


class PhysicsSimulator:
    mode = "physics"

    def __init__(self, config: GameConfig, batch_size: int, physics: PhysicsConfig | None = None):
        from mujoco import batch as mujoco_batch
        physics = physics or PhysicsConfig()
        collide_cars = physics.collide_cars
        self.config = config
        self.physics = physics
        self.batch_size = batch_size
        self.substeps = physics.substeps(config.control_period)
        self.model = compile_model(timestep=physics.timestep, collide_cars=collide_cars)
        self.cars = [CarIndex(self.model, role) for role in ("pursuer", "evader")]
        self.touch_sensor = int(self.model.sensor_adr[self.model.sensor("cars_touch").id]) if collide_cars else None
        self.threads = physics.threads or min(os.cpu_count() or 1, max(1, batch_size))
        self.worlds = mujoco_batch.Batch(self.model, nsim=batch_size, nthread=self.threads)
        self._qpos, self._qvel, self._ctrl = (self.worlds.bind(name) for name in ("qpos", "qvel", "ctrl"))
        self._record = ("qpos", "sensordata") if collide_cars else ("qpos",)
        self.poses = np.zeros((batch_size, 2, 3))
        self.failed = np.zeros(batch_size, dtype=bool)
        self.speeds = config.speeds
        self._fraction = np.empty(batch_size)

    @property
    def state(self) -> np.ndarray:
        """(B, nstate) each world's mjSTATE_INTEGRATION row (a live view)."""
        return self.worlds.state

    # -- state -------------------------------------------------------------------------------
    def set_poses(self, poses: np.ndarray) -> None:
        self.worlds.reset(stage=mujoco.mjtStage.mjSTAGE_NONE.value)
        for b in range(self.batch_size):
            for car, pose, speed in zip(self.cars, poses[b], self.speeds):
                car.write_pose(self._qpos[b], self._qvel[b], pose[0], pose[1], pose[2], speed, 0.0)
        self.worlds.forward()
        self.poses[:] = poses
        self.failed[:] = False

    def _poses_from_qpos(self, qpos: np.ndarray) -> np.ndarray:
        """(..., 2, 3) reference-point poses from qpos (..., nq): the site sits at (0, 0, CHASSIS_HEIGHT)
        in the free body's frame, so it follows from the free joint's position and quaternion exactly."""
        out = np.empty(qpos.shape[:-1] + (2, 3))
        for r, car in enumerate(self.cars):
            start = car.qpos_root
            w, x, y, z = (qpos[..., start + 3 + k] for k in range(4))
            out[..., r, 0] = qpos[..., start] + CHASSIS_HEIGHT * 2 * (x * z + w * y)
            out[..., r, 1] = qpos[..., start + 1] + CHASSIS_HEIGHT * 2 * (y * z - w * x)
            out[..., r, 2] = np.arctan2(2 * (x * y + w * z), 1 - 2 * (y * y + z * z))       # the body x axis
        return out

    # -- one control period -------------------------------------------------------------------
    def advance(self, steering: np.ndarray, active: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """steering (B, 2) held for one period; returns poses (B, 2, 3) and capture fraction (B,), -1 = none."""
        from mujoco.batch import SimulationError
        for r, car in enumerate(self.cars):
            left, right = ackermann_angles(steering[:, r])
            self._ctrl[:, car.actuator_steer[0]] = left
            self._ctrl[:, car.actuator_steer[1]] = right
            self._ctrl[:, car.actuator_drive] = self.speeds[r]
        self._fraction[:] = -1.0
        rows = np.flatnonzero(active)                     # finished games cost nothing
        if rows.size == 0:
            return self.poses, self._fraction
        ids = None if rows.size == self.batch_size else rows
        warnings_before = self.worlds.warning[rows, :, 1].sum(axis=1)        # mjWarningStat.number per world
        start = self.poses[rows].copy()
        records = {"qpos": np.empty((rows.size, self.substeps, self.model.nq))}
        if self.touch_sensor is not None:
            records["sensordata"] = np.empty((rows.size, self.substeps, self.model.nsensordata))
        raised = np.zeros(rows.size, dtype=bool)
        try:
            self.worlds.rollout(self.substeps, record=self._record, ids=ids, out=records)
        except SimulationError as error:              # those worlds kept their state; the others ran
            raised = np.isin(rows, error.ids)
        track = self._poses_from_qpos(records["qpos"])                        # (n, substeps, 2, 3) after each substep
        # MuJoCo warns (and the batch stops the world) when its state blows up
        diverged = (raised | (self.worlds.warning[rows, :, 1].sum(axis=1) > warnings_before)
                    | ~np.isfinite(track).all(axis=(1, 2, 3)))
        if diverged.any():
            warnings.warn(f"physics diverged in {int(diverged.sum())} game(s); they end as failures", RuntimeWarning)
            self.failed[rows[diverged]] = True
        finite = ~diverged
        self.poses[rows[finite]] = track[finite, -1]
        relative = np.concatenate([start[:, None, 1, :2] - start[:, None, 0, :2],
                                   track[:, :, 1, :2] - track[:, :, 0, :2]], axis=1)   # (n, substeps + 1, 2)
        fraction = np.empty(rows.size)
        first_hit_along(np.nan_to_num(relative, nan=1e9), self.config.capture_radius, finite, fraction)
        if self.touch_sensor is not None:                                       # car-car contact also captures
            touching = records["sensordata"][:, :, self.touch_sensor] > 0      # row k: k substeps into the period
            first_touch = np.where(touching.any(axis=1), touching.argmax(axis=1) / self.substeps, np.inf)
            fraction = np.where(finite & np.isfinite(first_touch),
                                np.where(fraction >= 0, np.minimum(fraction, first_touch), first_touch), fraction)
        self._fraction[rows] = fraction
        return self.poses, self._fraction

    def write_scene(self, model, data, b: int, steering) -> None:
        """Copy world b's MuJoCo state into another MjData of the same scene (for rendering)."""
        mujoco.mj_setState(model, data, self.worlds.state[b], BATCH_STATE)
        mujoco.mj_forward(model, data)

    def close(self) -> None:
        self.worlds = None
