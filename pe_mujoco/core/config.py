"""Parameters of record (paper section VI, Table I) and the scale presets, validated.

Every value can be overridden; invalid values raise :class:`ConfigError`, which names
the parameter and what is allowed.
"""
from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass, field
from typing import Any

from .errors import ConfigError

PURSUER, EVADER = 0, 1
ROLES = ("pursuer", "evader")




MAX_SOLVER_ITERATIONS = 100_000     # physics.solver_iterations at most (far beyond any that converges)
MAX_DRIVE_TIME_CONSTANT_S = 1.0     # chassis_mass / drive_kv at most: the drive reaches its speed in seconds


def _check_positive(name: str, value: Any) -> None:
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value) or value <= 0:
        raise ConfigError(f"{name} must be a finite number > 0, got {value!r}")


def _check_count(name: str, value: Any, minimum: int = 1) -> None:
    if not isinstance(value, int) or isinstance(value, bool) or value < minimum:
        raise ConfigError(f"{name} must be an integer >= {minimum}, got {value!r}")


def _check_probability(name: str, value: Any) -> None:
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not (0.0 <= value <= 1.0):
        raise ConfigError(f"{name} must be a probability in [0, 1], got {value!r}")


def _check_finite(name: str, value: Any) -> None:
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
        raise ConfigError(f"{name} must be a finite number, got {value!r}")


def _is_pose(value) -> bool:
    return len(value) > 0 and not isinstance(value[0], (tuple, list))


def _start_field(name: str, value, size: int, members: int):
    """A start as stored: one pose of `size` numbers (or 3 where size is 2: an evader's heading),
    or, for a team of `members`, a tuple of one pose for each member."""
    try:
        value = tuple(tuple(float(v) for v in pose) if isinstance(pose, (tuple, list)) else pose for pose in value)
    except (TypeError, ValueError):
        raise ConfigError(f"game.{name} must be a pose or a list of poses, got {value!r}") from None
    poses = (value,) if _is_pose(value) else value
    allowed = (size,) if size == 3 or _is_pose(value) else (2, 3)      # a listed evader may give its heading
    for pose in poses:
        if not isinstance(pose, tuple) or len(pose) not in allowed or not all(
                isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in pose):
            shape = "(x, y, theta)" if size == 3 else "(x, y) (or, listed, (x, y, theta))"
            raise ConfigError(f"game.{name} must be {shape} of finite numbers, or a list of {members} of them, got {value!r}")
    if _is_pose(value):
        return value
    if len(poses) == 1:
        return poses[0]
    if len(poses) != members:
        raise ConfigError(f"game.{name} lists {len(poses)} poses but the team has {members} "
                          f"member{'s' if members != 1 else ''}")
    return poses


def _formation(start, members: int, spacing: float, heading: float | None = None) -> tuple:
    """`members` poses: line abreast around the pose `start`, or the list `start` itself."""
    if not _is_pose(start):
        return tuple((p[0], p[1], p[2] if len(p) == 3 else heading) for p in start)
    x, y, theta = start[0], start[1], start[2]
    poses = []
    for k in range(members):
        offset = ((members - 1) / 2.0 - k) * spacing             # member 0 on the left of the heading
        poses.append((x - offset * math.sin(theta), y + offset * math.cos(theta), theta))
    return tuple(poses)


