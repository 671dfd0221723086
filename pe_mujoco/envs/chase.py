"""The `chase` domain: two car-like robots, pursuer and evader, as a dm_control task.

Two agents in dm_control's soccer conventions, order [pursuer, evader]: the action spec, the
observations and the rewards are lists of two. Each step holds both steering angles for one
control period T. Both modes run the very same batched game as the learners (B = 1).

Physics mode: the environment's `Physics` IS the simulation. The game's simulator
(:class:`~pe_mujoco.core.physics.SingleWorldSimulator`) steps ``env.physics.model`` /
``env.physics.data`` in place with ``mj_step``, so whatever a user changes there
(``model.geom_friction``, ``model.body_mass``, actuator gains, ``data.xfrc_applied``, the state)
acts from the very first substep of the next step, and the trajectory is bit for bit the learners'
batched worlds' (:class:`~pe_mujoco.core.physics.PhysicsSimulator`). After a step the data is left
as dm_control's own ``Physics.step`` leaves it (``mj_step1`` on the new state): positions,
velocities, contacts, constraint Jacobians and the position and velocity sensors are those of the
new state, consistent with ``qpos``; forces and accelerations (``qacc``, ``efc_force``,
``actuator_force``, ``cfrc_*``, acceleration sensors) are those MuJoCo computed on the period's last
substep: call ``env.physics.forward()`` for the forces of the state itself. Any MuJoCo warning
during a step (a blow-up, after which MuJoCo resets the data and runs on from there, or any other)
ends the episode as a failure. The scene is compiled by the same path as the learners' batched
worlds (:func:`pe_mujoco.core.scene.compile_model`), from the game's wheelbases and speeds and the
physics options.

Kinematic mode writes the exact integrator's poses (front wheels at the commanded angles) into
the scene after each step, and the positions that follow from them (bodies, geoms, sites,
cameras, lights, position sensors: ``mj_kinematics``, ``mj_comPos``, ``mj_camlight``,
``mj_sensorPos``), so observations, rendering and the `Physics` accessors are identical in both
modes; contacts and forces are not computed (the scene is never simulated).

A step is one control period T of the game (``env.control_timestep()``), whatever the scene's
MuJoCo timestep (physics mode needs it to divide T). ``env.advance(action)`` plays a step without
building the observation dicts (the Gymnasium and PettingZoo views read the game's arrays).
"""
from __future__ import annotations

import collections
import dataclasses
import difflib
import inspect
import math
import warnings

import dm_env
import numpy as np
from numba import njit

from ..core import scene as car_model
from dm_control import mujoco  # noqa: E402
from dm_control.rl import control  # noqa: E402
from dm_control.suite import base  # noqa: E402
from dm_env import specs  # noqa: E402

from ..core.config import EVADER, PURSUER, ROLES, ConfigError, GameConfig, PhysicsConfig  # noqa: E402
from ..core.game import BatchedGame, steering_action  # noqa: E402
from ..core.physics import SingleWorldSimulator  # noqa: E402

DEFAULT_TIME_LIMIT = 60.0        # s: the GA stages' 600-play games at T = 0.1 s
OBSERVATION_KEYS = ("delta", "delta_rate", "distance", "pose", "opponent_position")
OBSERVATION_SIZE = 8             # one agent's observation flattened: delta, delta_rate, distance, pose (3), opponent (2)


class Physics(mujoco.Physics):
    """The chase scene, with named accessors. Within `env.step` the task advances it (the game's
    simulator steps this very model and data, checking capture on every substep), and dm_control's
    own substep loop is not run; called directly, `step` integrates as usual."""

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


def observation_values(game: BatchedGame) -> list[float]:
    """Both agents' observations of game 0 as 16 floats, each agent's 8 laid out as its
    observation dict flattened: delta, delta_rate, distance, pose (3), opponent_position (2);
    the pursuer's first."""
    (delta_p, delta_e), (rate_p, rate_e) = game.delta[0].tolist(), game.delta_rate[0].tolist()
    distance = float(game.distance[0])
    (xp, yp, hp), (xe, ye, he) = game.simulator.poses[0].tolist()
    return [delta_p, rate_p, distance, xp, yp, hp, xe, ye, delta_e, rate_e, distance, xe, ye, he, xp, yp]


