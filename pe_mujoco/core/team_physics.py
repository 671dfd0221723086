"""Physics mode for teams: n + m MuJoCo cars in one world, B worlds at a time.

The scene is :func:`~pe_mujoco.core.scene.compile_team_model` (cars ``pursuer_0`` ... and
``evader_0`` ..., each built from its role's wheelbase and speed). Each period every car's
steering becomes Ackermann wheel targets and its drive servo holds its speed; the worlds still in
play are stepped `substeps` times, each world's qpos recorded after every substep, and every
pursuer-evader pair is tested for capture on every substep and between them, as in 1v1
(:func:`~pe_mujoco.core.geometry.first_hit_along`). With ``physics.collide_cars`` every pair of
chassis collides, and a pursuer-evader touch (one contact sensor per pair) is a capture too.

A captured evader brakes to rest (drive target 0, wheels straight) and stays in the world, an
obstacle where cars collide; the game keeps the pose where it was caught. ``mujoco.batch``
shares one model over its worlds, so a captured car is stopped through its controls only.

Worlds: B > 1 are one ``mujoco.batch.Batch`` on its thread pool; B = 1 steps one ``MjData`` in
place (the dm_control team task's, given by :meth:`bind`).

``poses (B, R, 3)``: (game, robot [pursuers..., evaders...], x/y/theta) of the reference points.
"""
from __future__ import annotations

import math
import os
import time
import warnings

import numpy as np
from numba import njit

from .config import ConfigError, GameConfig, PhysicsConfig
from .geometry import first_hit_along, segment_first_hit
from .physics import LIBM_IS_NUMPY, StepCount, _wheel_targets
from .scene import CHASSIS_HEIGHT, CarIndex, compile_team_model, mujoco, physics_as_run, robot_names
from .team_rules import robot_speeds


@njit(cache=True)
def _team_targets(steering, alive, rows, n, geometry, speeds, steer_columns, drive_columns, ctrl):
    """ctrl[rows] (B, nu) from steering (B, R) and alive (B, m): each car's Ackermann wheel targets
    (:func:`~pe_mujoco.core.physics._wheel_targets`, numpy's own where LIBM_IS_NUMPY) and drive speed;
    a captured evader's wheels straight and drive at 0."""
    for k in range(rows.shape[0]):
        b = rows[k]
        for r in range(steering.shape[1]):
            moving = r < n or alive[b, r - n]
            u = steering[b, r] if moving else 0.0
            left, right = _wheel_targets(u, geometry[r, 0], geometry[r, 1])
            ctrl[b, steer_columns[r, 0]] = left
            ctrl[b, steer_columns[r, 1]] = right
            ctrl[b, drive_columns[r]] = speeds[r] if moving else 0.0


@njit(cache=True)
def _team_track(qpos, roots, start, alive, rows, n, radius, full, finite, hit):
    """From the worlds' qpos record (k, substeps, nq): full (k, substeps + 1, R, 3) the reference
    points' poses (row 0: start (k, R, 3)), finite (k,), and hit (k, n, m) each pair's capture
    fraction over the period (-1: none; a dead evader or a non-finite world is not tested), segment
    by segment as :func:`~pe_mujoco.core.geometry.first_hit_along`."""
    substeps, robots = qpos.shape[1], roots.shape[0]
    m = robots - n
    for i in range(qpos.shape[0]):
        ok = True
        for r in range(robots):
            full[i, 0, r, 0], full[i, 0, r, 1], full[i, 0, r, 2] = start[i, r, 0], start[i, r, 1], start[i, r, 2]
        for k in range(substeps):
            for r in range(robots):
                c = roots[r]
                w, x, y, z = qpos[i, k, c + 3], qpos[i, k, c + 4], qpos[i, k, c + 5], qpos[i, k, c + 6]
                px = qpos[i, k, c] + CHASSIS_HEIGHT * 2 * (x * z + w * y)
                py = qpos[i, k, c + 1] + CHASSIS_HEIGHT * 2 * (y * z - w * x)
                heading = math.atan2(2 * (x * y + w * z), 1 - 2 * (y * y + z * z))
                full[i, k + 1, r, 0], full[i, k + 1, r, 1], full[i, k + 1, r, 2] = px, py, heading
                if not (math.isfinite(px) and math.isfinite(py) and math.isfinite(heading)):
                    ok = False
        finite[i] = ok
        b = rows[i]
        for p in range(n):
            for j in range(m):
                hit[i, p, j] = -1.0
                if not (ok and alive[b, j]):
                    continue
                e = n + j
                for k in range(substeps):
                    s = segment_first_hit(full[i, k, e, 0] - full[i, k, p, 0], full[i, k, e, 1] - full[i, k, p, 1],
                                          full[i, k + 1, e, 0] - full[i, k + 1, p, 0],
                                          full[i, k + 1, e, 1] - full[i, k + 1, p, 1], radius)
                    if s >= 0.0:
                        hit[i, p, j] = (k + s) / substeps
                        break