@dataclass(frozen=True)
class GameConfig:
    """The pursuit-evasion game of eq. (1)-(2) with the paper's values (section VI)."""

    pursuer_speed: float = 1.0          # V_p [m/s]
    evader_speed: float = 0.5           # V_e [m/s]
    pursuer_wheelbase: float = 1.0      # R_p of eq. (1) [m]
    evader_wheelbase: float = 1.0       # R_e of eq. (1) [m]
    pursuer_steer_limit: float = 0.5    # u_p in [-0.5, 0.5] rad
    evader_steer_limit: float = 1.0     # u_e in [-1, 1] rad
    capture_radius: float = 0.10        # l of eq. (2) [m]
    control_period: float = 0.1         # T [s]; not stated in the paper
    pursuer_start: tuple[float, float, float] = (0.0, 0.0, 0.0)   # (x, y, theta)
    evader_heading: float = 0.0         # theta_e at every start
    eval_evader_start: tuple[float, float] = (6.0, 7.0)
    # Training starts: evader at bearing ~ U[-pi, pi), distance ~ U[lo, hi] from the pursuer.
    train_start_distance: tuple[float, float] = (2.0, 10.0)
    # The reward of a period (core/period.py), an ablation: "paper" = eq. (8); "difference" = the
    # difference of successive eq. (8) values, r'_{t+1} = r_{t+1} - r_t with r_0 = 0 at a start.
    reward: str = "paper"
    # Teams (n pursuers against m evaders; core/team_game.py). At 1 and 1 the game is the paper's.
    pursuers: int = 1                   # n
    evaders: int = 1                    # m
    end: str = "all"                    # "all": the game ends when every evader is captured; "first": at the first capture
    assignment: str = "nearest"         # which opponent each robot observes and is rewarded against (ASSIGNMENTS)
    formation_spacing: float = 2.0      # m between team members of the default formation (line abreast)
    # per-member values of a team's role parameters, one for each member; () = the role's value for every member
    pursuer_speeds: tuple[float, ...] = ()
    evader_speeds: tuple[float, ...] = ()
    pursuer_wheelbases: tuple[float, ...] = ()
    evader_wheelbases: tuple[float, ...] = ()
    pursuer_steer_limits: tuple[float, ...] = ()
    evader_steer_limits: tuple[float, ...] = ()

    REWARDS = ("paper", "difference")   # not a field: the options of `reward`
    ENDS = ("all", "first")
    ASSIGNMENTS = ("nearest", "fixed", "balanced")
    MAX_TEAM = 8                        # robots per team at most
    TEAM_FIELDS = ("pursuers", "evaders", "end", "assignment", "formation_spacing", "pursuer_speeds", "evader_speeds",
                   "pursuer_wheelbases", "evader_wheelbases", "pursuer_steer_limits", "evader_steer_limits")

    def __post_init__(self) -> None:
        if self.reward not in self.REWARDS:
            raise ConfigError(f"game.reward must be one of {list(self.REWARDS)}, got {self.reward!r}")
        for name in ("pursuer_speed", "evader_speed", "pursuer_wheelbase", "evader_wheelbase",
                     "capture_radius", "control_period"):
            _check_positive(name, getattr(self, name))
        for name in ("pursuer_steer_limit", "evader_steer_limit"):
            value = getattr(self, name)
            _check_positive(name, value)
            if value >= math.pi / 2:
                raise ConfigError(f"{name} must be in (0, pi/2) rad (a non-empty steering range), got {value!r}")
        _check_finite("evader_heading", self.evader_heading)
        for name in ("pursuers", "evaders"):
            value = getattr(self, name)
            if not isinstance(value, numbers.Integral) or isinstance(value, bool) or not 1 <= value <= self.MAX_TEAM:
                raise ConfigError(f"game.{name} must be an integer in [1, {self.MAX_TEAM}], got {value!r}")
            object.__setattr__(self, name, int(value))
        if self.end not in self.ENDS:
            raise ConfigError(f"game.end must be one of {list(self.ENDS)}, got {self.end!r}")
        if self.assignment not in self.ASSIGNMENTS:
            raise ConfigError(f"game.assignment must be one of {list(self.ASSIGNMENTS)}, got {self.assignment!r}")
        _check_positive("formation_spacing", self.formation_spacing)
        for role, members in (("pursuer", self.pursuers), ("evader", self.evaders)):
            for kind in ("speeds", "wheelbases", "steer_limits"):
                name = f"{role}_{kind}"
                values = tuple(getattr(self, name))
                object.__setattr__(self, name, values)
                if not values:
                    continue
                if members == 1:
                    single = f"game.{role}_{kind[:-1]}" if kind != "steer_limits" else f"game.{role}_steer_limit"
                    raise ConfigError(f"game.{name} is for a team of several {role}s: with one {role}, leave it "
                                      f"empty and set {single}")
                if len(values) != members:
                    raise ConfigError(f"game.{name} gives one value for each of the {members} {role}s, got {len(values)}")
                for value in values:
                    _check_positive(f"game.{name}", value)
                    if kind == "steer_limits" and value >= math.pi / 2:
                        raise ConfigError(f"game.{name} must be in (0, pi/2) rad, got {value!r}")
        # a start is one pose, or (teams) one pose for each member: a list of one is the pose itself
        object.__setattr__(self, "pursuer_start", _start_field("pursuer_start", self.pursuer_start, 3, self.pursuers))
        object.__setattr__(self, "eval_evader_start",
                           _start_field("eval_evader_start", self.eval_evader_start, 2, self.evaders))
        low, high = self.train_start_distance
        if not (math.isfinite(low) and math.isfinite(high) and 0 < low <= high):
            raise ConfigError(f"train_start_distance must be (low, high) with 0 < low <= high, got {self.train_start_distance!r}")

    @property
    def is_team(self) -> bool:
        """More than one robot in a role: the game of :class:`~pe_mujoco.core.team_game.TeamGame`."""
        return self.pursuers != 1 or self.evaders != 1

    @property
    def robots(self) -> int:
        """R = n + m, the robot axis [pursuers..., evaders...]."""
        return self.pursuers + self.evaders

    def start_poses(self) -> tuple[tuple[float, float, float], ...]:
        """(n + m) poses (x, y, theta) of the evaluation start, [pursuers..., evaders...].

        A role's start given as one pose is its formation's centre: the members line abreast,
        formation_spacing apart across the heading (member 0 on the left), all with that heading.
        The evaders' centre is eval_evader_start with heading evader_heading. A list of poses
        places each member (an evader's (x, y) takes evader_heading)."""
        return (_formation(self.pursuer_start, self.pursuers, self.formation_spacing)
                + _formation((*self.eval_evader_start[:2], self.evader_heading) if _is_pose(self.eval_evader_start)
                             else self.eval_evader_start, self.evaders, self.formation_spacing, self.evader_heading))

    def robot_values(self, kind: str) -> tuple[float, ...]:
        """(n + m) each robot's "speed", "wheelbase" or "steer_limit", [pursuers..., evaders...]: its
        role's value, or its own from the per-member lists (game.pursuer_speeds, ...)."""
        values = []
        for role, members in (("pursuer", self.pursuers), ("evader", self.evaders)):
            own = getattr(self, f"{role}_{kind}s")
            values += list(own) if own else [getattr(self, f"{role}_{kind}")] * members
        return tuple(values)

    @property
    def speeds(self) -> tuple[float, float]:
        return (self.pursuer_speed, self.evader_speed)

    @property
    def wheelbases(self) -> tuple[float, float]:
        return (self.pursuer_wheelbase, self.evader_wheelbase)

    @property
    def steer_limits(self) -> tuple[float, float]:
        return (self.pursuer_steer_limit, self.evader_steer_limit)

    @property
    def max_closing_distance(self) -> float:
        """Delta D_max = (V_p + V_e) T, eq. (7)."""
        return (self.pursuer_speed + self.evader_speed) * self.control_period

    @property
    def pursuer_min_turn_radius(self) -> float:
        return self.pursuer_wheelbase / math.tan(self.pursuer_steer_limit)


