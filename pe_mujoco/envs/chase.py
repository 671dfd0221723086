"""The `chase` domain: two car-like robots, pursuer and evader, as a dm_control task.

Two agents in dm_control's soccer conventions, order [pursuer, evader]: the action spec, the
observations and the rewards are lists of two. Each step holds both steering angles for one
control period T. Both modes run the very same batched game as the learners (B = 1).

Physics mode: the environment's `Physics` IS the simulation. The game's simulator
(:class:`~pe_mujoco.core.physics.SingleWorldSimulator`) steps ``env.physics.model`` /
``env.physics.data`` in place, so whatever a user changes there (``model.geom_friction``,
``model.body_mass``, actuator gains, ``data.xfrc_applied``, the state) acts on the next step, and
contacts and forces can be read after it. The scene is compiled by the same path as the
learners' batched worlds (:func:`pe_mujoco.core.scene.compile_model`), from the game's wheelbases
and speeds and the physics options. Kinematic mode writes the exact integrator's poses (front
wheels at the commanded angles) into the scene after each step, so observations, rendering and
tools are identical in both modes.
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
from ..core.physics import SingleWorldSimulator  # noqa: E402

DEFAULT_TIME_LIMIT = 60.0        # s: the GA stages' 600-play games at T = 0.1 s
OBSERVATION_KEYS = ("delta", "delta_rate", "distance", "pose", "opponent_position")


def get_model_and_assets(physics: PhysicsConfig | dict | None = None, game: GameConfig | None = None):
    """The chase scene's MJCF string and assets (the arena with both cars attached, each built
    from the game's wheelbase and speed and the physics options)."""
    arena = car_model.arena_mjcf(PhysicsConfig.coerce(physics), game)
    return arena.to_xml_string(), arena.get_assets()


class Physics(mujoco.Physics):
    """The chase scene, with named accessors. Within `env.step` the task advances it (the game's
    simulator steps this very model and data, checking capture on every substep), so dm_control's
    own substep loop does nothing then; called directly, `step` integrates as usual."""

    _task_steps = False          # set by ChaseEnvironment.step while the task has advanced the scene

    def step(self, nstep: int = 1) -> None:
        """Advance `nstep` MuJoCo steps (nothing within env.step: the task has advanced the scene)."""
        if not self._task_steps:
            super().step(nstep)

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
                 pursuer_start=(0.0, 0.0, 0.0), evader_start=None, random=None, physics: PhysicsConfig | dict | None = None,
                 model=None):
        """`model`: in physics mode, the compiled scene the simulator starts on (the environment's
        `Physics` model; the task binds to whatever Physics it is given at each step)."""
        super().__init__(random=random)
        self.game_config = game or GameConfig()
        self.mode = mode
        self.physics_config = PhysicsConfig.coerce(physics)
        simulator = (SingleWorldSimulator(self.game_config, self.physics_config, model=model)
                     if mode == "physics" else None)
        self.game = BatchedGame(self.game_config, 1, mode, self.physics_config, simulator=simulator)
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
        self._bind(physics)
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
        self._bind(physics)
        result = self.game.step(pursuer, evader)
        self._last_reward[:] = result.reward[0]
        if self.game.failed[0] and not self.failed:           # a diverged or invalid world: a failure, not a result
            self.failed = True
            warnings.warn(f"{self.game.failure_reason[0]}; the episode ends as a failure (not a result)", RuntimeWarning,
                          stacklevel=2)
        self._write_scene(physics)

    def _bind(self, physics: Physics) -> None:
        """Physics mode: the simulator steps this Physics' own model and data (after a copy or
        a reload they are new objects)."""
        simulator = self.game.simulator
        if self.mode == "physics" and (simulator.data is not physics.data.ptr or simulator.model is not physics.model.ptr):
            simulator.bind(physics.model.ptr, physics.data.ptr)

    def _write_scene(self, physics: Physics) -> None:
        """Bring the scene to the game's state. Physics: it is the game's state already (the
        simulator left it mj_forward-consistent); only the clock is set to plays * T exactly.
        Kinematic: the car poses from the integrator and the wheels at the commanded steering."""
        if self.mode != "physics":
            self.game.simulator.write_scene(physics.model.ptr, physics.data.ptr, 0, self._steering)
            car_model.mujoco.mj_forward(physics.model.ptr, physics.data.ptr)    # one per step (was three)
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

    def step(self, action):
        """One control period: the task advances the scene (dm_control's substep loop is idle)."""
        self._physics._task_steps = True
        try:
            return super().step(action)
        finally:
            self._physics._task_steps = False

    def close(self) -> None:
        self.task.game.close()
        super().close()


def load(task: str = "chase", mode: str = "kinematic", *, pursuer_start=(0.0, 0.0, 0.0), evader_start=None,
         time_limit: float = DEFAULT_TIME_LIMIT, control_timestep: float = 0.1, random=None,
         physics: PhysicsConfig | dict | None = None, model=None, **overrides) -> ChaseEnvironment:
    """The chase task as a dm_control Environment. `overrides` are GameConfig fields (speeds,
    wheelbases, steering limits, capture_radius, ...); `physics` (a PhysicsConfig or a dict of
    its fields, e.g. {"friction": 0.3, "steer_rate_limit": 2.0, "collide_cars": True}) shapes
    the MuJoCo scene; `model` (a compiled MjModel of the scene, e.g. one you edited) replaces
    the compiled one. In physics mode `env.physics` is the simulation itself."""
    if task != "chase":
        raise ValueError(f"task must be 'chase', got {task!r}")
    game = GameConfig(control_period=control_timestep, **overrides)
    physics = PhysicsConfig.coerce(physics)
    if model is None:
        model = car_model.compile_model(physics, game)        # the one compile path (as the batched worlds)
    scene = Physics.from_model(mujoco.wrapper.MjModel(model))
    chase = Chase(mode, game, pursuer_start=pursuer_start, evader_start=evader_start, random=random, physics=physics,
                  model=scene.model.ptr)
    return ChaseEnvironment(scene, chase, time_limit=time_limit, control_timestep=control_timestep)