class TeamPhysicsSimulator:
    """B worlds of n + m cars. `model`: a compiled team scene to use; by default it is compiled
    from `config` and `physics`. `data`: step this one world's MjData (B = 1)."""

    mode = "physics"

    def __init__(self, config: GameConfig, batch_size: int, physics: PhysicsConfig | dict | None = None, *,
                 model: mujoco.MjModel | None = None, data: mujoco.MjData | None = None):
        physics = PhysicsConfig.coerce(physics)
        if physics.steer_rate_limit is not None:
            raise ConfigError("physics.steer_rate_limit is not supported in team games yet (n + m > 2): "
                              "leave it None")
        self.config, self.physics, self.batch_size = config, physics, batch_size
        self.pursuers, self.evaders = config.pursuers, config.evaders
        self.model = model if model is not None else compile_team_model(physics_as_run(physics, config), config)
        self.speeds = robot_speeds(config)
        self.names = robot_names(config)
        self.poses = np.zeros((batch_size, config.robots, 3))
        self.failed = np.zeros(batch_size, dtype=bool)
        self._fraction = np.full((batch_size, config.pursuers, config.evaders), -1.0)
        self._index_model()
        self.data, self.worlds, self.threads = None, None, 1
        if data is not None or batch_size == 1:
            if batch_size != 1:
                raise ValueError("a simulator given one MjData plays one game (batch_size = 1)")
            self.data = data if data is not None else mujoco.MjData(self.model)
        else:
            from mujoco import batch as mujoco_batch
            self.threads = physics.threads or min(os.cpu_count() or 1, batch_size)
            self.worlds = mujoco_batch.Batch(self.model, nsim=batch_size, nthread=self.threads)
        self._track = None

    def _index_model(self) -> None:
        model, n, m = self.model, self.pursuers, self.evaders
        try:
            self.cars = [CarIndex(model, name) for name in self.names]
        except ConfigError as error:
            raise ConfigError(f"the model is not this team game's scene ({n} pursuers, {m} evaders): {error}") from None
        self._root_columns = np.array([[car.qpos_root + k for k in range(7)] for car in self.cars])
        self._roots = np.array([car.qpos_root for car in self.cars], dtype=np.int64)
        self._geometry = np.array([[car.wheelbase, car.track] for car in self.cars])
        self._steer_columns = np.array([car.actuator_steer for car in self.cars], dtype=np.int64)
        self._drive_columns = np.array([car.actuator_drive for car in self.cars], dtype=np.int64)
        sensors = {model.sensor(i).name: int(model.sensor_adr[i]) for i in range(model.nsensor)}
        touch = [[sensors.get(f"touch_{self.names[i]}_{self.names[n + j]}", -1) for j in range(m)] for i in range(n)]
        self.touch = np.array(touch) if (np.array(touch) >= 0).all() else None
        self.timestep = float(model.opt.timestep)
        self.substeps = PhysicsConfig(timestep=self.timestep).substeps(self.config.control_period)
        for name, car, speed in zip(self.names, self.cars, self.speeds):
            low, high = model.actuator_ctrlrange[car.actuator_drive]
            if model.actuator_ctrllimited[car.actuator_drive] and not (low <= speed <= high):
                raise ConfigError(f"{name}'s speed {speed:g} m/s is outside its drive servo's ctrlrange "
                                  f"[{low:g}, {high:g}] m/s")

    def bind(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """Step `data` of `model` from now on (the same team scene)."""
        if self.batch_size != 1:
            raise ValueError("only a one-world simulator binds to an MjData")
        if model is not self.model:
            self.model = model
            self._index_model()
        self.data, self.worlds = data, None

    # -- state -------------------------------------------------------------------------------
    def set_poses(self, poses: np.ndarray) -> None:
        self.set_poses_at(np.arange(self.batch_size), poses)

    def set_poses_at(self, rows: np.ndarray, poses: np.ndarray) -> None:
        """Start the worlds `rows` anew at poses (len(rows), R, 3), every car rolling at its speed."""
        rows = np.asarray(rows, dtype=np.intp)
        if self.data is not None:
            mujoco.mj_resetData(self.model, self.data)
            qpos, qvel, ctrl = self.data.qpos[None], self.data.qvel[None], self.data.ctrl[None]
            targets = [0]
        else:
            self.worlds.reset(ids=rows, stage=mujoco.mjtStage.mjSTAGE_NONE.value)
            qpos, qvel, ctrl = (self.worlds.bind(name) for name in ("qpos", "qvel", "ctrl"))
            targets = rows.tolist()
        for row, pose in zip(targets, poses):
            for car, car_pose, speed in zip(self.cars, pose, self.speeds):
                car.write_pose(qpos[row], qvel[row], car_pose[0], car_pose[1], car_pose[2], speed, 0.0)
        self._write_controls(ctrl, np.zeros((len(targets), len(self.cars))), np.ones((len(targets), self.evaders), bool),
                             np.asarray(targets))
        if self.data is not None:
            mujoco.mj_forward(self.model, self.data)
        else:
            self.worlds.forward(ids=rows)
        self.poses[rows] = poses
        self.failed[rows] = False

    def _write_controls(self, ctrl, steering: np.ndarray, alive: np.ndarray, rows: np.ndarray) -> None:
        """ctrl[rows] from steering (n, R) and alive (n, m): Ackermann wheel targets and each car's
        drive speed; a captured evader's wheels straight and its drive at 0 (it brakes)."""
        n = self.pursuers
        values = np.array(ctrl[rows])
        for r, car in enumerate(self.cars):
            moving = np.ones(len(rows), bool) if r < n else alive[:, r - n]
            left, right = car.wheel_angles(np.where(moving, steering[:, r], 0.0))
            values[:, car.actuator_steer[0]] = left
            values[:, car.actuator_steer[1]] = right
            values[:, car.actuator_drive] = np.where(moving, self.speeds[r], 0.0)
        ctrl[rows] = values

    def _poses_from_qpos(self, qpos: np.ndarray) -> np.ndarray:
        """(..., R, 3) reference-point poses from qpos (..., nq) (the site at (0, 0, CHASSIS_HEIGHT))."""
        root = qpos[..., self._root_columns]
        w, x, y, z = root[..., 3], root[..., 4], root[..., 5], root[..., 6]
        out = np.empty(qpos.shape[:-1] + (len(self.cars), 3))
        out[..., 0] = root[..., 0] + CHASSIS_HEIGHT * 2 * (x * z + w * y)
        out[..., 1] = root[..., 1] + CHASSIS_HEIGHT * 2 * (y * z - w * x)
        out[..., 2] = np.arctan2(2 * (x * y + w * z), 1 - 2 * (y * y + z * z))
        return out

    # -- one control period -------------------------------------------------------------------
    def _rollout(self, rows: np.ndarray, steering: np.ndarray, alive: np.ndarray):
        """Step the worlds `rows` one period: (qpos track (n, substeps, nq), sensordata track or
        None, diverged (n,))."""
        substeps, model = self.substeps, self.model
        sensing = self.touch is not None
        if self.data is not None:
            data = self.data
            if LIBM_IS_NUMPY:                   # the servo targets compiled, bit for bit numpy's
                _team_targets(np.ascontiguousarray(steering, dtype=np.float64), np.ascontiguousarray(alive), rows,
                              self.pursuers, self._geometry, self.speeds, self._steer_columns, self._drive_columns,
                              data.ctrl[None])
            else:
                self._write_controls(data.ctrl[None], steering[rows], alive[rows], np.zeros(1, dtype=np.intp))
            qpos = np.empty((1, substeps, model.nq))
            sensordata = np.empty((1, substeps, model.nsensordata)) if sensing else None
            before = data.warning.number.tolist()
            started = time.perf_counter()
            for k in range(substeps):
                mujoco.mj_step(model, data)
                qpos[0, k] = data.qpos
                if sensing:
                    sensordata[0, k] = data.sensordata
            mujoco.mj_step1(model, data)          # positions, contacts and sensors of the state now (dm_control's)
            StepCount.single += substeps
            StepCount.single_s += time.perf_counter() - started
            return qpos, sensordata, np.array([data.warning.number.tolist() != before])
        from mujoco.batch import SimulationError
        ctrl = self.worlds.bind("ctrl")
        if LIBM_IS_NUMPY:                       # the servo targets in scalar arithmetic, bit for bit numpy's
            targets = np.array(ctrl)            # (B, nu) C-contiguous
            _team_targets(np.ascontiguousarray(steering, dtype=np.float64), np.ascontiguousarray(alive), rows,
                          self.pursuers, self._geometry, self.speeds, self._steer_columns, self._drive_columns, targets)
            ctrl[:] = targets
        else:
            self._write_controls(ctrl, steering[rows], alive[rows], rows)
        records = {"qpos": np.empty((rows.size, substeps, model.nq))}
        if sensing:
            records["sensordata"] = np.empty((rows.size, substeps, model.nsensordata))
        before = self.worlds.warning[rows, :, 1].sum(axis=1)
        raised = np.zeros(rows.size, dtype=bool)
        started = time.perf_counter()
        try:
            self.worlds.rollout(substeps, record=tuple(records), ids=None if rows.size == self.batch_size else rows,
                                out=records)
        except SimulationError as error:
            raised = np.isin(rows, error.ids)
        StepCount.batched += rows.size * substeps
        StepCount.batched_s += time.perf_counter() - started
        diverged = raised | (self.worlds.warning[rows, :, 1].sum(axis=1) > before)
        return records["qpos"], records.get("sensordata"), diverged

    def advance(self, steering: np.ndarray, active: np.ndarray, alive: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """steering (B, R) held for one period; returns poses (B, R, 3) and the pairs' capture
        fractions (B, n, m), -1 = none."""
        n, m = self.pursuers, self.evaders
        fraction = self._fraction
        fraction.fill(-1.0)
        rows = np.flatnonzero(active)
        if rows.size == 0:
            return self.poses, fraction
        start = self.poses[rows].copy()
        qpos, sensordata, diverged = self._rollout(rows, steering, alive)
        live = alive[rows]
        if LIBM_IS_NUMPY:                       # poses and pair tests in one compiled pass (the heading by numpy's atan2)
            full = np.empty((rows.size, self.substeps + 1, len(self.cars), 3))
            finite, hit = np.empty(rows.size, dtype=np.bool_), np.empty((rows.size, n, m))
            _team_track(qpos, self._roots, start, np.ascontiguousarray(alive), rows.astype(np.int64), n,
                        self.config.capture_radius, full, finite, hit)
            diverged = diverged | ~finite
            hit[diverged] = -1.0
        else:
            track = self._poses_from_qpos(qpos)                               # (k, substeps, R, 3)
            diverged = diverged | ~np.isfinite(track).all(axis=(1, 2, 3))
            full = np.concatenate([start[:, None], track], axis=1)            # (k, substeps + 1, R, 3)
            relative = full[:, :, None, n:, :2] - full[:, :, :n, None, :2]      # (k, substeps + 1, n, m, 2)
            relative = np.nan_to_num(np.moveaxis(relative, 1, 3).reshape(-1, self.substeps + 1, 2), nan=1e9)
            active_pairs = np.broadcast_to((~diverged[:, None] & live)[:, None, :], (rows.size, n, m)).reshape(-1)
            hit = np.empty(relative.shape[0])
            first_hit_along(np.ascontiguousarray(relative), self.config.capture_radius,
                            np.ascontiguousarray(active_pairs), hit)
            hit = hit.reshape(rows.size, n, m)
        if diverged.any():
            warnings.warn(f"physics diverged in {int(diverged.sum())} game(s); they end as failures", RuntimeWarning,
                          stacklevel=3)
            self.failed[rows[diverged]] = True
        finite = ~diverged
        ends = full[:, -1].copy()
        ends[:, n:][~live] = start[:, n:][~live]          # a captured evader's game pose stays where it was caught
        self.poses[rows[finite]] = ends[finite]
        pair_active = finite[:, None, None] & live[:, None, :]
        if self.touch is not None:                                              # a pursuer-evader touch captures too
            touching = sensordata[:, :, self.touch] > 0                        # (k, substeps, n, m)
            first_touch = np.where(touching.any(axis=1), touching.argmax(axis=1) / self.substeps, np.inf)
            touched = pair_active & np.isfinite(first_touch)
            hit = np.where(touched, np.where(hit >= 0, np.minimum(hit, first_touch), first_touch), hit)
        fraction[rows] = hit
        self._track = (rows, full)
        return self.poses, fraction

    def stop_evaders(self, fraction: np.ndarray) -> None:
        """Put each evader captured in the last period (fraction (B, m) >= 0) where it was caught:
        its reference point's track interpolated at that instant (the car itself brakes to rest)."""
        rows, full = self._track
        where = {int(b): k for k, b in enumerate(rows)}
        substeps = self.substeps
        for b, j in zip(*np.nonzero(fraction >= 0.0)):
            track = full[where[int(b)], :, self.pursuers + j]                   # (substeps + 1, 3)
            position = fraction[b, j] * substeps
            k = min(int(position), substeps - 1)
            share = position - k
            self.poses[b, self.pursuers + j, :2] = (1 - share) * track[k, :2] + share * track[k + 1, :2]
            self.poses[b, self.pursuers + j, 2] = track[k + 1 if share >= 0.5 else k, 2]

    def lateral_slip(self) -> np.ndarray:
        """(B, R) each car's sideways speed at its reference point now."""
        qpos = self.data.qpos[None] if self.data is not None else np.asarray(self.worlds.bind("qpos"))
        qvel = self.data.qvel[None] if self.data is not None else np.asarray(self.worlds.bind("qvel"))
        heading = self._poses_from_qpos(qpos)[..., 2]
        out = np.empty(heading.shape)
        for r, car in enumerate(self.cars):
            vx, vy = qvel[:, car.qvel_root], qvel[:, car.qvel_root + 1]
            out[:, r] = -np.sin(heading[:, r]) * vx + np.cos(heading[:, r]) * vy
        return out

    def close(self) -> None:
        self.worlds = None