@dataclass(frozen=True)
class QLambdaConfig:
    """Phase 1, Algorithm 1 (section VI)."""

    episodes: int = 1000
    max_plays: int = 6000
    discount: float = 0.8               # gamma
    trace_decay: float = 0.3            # lambda
    epsilon_start: float = 0.2          # eq. (22): eps = eps0 - eps0 * i / episodes
    state_limit: float = 1.0            # delta and delta_rate clipped to [-1, 1]
    state_step: float = 0.2             # 11 values per input, 121 states
    action_step: float = 0.1            # 11 pursuer, 21 evader actions
    trace_floor: float = 1e-16          # traces below this are dropped (exact to float64 rounding)
    # The learning rate, an ablation: "episode" = alpha = 1/i in episode i (eq. 21, the paper);
    # "play" = alpha = 1/t at the t-th play counted over all episodes so far (t >= 1).
    alpha_schedule: str = "episode"
    # Team games: "team" = one table per role, updated by every member's transitions (each member
    # with its own trace over it); "robot" = one table per robot. (1v1: the same.)
    sharing: str = "team"

    ALPHA_SCHEDULES = ("episode", "play")   # not a field: the options of `alpha_schedule`
    SHARINGS = ("team", "robot")

    def __post_init__(self) -> None:
        if self.alpha_schedule not in self.ALPHA_SCHEDULES:
            raise ConfigError(f"qlambda.alpha_schedule must be one of {list(self.ALPHA_SCHEDULES)}, "
                              f"got {self.alpha_schedule!r}")
        if self.sharing not in self.SHARINGS:
            raise ConfigError(f"qlambda.sharing must be one of {list(self.SHARINGS)}, got {self.sharing!r}")
        _check_count("qlambda.episodes", self.episodes)
        _check_count("qlambda.max_plays", self.max_plays)
        _check_probability("qlambda.discount", self.discount)
        _check_probability("qlambda.trace_decay", self.trace_decay)
        _check_probability("qlambda.epsilon_start", self.epsilon_start)
        for name in ("state_limit", "state_step", "action_step"):
            _check_positive(f"qlambda.{name}", getattr(self, name))
        _check_positive("qlambda.trace_floor", self.trace_floor)
        if self.discount >= 1.0:
            raise ConfigError(f"qlambda.discount must be in [0, 1) so that |Q| <= 1/(1-gamma), got {self.discount!r}")


