"""The `chase` domain: two car-like robots, pursuer and evader, as a dm_control task.

Two agents in dm_control's soccer conventions, order [pursuer, evader]: the action spec, the
observations and the rewards are lists of two. Each step holds both steering angles for one
control period T. Both modes run the very same batched game as the learners (B = 1): the
environment's `Physics` is the MuJoCo scene of models/arena.xml + models/car.xml, kept in the
game's state after every step (physics mode copies the full MuJoCo state, kinematic mode sets
the car poses and wheel angles from the exact integrator), so observations, rendering and tools
are identical in both modes.
"""
from __future__ import annotations

import collections
import math
import warnings

import numpy as np

from ..core import scene as car_model  # sets MUJOCO_GL before dm_control is imported
from dm_control import mujoco  # noqa: E402
from dm_control.rl import control  # noqa: E402
from dm_control.suite import base  # noqa: E402
from dm_env import specs  # noqa: E402

from ..core.config import EVADER, PURSUER, ROLES, GameConfig, PhysicsConfig  # noqa: E402
from ..core.game import BatchedGame, check_steering  # noqa: E402

DEFAULT_TIME_LIMIT = 60.0        # s: the GA stages' 600-play games at T = 0.1 s
OBSERVATION_KEYS = ("delta", "delta_rate", "distance", "pose", "opponent_position")


def get_model_and_assets(physics: PhysicsConfig | dict | None = None):
    """The chase scene's MJCF string and assets (the arena with both cars attached)."""
    physics = PhysicsConfig.coerce(physics)
    arena = car_model.arena_mjcf(timestep=physics.timestep, collide_cars=physics.collide_cars)
    return arena.to_xml_string(), arena.get_assets()


class Physics(mujoco.Physics):
    """The chase scene, with named accessors. Stepping is the task's job (it advances the game,
    then writes the game's state here), so `step` does not integrate on its own."""

    def step(self, nstep: int = 1) -> None:    # noqa: D102 - the game advances the scene
        pass

    def car_pose(self, role: str) -> np.ndarray:
        """(x, y, theta) of a car's reference point (centre of the rear axle)."""
        position = self.named.data.site_xpos[f"{role}/reference"]
        x_axis = self.named.data.site_xmat[f"{role}/reference"].reshape(3, 3)[:, 0]
        return np.array([position[0], position[1], math.atan2(x_axis[1], x_axis[0])])

    def distance(self) -> float:
        """Distance between the two reference points (eq. 2)."""
        return float(np.linalg.norm(self.car_pose("evader")[:2] - self.car_pose("pursuer")[:2]))

    def steering_angles(self, role: str) -> np.ndarray:
        """The two front wheels' steering angles (left, right) in rad."""
        return np.array([self.named.data.qpos[f"{role}/front_{side}_steer"][0] for side in ("left", "right")])


