"""The `chase` domain for teams: n pursuers against m evaders as one dm_control task.

    env = suite.load(task="chase", mode="physics", pursuers=3, evaders=1)
    time_step = env.reset()
    time_step = env.step([np.zeros(1)] * 4)          # [pursuer_0, pursuer_1, pursuer_2, evader_0]

Agents in dm_control's soccer conventions, in the order [pursuers..., evaders...]: the action
spec, the observations and the rewards are lists of n + m. Each agent's observation dict keeps
the 1v1 keys, toward its assigned opponent (game.assignment): ``delta``, ``delta_rate``,
``distance``, ``pose``, ``opponent_position``; and adds what a team needs: ``alive`` (1 while the
robot is in the game) and ``others`` (n + m - 1, 4), every other robot in index order as
(x, y) in the agent's own frame, heading relative to its own, and 1 if it is in the game (0 for
a captured evader). A captured evader's own observation is zeros but ``pose``, and its reward 0.

``env.task.capture_times`` (m,): each evader's capture time, NaN while free;
``env.task.captured_by`` (m,): the pursuer that caught it, -1 while free. The episode ends
(discount 0) when the game does (game.end); a failure ends it with discount 1, as in 1v1.

Physics mode: ``env.physics`` IS the simulation (:class:`~pe_mujoco.core.team_physics.TeamPhysicsSimulator`
steps its model and data in place); the cars are ``pursuer_0`` ... and ``evader_0`` ...
(``env.physics.car_pose("pursuer_1")``). Kinematic mode writes the exact arcs' poses into the
scene after each step, as the 1v1 task does.
"""
from __future__ import annotations

import collections
import math
import warnings

import numpy as np
from dm_control import mujoco as dm_mujoco
from dm_control.suite import base
from dm_env import specs

from ..core import scene as car_model
from ..core.config import ConfigError, GameConfig, PhysicsConfig
from ..core.team_game import TeamGame
from ..core.team_physics import TeamPhysicsSimulator
from ..core.team_rules import robot_steer_limits
from .chase import DEFAULT_TIME_LIMIT, ChaseEnvironment, Physics, _steering_value, agent_observation_spec, check_keywords, task_option_names


class TeamPhysics(Physics):
    """The team scene, with named accessors for every car."""

    def robot_names(self) -> list[str]:
        names = [self.model.body(i).name for i in range(self.model.nbody)]
        return sorted({name.split("/")[0] for name in names if name.endswith("/chassis")},
                      key=lambda name: (not name.startswith("pursuer"), int(name.rsplit("_", 1)[1])))

    def distance(self, first: str = "pursuer_0", second: str = "evader_0") -> float:
        """Distance between two cars' reference points (eq. 2)."""
        return float(np.linalg.norm(self.car_pose(second)[:2] - self.car_pose(first)[:2]))


def egocentric_others(poses: np.ndarray, alive: np.ndarray, robot: int) -> np.ndarray:
    """(R - 1, 4): every other robot of poses (R, 3) in index order, as (x, y) in `robot`'s frame,
    heading relative to its own (wrapped to [-pi, pi)) and its in-game flag (alive (R,))."""
    x, y, heading = poses[robot]
    others = [s for s in range(poses.shape[0]) if s != robot]
    dx, dy = poses[others, 0] - x, poses[others, 1] - y
    cos, sin = math.cos(heading), math.sin(heading)
    relative = (poses[others, 2] - heading + math.pi) % (2 * math.pi) - math.pi
    return np.stack([cos * dx + sin * dy, -sin * dx + cos * dy, relative, alive[others].astype(float)], axis=1)