@dataclass(frozen=True)
class GAConfig:
    """One genetic-algorithm run (Table I). The paper leaves the last three open, and how the
    reported controller is chosen from the final population:

    select = "validation" (default): the best `candidates` of each final population (ranked by
        the last fitness; stage 1: by MSE) play a round robin against the opposing population's
        best `candidates`, from `validation_starts` random starts (the training distribution,
        drawn from a stream of their own, never the training's nor the held-out evaluation's),
        `plays` periods each; the candidate with the best mean fitness (stage 1 and 2: capture
        time, the reward-based GA: its eq. (8) reward) is reported. Training is unchanged: only
        which controller is reported (and saved) differs.
    select = "last": index 0 of the last generation's ranking (one game against one opponent).
    "validation" is the default as measured by `reproduce --seeds 10` (paper scale, kinematic, paired
    on the same training runs): the reward-based GA's pursuer catches the classical evader from all
    held-out starts in 10 of 10 seeds (last: 8 of 10), QLBGFC's pursuer is faster in 8 of 10 seeds,
    and QLBGFC's evader is caught less often in 5 seeds, more often in 1.
    """

    iterations: int
    population: int
    plays: int = 600
    crossover_prob: float = 0.2
    mutation_prob: float = 0.1
    parent_fraction: float = 0.5        # share of the sorted population kept as parents (elitist)
    mutation_scale: float = 0.1         # Gaussian mutation std as a fraction of each gene's range
    select: str = "validation"          # how the reported controller is chosen: "validation" or "last"
    candidates: int = 10                # validation: the best this many of each population (at most the parents)
    validation_starts: int = 20         # validation: starts each candidate pair plays from

    def __post_init__(self) -> None:
        _check_count("ga.iterations", self.iterations)
        _check_count("ga.population", self.population, minimum=2)
        _check_count("ga.plays", self.plays)
        _check_probability("ga.crossover_prob", self.crossover_prob)
        _check_probability("ga.mutation_prob", self.mutation_prob)
        _check_probability("ga.parent_fraction", self.parent_fraction)
        if self.parent_fraction * self.population < 1:
            raise ConfigError(f"ga.parent_fraction * ga.population must keep at least one parent, got {self.parent_fraction!r}")
        _check_positive("ga.mutation_scale", self.mutation_scale)
        if self.select not in ("validation", "last"):
            raise ConfigError(f"ga.select (stage1.select, stage2.select, reward_ga.select) must be one of "
                              f"['validation', 'last'], got {self.select!r}")
        _check_count("ga.candidates", self.candidates)
        _check_count("ga.validation_starts", self.validation_starts)