def _steering_value(name: str, value) -> float:
    """A steering action of shape (1,) (or a number) as a finite float, or steering_action's ValueError."""
    if type(value) is float:                 # the adapters' (checked already)
        if math.isfinite(value):
            return value
    elif type(value) is np.ndarray and value.shape == (1,) and value.dtype == np.float64:
        number = float(value[0])             # the common case, without steering_action's conversions
        if math.isfinite(number):
            return number
    return float(steering_action(name, value, (1,))[0])


@njit(cache=True)
def _pose_cars(qpos, qvel, poses, steering, roots, velocities, steers, spins, geometry, speeds):
    """Write both cars' kinematic poses (2, 3) into qpos / qvel: each free joint at its pose
    (CarIndex.write_pose's values), rolling at its speed, the front wheels at the Ackermann angles
    of steering (2,) (:func:`~pe_mujoco.core.scene.ackermann_angles`' operations).
    geometry (2, 3): wheelbase, track and wheel radius of each car."""
    for r in range(2):
        x, y, heading = poses[r, 0], poses[r, 1], poses[r, 2]
        q, v, speed = roots[r], velocities[r], speeds[r]
        qpos[q], qpos[q + 1], qpos[q + 2] = x, y, 0.0
        qpos[q + 3], qpos[q + 4], qpos[q + 5], qpos[q + 6] = math.cos(heading / 2), 0.0, 0.0, math.sin(heading / 2)
        qvel[v], qvel[v + 1] = speed * math.cos(heading), speed * math.sin(heading)
        for k in range(2, 6):
            qvel[v + k] = 0.0
        for k in range(spins.shape[1]):          # every wheel's spin joint (3 with a rigid rear axle)
            qvel[spins[r, k]] = speed / geometry[r, 2]
        wheelbase, track = geometry[r, 0], geometry[r, 1]
        tan_u = math.tan(steering[r])
        half = 0.5 * track * tan_u
        left = math.atan2(wheelbase * tan_u, wheelbase - half)
        right = math.atan2(wheelbase * tan_u, wheelbase + half)
        qpos[steers[r, 0]] = math.atan(math.tan(left))
        qpos[steers[r, 1]] = math.atan(math.tan(right))


class _KinematicScene:
    """Writes kinematic poses into a Physics' model and data: each car's free joint at its pose,
    rolling at its speed, the front wheels at the Ackermann angles of the commanded steering;
    then the positions that follow (mj_kinematics, mj_comPos, mj_camlight, mj_sensorPos), which
    is what rendering, the viewer and the Physics accessors read."""

    def __init__(self, model, game: GameConfig):
        self.model = model
        cars = [car_model.CarIndex(model, role) for role in ROLES]
        self.roots = np.array([car.qpos_root for car in cars], dtype=np.intp)
        self.velocities = np.array([car.qvel_root for car in cars], dtype=np.intp)
        self.steers = np.array([car.qpos_steer for car in cars], dtype=np.intp)
        self.spins = np.array([car.qvel_spin for car in cars], dtype=np.intp)
        self.geometry = np.array([[car.wheelbase, car.track, car.wheel_radius] for car in cars])
        self.speeds = np.array(game.speeds, dtype=float)

    def write(self, data, poses: np.ndarray, steering: np.ndarray) -> None:
        model = self.model
        _pose_cars(data.qpos, data.qvel, poses, steering, self.roots, self.velocities, self.steers, self.spins,
                   self.geometry, self.speeds)
        mj = car_model.mujoco
        mj.mj_kinematics(model, data)
        mj.mj_comPos(model, data)
        mj.mj_camlight(model, data)
        mj.mj_sensorPos(model, data)