class TeamChase(base.Task):
    """n pursuers and m evaders; rewards by eq. (8) on each robot's assigned pair."""

    def __init__(self, mode: str = "kinematic", game: GameConfig | None = None, *, fixed_evaders: bool = False,
                 random=None, physics: PhysicsConfig | dict | None = None, model=None):
        """`game`: the team game, its starts included (game.pursuer_start: the pursuers' formation
        centre or poses); `fixed_evaders`: the evaders start at game.eval_evader_start every
        episode, else at random training starts (:meth:`TeamGame.random_starts`)."""
        super().__init__(random=random)
        if random is None:
            self._random = None
        self.game_config = game or GameConfig(pursuers=2)
        self.mode = mode
        self.physics_config = PhysicsConfig.coerce(physics)
        simulator = (TeamPhysicsSimulator(self.game_config, 1, self.physics_config, model=model)
                     if mode == "physics" else None)
        self.game = TeamGame(self.game_config, 1, mode, self.physics_config, simulator=simulator)
        self.fixed_evaders = fixed_evaders
        self.names = car_model.robot_names(self.game_config)
        self._limits = robot_steer_limits(self.game_config)
        self._steering = np.zeros((1, self.game_config.robots))
        self._scene = None
        self._bound = None
        self.failed = False

    @property
    def random(self) -> np.random.RandomState:
        if self._random is None:
            self._random = np.random.RandomState()
        return self._random

    def seed(self, seed) -> None:
        self._random = np.random.RandomState(seed)

    @property
    def capture_times(self) -> np.ndarray:
        """(m,) each evader's capture time in s, NaN while it is free."""
        return self.game.capture_time[0].copy()

    @property
    def captured_by(self) -> np.ndarray:
        """(m,) the pursuer that caught each evader, -1 while it is free."""
        return self.game.captured_by[0].copy()

    # -- episode -------------------------------------------------------------------------------
    episode_starts = None      # (1, R, 3) poses for the next episode only (the PettingZoo view's reset options)

    def initialize_episode(self, physics: TeamPhysics) -> None:
        if self.episode_starts is not None:
            starts = self.episode_starts
        elif self.fixed_evaders:
            starts = None
        else:
            starts = self.game.random_starts(np.random.default_rng(self.random.randint(2 ** 31)), count=1)
        if self.mode == "physics":
            self._bind(physics)
        self.game.reset(starts, max_plays=2 ** 62)         # the environment's time limit ends the episode
        self.game.last_reward[:] = 0.0
        self._steering[:] = 0.0
        self.failed = False
        self._write_scene(physics)

    def before_step(self, action, physics: TeamPhysics) -> None:
        robots = self.game_config.robots
        if not isinstance(action, (list, tuple)) or len(action) != robots:
            raise ValueError(f"action must be a list of {robots} arrays of shape (1,), one per agent {self.names}")
        steering = self._steering
        for r, (name, value) in enumerate(zip(self.names, action)):
            steering[0, r] = min(max(_steering_value(f"{name} action", value), -self._limits[r]), self._limits[r])
        if self.mode == "physics" and physics.data is not self._bound:
            self._bind(physics)
        game = self.game
        played = np.where(game.done[:, None] | np.c_[np.zeros((1, game.pursuers), bool), ~game.alive], 0.0, steering)
        game.advance_checked(played)
        if game.failed[0] and not self.failed:
            self.failed = True
            warnings.warn(f"{game.failure_reason[0]}; the episode ends as a failure (not a result)", RuntimeWarning,
                          stacklevel=2)
        self._write_scene(physics)

    def _bind(self, physics: TeamPhysics) -> None:
        simulator = self.game.simulator
        model, data = physics.model.ptr, physics.data.ptr
        if simulator.data is not data or simulator.model is not model:
            simulator.bind(model, data)
        self._bound = physics.data

    def _write_scene(self, physics: TeamPhysics) -> None:
        """Physics: the scene is the game's state; only the clock is set. Kinematic: every car at
        its exact pose with its front wheels at the commanded steering, and the positions that follow."""
        game, period = self.game, self.game_config.control_period
        data, model = physics.data.ptr, physics.model.ptr
        data.time = int(game.game_plays[0]) * period
        if self.mode == "physics":
            return
        if self._scene is None or self._scene[0] is not model:
            self._scene = (model, [car_model.CarIndex(model, name) for name in self.names])
        speeds = self.game.speeds
        for r, car in enumerate(self._scene[1]):
            x, y, heading = game.simulator.poses[0, r]
            car.write_pose(data.qpos, data.qvel, x, y, heading, speeds[r], self._steering[0, r])
        mujoco = car_model.mujoco
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        mujoco.mj_camlight(model, data)
        mujoco.mj_sensorPos(model, data)

    # -- specs -----------------------------------------------------------------------------------
    def action_spec(self, physics: TeamPhysics):
        return [specs.BoundedArray((1,), np.float64, -limit, limit, name=f"{name}_steering")
                for name, limit in zip(self.names, self._limits)]

    def observation_spec(self, physics: TeamPhysics):
        others = self.game_config.robots - 1

        def agent():                  # the 1v1 keys, and what a team needs
            spec = agent_observation_spec()
            spec["alive"] = specs.BoundedArray((1,), np.float64, 0.0, 1.0, name="alive")
            spec["others"] = specs.Array((others, 4), np.float64, name="others")
            return spec
        return [agent() for _ in self.names]

    def reward_spec(self):
        return [specs.Array((), np.float64, name=f"{name}_reward") for name in self.names]

    # -- per step --------------------------------------------------------------------------------
    def get_observation(self, physics: TeamPhysics):
        game, n = self.game, self.game_config.pursuers
        poses = game.simulator.poses[0]
        alive = np.concatenate([np.ones(n, bool), game.alive[0]])
        observations = []
        for r in range(self.game_config.robots):
            opponent = game.target[0, r] + (n if r < n else 0)
            observations.append(collections.OrderedDict(
                delta=np.array([game.delta[0, r]]), delta_rate=np.array([game.delta_rate[0, r]]),
                distance=np.array([game.distance[0, r]]), pose=poses[r].copy(),
                opponent_position=poses[opponent, :2].copy() if alive[r] else np.zeros(2),
                alive=np.array([float(alive[r])]), others=egocentric_others(poses, alive, r)))
        return observations

    def get_reward(self, physics: TeamPhysics):
        return self.game.last_reward[0].tolist()

    def get_termination(self, physics: TeamPhysics):
        if self.failed:
            return 1.0
        if self.game.done[0]:
            return 0.0
        return None