@dataclass(frozen=True)
class PhysicsConfig:
    """MuJoCo options of physics mode (kinematic mode ignores them); saved in every config.json
    and set by ``--set physics.NAME=VALUE`` (``--set physics.preset=exact`` starts from a preset).

    The defaults are the cheapest model measured to keep every fidelity bound of
    :mod:`pe_mujoco.study.studies.fidelity` at the paper's speeds (`pe-mujoco models` measures the table):
    a 20 ms step (5 per control period), impratio 1 and softer steering servos. The model of
    earlier releases (10 ms, impratio 10, stiffer servos), as exact where tyres grip at twice the cost
    (and not right where they slide), is the preset "exact" (:data:`PHYSICS_PRESETS`). Where a car's full-lock circle needs more grip than
    that step resolves, ``sliding`` (default "refine") runs a finer step (:meth:`for_game`,
    :data:`SLIDING_STEPS`), so that a run gives the steady state of the preset "converged". With no
    ``drive_force_limit`` the rear drive is a velocity servo that holds the wheels' speed whatever
    the grip: on low grip at a high lateral demand the car spins out, as a real one would at that wheel
    speed. The car geometry (wheelbase) and speed come from GameConfig; these are the physical
    properties that the ideal model leaves out. A limit of None means none (an unlimited steering
    rate or drive force).
    """

    timestep: float = 0.02              # s; control_period / timestep must be a whole number
    collide_cars: bool = False          # chassis-chassis contact (which then also counts as capture)
    threads: int = 0                    # mujoco.batch thread pool; 0 = all cores (results do not depend on it)
    friction: float = 1.2               # tyre-floor sliding (Coulomb) coefficient mu
    chassis_mass: float = 20.0          # kg (the whole car: this + 6.9 kg of wheels, knuckles and nose)
    steer_rate_limit: float | None = None    # rad/s: the steering angle u cannot change faster (None: no limit)
    drive_force_limit: float | None = None   # N at the rear axle (None: no limit; acceleration <= F / mass)
    steer_kp: float = 200.0             # front-wheel position servos: stiffness [N m / rad]
    steer_kv: float = 12.0              # and damping [N m s / rad]
    drive_kv: float = 2000.0            # rear-axle velocity servo gain [N / (m/s)]
    # the model's cost against its fidelity (`pe-mujoco models` measures both for each choice)
    cone: str = "elliptic"              # friction cone of the tyre contacts: elliptic or pyramidal
    impratio: float = 1.0               # frictional-to-normal constraint impedance ratio (>= 1)
    solver_iterations: int = 100        # MuJoCo's Newton solver: iterations at most
    solver_tolerance: float = 1e-8      # and its tolerance (0: always run every iteration)
    wheel_geometry: str = "sphere"      # collision wheels: sphere (one point contact) or cylinder
    rear_axle: str = "differential"     # two rear wheels on a differential, or one rigid axle (a body and joint fewer)
    # where a car's full-lock circle needs more grip than the step resolves (SLIDING_STEPS): "refine" steps
    # at the finer step the rule gives (a notice says so), "refuse" raises a ConfigError naming the options,
    # "allow" keeps `timestep` as it is (wrong where tyres slide: `pe-mujoco models` measures how wrong)
    sliding: str = "refine"

    CONES = ("elliptic", "pyramidal")            # not fields: the options of cone, wheel_geometry, rear_axle, sliding
    WHEEL_GEOMETRIES = ("sphere", "cylinder")
    REAR_AXLES = ("differential", "rigid")
    SLIDINGS = ("refine", "refuse", "allow")

    def __post_init__(self) -> None:
        for name, allowed in (("cone", self.CONES), ("wheel_geometry", self.WHEEL_GEOMETRIES),
                              ("rear_axle", self.REAR_AXLES), ("sliding", self.SLIDINGS)):
            if getattr(self, name) not in allowed:
                raise ConfigError(f"physics.{name} must be one of {list(allowed)}, got {getattr(self, name)!r}")
        _check_count("physics.solver_iterations", self.solver_iterations)
        if self.solver_iterations > MAX_SOLVER_ITERATIONS:             # MuJoCo's own field is a C int
            raise ConfigError(f"physics.solver_iterations must be an integer in [1, {MAX_SOLVER_ITERATIONS}], "
                              f"got {self.solver_iterations!r}")
        if not isinstance(self.impratio, (int, float)) or isinstance(self.impratio, bool) or not 1.0 <= self.impratio < math.inf:
            raise ConfigError(f"physics.impratio must be a finite number >= 1, got {self.impratio!r}")
        if (not isinstance(self.solver_tolerance, (int, float)) or isinstance(self.solver_tolerance, bool)
                or not 0.0 <= self.solver_tolerance < 1.0):
            raise ConfigError(f"physics.solver_tolerance must be a number in [0, 1), got {self.solver_tolerance!r}")
        _check_positive("physics.timestep", self.timestep)
        if not isinstance(self.collide_cars, bool):
            raise ConfigError(f"physics.collide_cars must be true or false, got {self.collide_cars!r}")
        _check_count("physics.threads", self.threads, minimum=0)
        for name in ("friction", "chassis_mass", "steer_kp", "steer_kv", "drive_kv"):
            _check_positive(f"physics.{name}", getattr(self, name))
        if self.chassis_mass / self.drive_kv > MAX_DRIVE_TIME_CONSTANT_S:
            raise ConfigError(f"physics.drive_kv = {self.drive_kv:g} N/(m/s) cannot hold a car's speed: its time constant "
                              f"chassis_mass / drive_kv = {self.chassis_mass / self.drive_kv:.3g} s is over "
                              f"{MAX_DRIVE_TIME_CONSTANT_S:g} s; set physics.drive_kv >= "
                              f"{self.chassis_mass / MAX_DRIVE_TIME_CONSTANT_S:g}")
        for name in ("steer_rate_limit", "drive_force_limit"):
            value = getattr(self, name)
            if value is not None:
                if not isinstance(value, (int, float)) or isinstance(value, bool) or not value > 0:
                    raise ConfigError(f"physics.{name} must be a number > 0, or null (no limit), got {value!r}")
                if math.isinf(value):       # inf means no limit; stored as None so config.json stays JSON
                    object.__setattr__(self, name, None)

    def substeps(self, control_period: float) -> int:
        """MuJoCo steps per control period, or a ConfigError naming physics.timestep."""
        ratio = control_period / self.timestep
        if self.timestep > control_period or abs(ratio - round(ratio)) > 1e-9:
            raise ConfigError(f"physics.timestep must divide game.control_period = {control_period:g} s into a whole "
                              f"number of steps, got {self.timestep!r}")
        return int(round(ratio))

    def demand(self, game: GameConfig) -> tuple[float, str]:
        """(the largest lateral demand of either car's full-lock circle at its speed over what friction
        gives, v^2 tan(u_max) / (L mu g); that car's role)."""
        if game.is_team:                 # every car of a team (each may have its own speed, limit and wheelbase)
            roles = [f"pursuer_{i}" for i in range(game.pursuers)] + [f"evader_{j}" for j in range(game.evaders)]
            cars = zip(game.robot_values("speed"), game.robot_values("steer_limit"), game.robot_values("wheelbase"), roles)
        else:
            cars = zip(game.speeds, game.steer_limits, game.wheelbases, ROLES)
        ratios = [(speed ** 2 * math.tan(limit) / (wheelbase * self.friction * G), role)
                  for speed, limit, wheelbase, role in cars]
        return max(ratios)

    def sliding_needs(self, game: GameConfig) -> tuple[float, float]:
        """(the coarsest step, the least impratio) that give the converged steady state (within 5% of its radius
        and speed, measured by `pe-mujoco models` on its grid) at this game's lateral demand (:data:`SLIDING_STEPS`)."""
        demand, _ = self.demand(game)
        return next((step, impratio) for limit, step, impratio in SLIDING_STEPS if demand <= limit)

    def for_game(self, game: GameConfig) -> PhysicsConfig:
        """These options as a run of `game` steps them. Where :meth:`sliding_needs` asks for a finer step or a
        higher impratio than these: with sliding = "refine", the largest step that divides the control period
        and is no coarser than the one needed, and that impratio; with "refuse", a ConfigError naming the options
        to set; with "allow" (and everywhere else), the options as they are."""
        step, impratio = self.sliding_needs(game)
        if self.sliding == "allow" or (self.timestep <= step * (1 + 1e-9) and self.impratio >= impratio):
            return self
        finer = min(self.timestep, game.control_period / math.ceil(game.control_period / step - 1e-9))
        harder = max(self.impratio, impratio)
        if self.sliding == "refuse":
            demand, role = self.demand(game)
            raise ConfigError(f"physics.sliding = refuse: the {role}'s full-lock circle needs v^2 tan(u)/L = "
                              f"{demand:.2f} x mu g at physics.friction = {self.friction:g}, where a {self.timestep * 1000:g} "
                              f"ms step at impratio {self.impratio:g} is wrong: set physics.timestep={finer:g} and "
                              f"physics.impratio={harder:g} (or physics.sliding=refine to run so, physics.sliding=allow "
                              f"to run as configured)")
        return dataclasses.replace(self, timestep=finer, impratio=harder)

    def sliding_notice(self, game: GameConfig) -> str | None:
        """One line saying what :meth:`for_game` changes (None: nothing)."""
        resolved = self.for_game(game)
        if resolved == self:
            return None
        demand, role = self.demand(game)
        return (f"physics.sliding = refine: the {role}'s full-lock circle needs {demand:.2f} x mu g at physics.friction = "
                f"{self.friction:g}, so this run steps at {resolved.timestep * 1000:g} ms, impratio {resolved.impratio:g} "
                f"instead of {self.timestep * 1000:g} ms, impratio {self.impratio:g} ({self.timestep / resolved.timestep:.3g}x "
                f"the MuJoCo steps; physics.sliding=allow runs as configured, which is wrong there)")

    @classmethod
    def preset(cls, name: str, **changes) -> PhysicsConfig:
        """The named preset of :data:`PHYSICS_PRESETS` ("default", "exact" or "converged") with `changes` on top."""
        if not isinstance(name, str) or name not in PHYSICS_PRESETS:
            raise ConfigError(f"physics.preset must be one of {list(PHYSICS_PRESETS)}, got {name!r}")
        return cls(**{**PHYSICS_PRESETS[name], **changes})

    @classmethod
    def coerce(cls, value: PhysicsConfig | dict | None) -> PhysicsConfig:
        """A PhysicsConfig from itself, a dict of its fields (unknown names refused; "preset": a
        named starting point for the others) or None (defaults)."""
        if value is None:
            return cls()
        if isinstance(value, cls):
            return value
        if isinstance(value, dict):
            known = {f.name for f in dataclasses.fields(cls)}
            unknown = sorted(set(value) - known - {"preset"})
            if unknown:
                raise ConfigError(f"unknown physics parameter(s) {unknown}; allowed: {sorted(known | {'preset'})}")
            fields = {k: v for k, v in value.items() if k != "preset"}
            return cls.preset(value["preset"], **fields) if "preset" in value else cls(**fields)
        raise ConfigError(f"physics must be a PhysicsConfig, a dict of its fields or None, got {type(value).__name__}")