def agent_observation_spec() -> collections.OrderedDict:
    """One agent's observation spec: OBSERVATION_KEYS, each a float64 array."""
    return collections.OrderedDict(
        delta=specs.BoundedArray((1,), np.float64, -np.pi, np.pi, name="delta"),
        delta_rate=specs.Array((1,), np.float64, name="delta_rate"),
        distance=specs.BoundedArray((1,), np.float64, 0.0, np.inf, name="distance"),
        pose=specs.Array((3,), np.float64, name="pose"),
        opponent_position=specs.Array((2,), np.float64, name="opponent_position"))


class Chase(base.Task):
    """Pursuer and evader; rewards by eq. (8); capture ends the episode with discount 0."""

    def __init__(self, mode: str = "kinematic", game: GameConfig | None = None, *,
                 pursuer_start=(0.0, 0.0, 0.0), evader_start=None, random=None, physics: PhysicsConfig | dict | None = None,
                 model=None):
        """`model`: in physics mode, the compiled scene the simulator starts on (the environment's
        `Physics` model; the task binds to whatever Physics it is given at each step)."""
        super().__init__(random=random)
        if random is None:
            self._random = None            # drawn from the OS at the first reset: each copy of the env its own
        self.game_config = game or GameConfig()
        self.mode = mode
        self.physics_config = PhysicsConfig.coerce(physics)
        simulator = (SingleWorldSimulator(self.game_config, self.physics_config, model=model)
                     if mode == "physics" else None)
        self.game = BatchedGame(self.game_config, 1, mode, self.physics_config, simulator=simulator)
        self.pursuer_start = self._check_start("pursuer_start", pursuer_start)
        self.evader_start = None if evader_start is None else self._check_start("evader_start", evader_start)
        self._steering = np.zeros(2)                   # this step's clipped steering, as the scene shows it
        self._game_steering = np.zeros((1, 2))         # what the game's one row is given (0 once it is over)
        self._limits = tuple(float(limit) for limit in self.game_config.steer_limits)
        self._scene = None                 # kinematic mode: the _KinematicScene of the Physics' model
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
        if self.mode == "physics":
            self._bind(physics)
        self.game.reset(evader[None, :], max_plays=max_plays, pursuer_starts=self.pursuer_start[None, :])
        self.game.last_reward[:] = 0.0
        self._steering[:] = 0.0
        self.failed = False
        self._write_scene(physics)

    def before_step(self, action, physics: Physics) -> None:
        if not isinstance(action, (list, tuple)) or len(action) != 2:
            raise ValueError("action must be a list of two arrays of shape (1,): [pursuer steering, evader steering]")
        pursuer = _steering_value("pursuer action", action[PURSUER])       # checked once, here
        evader = _steering_value("evader action", action[EVADER])
        pursuer_limit, evader_limit = self._limits
        pursuer = min(max(pursuer, -pursuer_limit), pursuer_limit)
        evader = min(max(evader, -evader_limit), evader_limit)
        steering = self._steering
        steering[0], steering[1] = pursuer, evader
        game = self.game
        if self.mode == "physics" and physics.data is not self._bound:
            self._bind(physics)
        rows = self._game_steering            # (1, 2), clipped (a finished game's is ignored)
        if game.done[0]:
            rows[0] = 0.0
        else:
            rows[0, 0], rows[0, 1] = pursuer, evader
        game.advance_checked(rows)
        if game.failed[0] and not self.failed:           # a diverged or invalid world: a failure, not a result
            self.failed = True
            warnings.warn(f"{game.failure_reason[0]}; the episode ends as a failure (not a result)", RuntimeWarning,
                          stacklevel=2)
        self._write_scene(physics)

    _bound = None            # physics mode: the Physics data wrapper the simulator was last bound to

    _random_from_os = False      # the start generator was drawn from the OS (never seeded)

    @property
    def random(self) -> np.random.RandomState:
        """The generator of the random starts: the seed given (`random=` at load, or reset's
        seed), else one drawn from the OS when first needed."""
        if self._random is None:
            self._random = np.random.RandomState()
            self._random_from_os = True
        return self._random

    def seed(self, seed) -> None:
        """Start the random starts' generator anew from `seed` (as `random=seed` at load)."""
        self._random = np.random.RandomState(seed)
        self._random_from_os = False

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state.pop("_bound", None)            # a copy binds afresh to its own Physics
        state["_scene"] = None               # and indexes its own model
        if self._random_from_os:             # unseeded: a copy draws its own (copies never play the same starts)
            state["_random"], state["_random_from_os"] = None, False
        return state

    def _bind(self, physics: Physics) -> None:
        """Physics mode: the simulator steps this Physics' own model and data (after a copy or
        a reload they are new objects)."""
        simulator = self.game.simulator
        model, data = physics.model.ptr, physics.data.ptr
        if self.mode == "physics" and (simulator.data is not data or simulator.model is not model):
            simulator.bind(model, data)
        self._bound = physics.data

    def _write_scene(self, physics: Physics) -> None:
        """Bring the scene to the game's state. Physics: it is the game's state already (the
        simulator left its positions consistent); only the clock is set to plays * T exactly.
        Kinematic: the car poses from the integrator and the wheels at the commanded steering,
        and the positions of everything (bodies, geoms, sites, cameras, lights, position
        sensors) that follow from them."""
        game = self.game
        if self.mode == "physics":
            game.simulator.data.time = game.plays * self.game_config.control_period
            return
        data, model = physics.data.ptr, physics.model.ptr
        scene = self._scene
        if scene is None or scene.model is not model:
            scene = self._scene = _KinematicScene(model, self.game_config)
        scene.write(data, game.simulator.poses[0], self._steering)
        data.time = game.plays * self.game_config.control_period

    # -- specs -----------------------------------------------------------------------------------
    def action_spec(self, physics: Physics):
        return [specs.BoundedArray((1,), np.float64, -limit, limit, name=f"{role}_steering")
                for role, limit in zip(ROLES, self.game_config.steer_limits)]

    def observation_spec(self, physics: Physics):
        return [agent_observation_spec(), agent_observation_spec()]

    def reward_spec(self):
        return [specs.Array((), np.float64, name=f"{role}_reward") for role in ROLES]

    # -- per step --------------------------------------------------------------------------------
    def get_observation(self, physics: Physics):
        """Each agent's OrderedDict of fresh arrays: non-overlapping views of one new buffer per
        step, laid out as :func:`observation_values`."""
        values = np.array(observation_values(self.game))
        return [collections.OrderedDict(zip(OBSERVATION_KEYS, (values[o:o + 1], values[o + 1:o + 2], values[o + 2:o + 3],
                                                               values[o + 3:o + 6], values[o + 6:o + 8])))
                for o in (0, OBSERVATION_SIZE)]

    def get_reward(self, physics: Physics):
        return self.game.last_reward[0].tolist()          # [pursuer, evader] of the last period

    def get_termination(self, physics: Physics):
        if self.game.captured[0]:
            return 0.0
        if self.failed:
            return 1.0
        return None