class Chase(base.Task):
    """Pursuer and evader; rewards by eq. (8); capture ends the episode with discount 0."""

    def __init__(self, mode: str = "kinematic", game: GameConfig | None = None, *,
                 pursuer_start=(0.0, 0.0, 0.0), evader_start=None, random=None, physics: PhysicsConfig | dict | None = None):
        super().__init__(random=random)
        self.game_config = game or GameConfig()
        self.mode = mode
        self.game = BatchedGame(self.game_config, 1, mode, physics)
        self.pursuer_start = self._check_start("pursuer_start", pursuer_start)
        self.evader_start = None if evader_start is None else self._check_start("evader_start", evader_start)
        self._last_reward = np.zeros(2)
        self._steering = np.zeros(2)
        self.failed = False

    @staticmethod
    def _check_start(name: str, start) -> np.ndarray:
        start = np.asarray(start, dtype=float)
        if start.shape != (3,) or not np.isfinite(start).all():
            raise ValueError(f"{name} must be (x, y, theta) with finite values, got {start!r}")
        return start

    # -- episode -------------------------------------------------------------------------------
    def initialize_episode(self, physics: Physics) -> None:
        if self.evader_start is None:
            low, high = self.game_config.train_start_distance
            bearing, radius = self.random.uniform(-np.pi, np.pi), self.random.uniform(low, high)
            evader = np.array([self.pursuer_start[0] + radius * np.cos(bearing),
                               self.pursuer_start[1] + radius * np.sin(bearing), self.game_config.evader_heading])
        else:
            evader = self.evader_start
        max_plays = 2 ** 62          # the environment's time limit ends the episode
        self.game.reset(evader[None, :], max_plays=max_plays, pursuer_starts=self.pursuer_start[None, :])
        self._last_reward[:] = 0.0
        self._steering[:] = 0.0
        self.failed = False
        self._write_scene(physics)

    def before_step(self, action, physics: Physics) -> None:
        if not isinstance(action, (list, tuple)) or len(action) != 2:
            raise ValueError("action must be a list of two arrays of shape (1,): [pursuer steering, evader steering]")
        pursuer = check_steering("pursuer action", action[PURSUER], 1)
        evader = check_steering("evader action", action[EVADER], 1)
        self._steering[:] = np.clip([pursuer[0], evader[0]], -np.array(self.game_config.steer_limits),
                                    np.array(self.game_config.steer_limits))
        result = self.game.step(pursuer, evader)
        self._last_reward[:] = result.reward[0]
        failed = getattr(self.game.simulator, "failed", None)
        if failed is not None and failed[0] and not self.failed:
            self.failed = True
            warnings.warn("physics diverged; the episode ends as a failure (not a result)", RuntimeWarning)
        self._write_scene(physics)

    def _write_scene(self, physics: Physics) -> None:
        """Bring the rendered scene to the game's state (physics: the full MuJoCo state; kinematic:
        the car poses from the integrator and the wheels at the commanded steering)."""
        with physics.reset_context():
            self.game.simulator.write_scene(physics.model.ptr, physics.data.ptr, 0, self._steering)
            physics.data.time = self.game.plays * self.game_config.control_period

    # -- specs -----------------------------------------------------------------------------------
    def action_spec(self, physics: Physics):
        return [specs.BoundedArray((1,), np.float64, -limit, limit, name=f"{role}_steering")
                for role, limit in zip(ROLES, self.game_config.steer_limits)]

    def observation_spec(self, physics: Physics):
        def agent():
            return collections.OrderedDict(
                delta=specs.BoundedArray((1,), np.float64, -np.pi, np.pi, name="delta"),
                delta_rate=specs.Array((1,), np.float64, name="delta_rate"),
                distance=specs.BoundedArray((1,), np.float64, 0.0, np.inf, name="distance"),
                pose=specs.Array((3,), np.float64, name="pose"),
                opponent_position=specs.Array((2,), np.float64, name="opponent_position"))
        return [agent(), agent()]

    def reward_spec(self):
        return [specs.Array((), np.float64, name=f"{role}_reward") for role in ROLES]

    # -- per step --------------------------------------------------------------------------------
    def get_observation(self, physics: Physics):
        game = self.game
        poses = game.simulator.poses[0]
        observations = []
        for r in (PURSUER, EVADER):
            observations.append(collections.OrderedDict(
                delta=np.array([game.delta[0, r]]), delta_rate=np.array([game.delta_rate[0, r]]),
                distance=np.array([game.distance[0]]), pose=poses[r].copy(), opponent_position=poses[1 - r, :2].copy()))
        return observations

    def get_reward(self, physics: Physics):
        return [float(self._last_reward[PURSUER]), float(self._last_reward[EVADER])]

    def get_termination(self, physics: Physics):
        if self.game.captured[0]:
            return 0.0
        if self.failed:
            return 1.0
        return None


class ChaseEnvironment(control.Environment):
    """control.Environment with the two agents' reward spec, and a close that frees the simulator."""

    def reward_spec(self):
        return self.task.reward_spec()

    def close(self) -> None:
        self.task.game.close()
        super().close()


def load(task: str = "chase", mode: str = "kinematic", *, pursuer_start=(0.0, 0.0, 0.0), evader_start=None,
         time_limit: float = DEFAULT_TIME_LIMIT, control_timestep: float = 0.1, random=None,
         physics: PhysicsConfig | dict | None = None, **overrides) -> ChaseEnvironment:
    """The chase task as a dm_control Environment. `overrides` are GameConfig fields (speeds,
    steering limits, capture_radius, ...); `physics` (a PhysicsConfig or a dict of its fields,
    e.g. {"timestep": 0.005, "collide_cars": True}) shapes the MuJoCo scene."""
    if task != "chase":
        raise ValueError(f"task must be 'chase', got {task!r}")
    game = GameConfig(control_period=control_timestep, **overrides)
    physics = PhysicsConfig.coerce(physics)
    scene = Physics.from_xml_string(*get_model_and_assets(physics))
    chase = Chase(mode, game, pursuer_start=pursuer_start, evader_start=evader_start, random=random, physics=physics)
    return ChaseEnvironment(scene, chase, time_limit=time_limit, control_timestep=control_timestep)