G = 9.81                 # m/s^2

# Named physics models: "default" is PhysicsConfig(); "exact" the earlier default, closest to eq. (1)
# where the tyres grip (10 ms steps, impratio 10, stiff steering servos) at twice the cost, and less
# right than the default where they slide (as run, wrong at 4 of the grid's 200 points); "converged"
# the reference of `pe-mujoco models` where they slide (0.125 ms, impratio 10; at 1 ms four of its drifts
# on mu <= 0.2 were spin-outs and one unsteady).
# `pe-mujoco models --part steady --check` (MuJoCo 4.1.0): at half its step 197 of the grid's 200
# steady states keep their kind within 5% (188 within 1%; one spin-out's radius moves 9.6%); at
# impratio 100, 195 (186 within 1%), the drift at mu = 0.1, 3 m/s, u = 0.3 spinning out again (at
# impratio 100 and 0.0625 ms it drifts: stiffer friction needs a finer step).
PHYSICS_PRESETS: dict[str, dict[str, Any]] = {
    "default": {},
    "exact": {"timestep": 0.01, "impratio": 10.0, "steer_kp": 400.0, "steer_kv": 20.0},
    "converged": {"timestep": 0.000125, "impratio": 10.0},
}

# The sliding rule (physics.sliding): (the lateral demand v^2 tan(u_max) / (L mu g) of the more demanding car's
# full-lock circle, at most; the coarsest step and the least impratio that give the converged steady state
# there, within 5% of its radius and speed at every point of `pe-mujoco models`' grid, MuJoCo 4.1.0). Each
# level is the coarsest of 20, 2, 1, 0.5 and 0.25 ms that is right at every grid point up to its demand:
# 20 ms up to 0.74 mu g (wrong from 1.11; the rule keeps it to 0.5 for a margin), 2 ms up to 1.25 (wrong from
# 2.23), 0.5 ms up to 2.23 (wrong from 2.51); the limits of 1.5 and 2.3 lie in those gaps of the grid.
# Above that only the reference's own step: at 0.25 ms the unlimited drive still spins the pursuer out at
# mu = 0.1, 3 m/s, u = 0.3 and at mu = 0.2, 4 m/s, u = 0.3, where converged physics drifts on the friction circle.
SLIDING_STEPS: tuple[tuple[float, float, float], ...] = ((0.5, math.inf, 1.0), (1.5, 0.002, 10.0), (2.3, 0.0005, 10.0),
                                                         (math.inf, 0.000125, 10.0))