class ChaseEnvironment(control.Environment):
    """control.Environment with the two agents' reward spec, and a close that frees the simulator.
    A step is one control period of the task's game (`control_timestep()`), whatever the scene's
    MuJoCo timestep: dm_control's own substep loop is not run (physics mode checks that the
    timestep divides the period; kinematic mode never integrates the scene)."""

    def __init__(self, physics, task, *, time_limit: float = float("inf"), control_timestep: float):
        if isinstance(time_limit, bool) or not isinstance(time_limit, (int, float)) or not time_limit > 0:
            raise ConfigError(f"time_limit must be a number of seconds > 0 (inf: no limit), got {time_limit!r}")
        self._closed = False
        super().__init__(physics, task, time_limit=time_limit, n_sub_steps=1)
        self._control_timestep = float(control_timestep)
        self._step_limit = float("inf") if time_limit == float("inf") else time_limit / self._control_timestep

    def control_timestep(self):
        """The interval between agent actions in seconds: the game's control period T."""
        return self._control_timestep

    def reward_spec(self):
        return self.task.reward_spec()

    def reset(self):
        self._check_open("reset")
        return super().reset()

    def step(self, action):
        """One control period (control.Environment.step's order; the task advances the scene, so
        dm_control's substep loop is not run)."""
        self._check_open("step")
        if self._reset_next_step:
            return self.reset()
        reward, discount = self.advance(action)
        observation = self._task.get_observation(self._physics)
        if self._flat_observation:
            observation = control.flatten_observation(observation)
        if discount is not None:
            return dm_env.TimeStep(dm_env.StepType.LAST, reward, discount, observation)
        return dm_env.TimeStep(dm_env.StepType.MID, reward, 1.0, observation)

    def advance(self, action) -> tuple[list, float | None]:
        """:meth:`step` without building the observation: the period is played (the time limit,
        termination and automatic reset after the last step are the step's), and returns
        (reward [pursuer, evader], discount), discount None while the episode goes on. For
        adapters that read the game's state themselves (the Gymnasium and PettingZoo views);
        refused where step would start a new episode."""
        self._check_open("advance")
        if self._reset_next_step:
            raise RuntimeError("advance() after the last step or before reset(): call reset() first")
        task, physics = self._task, self._physics
        task.before_step(action, physics)
        task.after_step(physics)
        reward = task.get_reward(physics)
        self._step_count += 1
        discount = 1.0 if self._step_count >= self._step_limit else task.get_termination(physics)
        if discount is not None:
            self._reset_next_step = True
        return reward, discount

    def close(self) -> None:
        self._closed = True
        self.task.game.close()
        super().close()

    def _check_open(self, call: str) -> None:
        if self._closed:
            raise RuntimeError(f"{call}() after close(): this environment's simulator is freed; load a new one")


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
    check_keywords("suite.load", overrides, [*task_option_names(), "agent", "opponent"])
    if overrides.get("pursuers", 1) != 1 or overrides.get("evaders", 1) != 1:
        raise ConfigError("this is the 1v1 task; a team game (pursuers, evaders) loads with pe_mujoco.suite.load "
                          "or pe_mujoco.envs.team_chase.load_team")
    game = GameConfig(control_period=control_timestep, **overrides)
    physics = PhysicsConfig.coerce(physics)
    if model is None:
        simulated = car_model.physics_as_run(physics, game) if mode == "physics" else physics   # kinematic: never integrated
        model = car_model.compile_model(simulated, game)      # the one compile path (as the batched worlds)
    scene = Physics.from_model(mujoco.wrapper.MjModel(model))
    chase = Chase(mode, game, pursuer_start=pursuer_start, evader_start=evader_start, random=random, physics=physics,
                  model=scene.model.ptr)
    return ChaseEnvironment(scene, chase, time_limit=time_limit, control_timestep=control_timestep)


def task_option_names() -> tuple[str, ...]:
    """The keyword arguments the chase task takes: `suite.load`'s own ones and the GameConfig fields
    (control_period is set through control_timestep)."""
    own = [name for name, p in inspect.signature(load).parameters.items()
           if name not in ("task", "mode") and p.kind is not inspect.Parameter.VAR_KEYWORD]
    fields = [f.name for f in dataclasses.fields(GameConfig) if f.name != "control_period"]
    return tuple(dict.fromkeys(own + fields))         # pursuer_start is both: listed once


def check_keywords(caller: str, given, allowed) -> None:
    """TypeError naming each unknown keyword (with the nearest allowed one) and listing the allowed ones."""
    allowed = list(dict.fromkeys(allowed))
    unknown = [name for name in given if name not in allowed]
    if not unknown:
        return
    parts = []
    for name in unknown:
        near = difflib.get_close_matches(name, allowed, n=1)
        parts.append(f"{name!r}" + (f" (did you mean {near[0]!r}?)" if near else ""))
    raise TypeError(f"{caller}() got an unknown keyword argument {', '.join(parts)}; "
                    f"allowed: {', '.join(sorted(allowed))}")