def load_team(mode: str = "kinematic", *, pursuer_start=(0.0, 0.0, 0.0), evader_start=None,
              time_limit: float = DEFAULT_TIME_LIMIT, control_timestep: float = 0.1, random=None,
              physics: PhysicsConfig | dict | None = None, model=None, **overrides) -> ChaseEnvironment:
    """The team task (:mod:`pe_mujoco.envs.team_chase`) for game.pursuers against game.evaders,
    1 and 1 included (`load` gives the 1v1 task there): pursuer_start and evader_start each one
    pose (x, y, theta) (a formation's centre) or a list of one pose per member; evader_start
    None: random training starts each episode."""
    check_keywords("suite.load", overrides, [*task_option_names(), "agent", "opponent"])
    starts = {"pursuer_start": pursuer_start}
    if evader_start is not None and "eval_evader_start" in overrides:
        raise ValueError("give the evaders' start as evader_start or eval_evader_start, not both")
    if evader_start is None and "eval_evader_start" in overrides:    # the config's evaluation start, every episode
        evader_start = overrides.pop("eval_evader_start")
    if evader_start is not None:
        try:
            evader = np.asarray(evader_start, dtype=float)
        except (TypeError, ValueError):
            raise ConfigError(f"evader_start must be one pose (x, y, theta) or a list of one (x, y) or (x, y, theta) per "
                              f"evader, of finite numbers; got {evader_start!r}") from None
        if not np.isfinite(evader).all():
            raise ConfigError(f"evader_start must be finite (no NaN or inf), got {evader_start!r}")
        if evader.shape in ((3,), (1, 3)):               # one pose: the evaders' formation centre and heading
            evader = evader.reshape(3)
            starts.update(eval_evader_start=tuple(evader[:2]), evader_heading=float(evader[2]))
        else:
            starts["eval_evader_start"] = evader_start
    game = GameConfig(control_period=control_timestep, **starts, **overrides)
    physics = PhysicsConfig.coerce(physics)
    if model is None:
        simulated = car_model.physics_as_run(physics, game) if mode == "physics" else physics
        model = car_model.compile_team_model(simulated, game)
    scene = TeamPhysics.from_model(dm_mujoco.wrapper.MjModel(model))
    task = TeamChase(mode, game, fixed_evaders=evader_start is not None, random=random, physics=physics,
                     model=scene.model.ptr)
    return ChaseEnvironment(scene, task, time_limit=time_limit, control_timestep=control_timestep)