@dataclass(frozen=True)
class RunConfig:
    """Everything one `reproduce` run needs; written to the run's folder."""

    game: GameConfig = field(default_factory=GameConfig)
    qlambda: QLambdaConfig = field(default_factory=QLambdaConfig)
    stage1: GAConfig = field(default_factory=lambda: GAConfig(iterations=300, population=200, plays=600))
    stage2: GAConfig = field(default_factory=lambda: GAConfig(iterations=200, population=100, plays=600, mutation_scale=0.05))
    reward_ga: GAConfig = field(default_factory=lambda: GAConfig(iterations=500, population=200, plays=600))
    physics: PhysicsConfig = field(default_factory=PhysicsConfig)
    eval_plays: int = 6000              # evaluation horizon from (6, 7): 600 s at T = 0.1 s
    seed: int = 0
    scale: str = "paper"
    mode: str = "kinematic"

    def __post_init__(self) -> None:
        _check_count("eval_plays", self.eval_plays)
        if not isinstance(self.seed, int) or self.seed < 0:
            raise ConfigError(f"seed must be an integer >= 0, got {self.seed!r}")
        if self.scale not in SCALES:
            raise ConfigError(f"scale must be one of {sorted(SCALES)}, got {self.scale!r}")
        if self.mode not in MODES:
            raise ConfigError(f"mode must be one of {list(MODES)}, got {self.mode!r}")

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> RunConfig:
        data = dict(data)
        game = GameConfig(**{k: _tuples(v) for k, v in data.pop("game").items()})
        return cls(game=game, qlambda=QLambdaConfig(**data.pop("qlambda")),
                   stage1=GAConfig(**data.pop("stage1")), stage2=GAConfig(**data.pop("stage2")),
                   reward_ga=GAConfig(**data.pop("reward_ga")), physics=PhysicsConfig.coerce(data.pop("physics", None)), **data)


def _tuples(value):
    """JSON's lists as tuples, nested ones too (a team's list of start poses)."""
    return tuple(_tuples(v) for v in value) if isinstance(value, list) else value


MODES = ("kinematic", "physics")
SCALES = ("paper", "quick")


def preset(scale: str = "paper", *, seed: int = 0, mode: str = "kinematic") -> RunConfig:
    """The paper's scale, or `quick`: the same game with the learning budgets cut 5-30x
    (fewer episodes and plays, smaller and shorter GA runs), for iterating and for CI."""
    if scale not in SCALES:
        raise ConfigError(f"scale must be one of {list(SCALES)}, got {scale!r}")
    if scale == "paper":
        return RunConfig(seed=seed, scale=scale, mode=mode)
    return RunConfig(
        qlambda=QLambdaConfig(episodes=100, max_plays=1000),
        stage1=GAConfig(iterations=60, population=60, plays=300),
        stage2=GAConfig(iterations=30, population=30, plays=300, mutation_scale=0.05),
        reward_ga=GAConfig(iterations=30, population=30, plays=300),
        eval_plays=3000, seed=seed, scale=scale, mode=mode)


def with_overrides(config: RunConfig, overrides: dict[str, Any]) -> RunConfig:
    """Apply dotted overrides such as {"game.pursuer_speed": 2.0, "stage2.iterations": 10}.
    "physics.preset" (a name of PHYSICS_PRESETS) replaces the physics options first, whatever its
    place among the overrides; the other physics.* overrides apply on top of it."""
    overrides = dict(overrides)
    if "physics.preset" in overrides:
        config = dataclasses.replace(config, physics=PhysicsConfig.preset(overrides.pop("physics.preset")))
    sections: dict[str, dict] = {}
    for key, value in overrides.items():
        section, _, name = key.partition(".")
        if name:
            sub = getattr(config, section, None)
            if sub is None or not dataclasses.is_dataclass(sub) or name not in {f.name for f in dataclasses.fields(sub)}:
                raise ConfigError(f"unknown parameter {key!r}")
            sections.setdefault(section, {})[name] = value
        else:
            if key not in {f.name for f in dataclasses.fields(config)}:
                raise ConfigError(f"unknown parameter {key!r}")
            config = dataclasses.replace(config, **{key: value})
    for section, values in sections.items():       # a section's values together (a team size and its start poses)
        config = dataclasses.replace(config, **{section: dataclasses.replace(getattr(config, section), **values)})
    return config
