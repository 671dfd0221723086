"""Bounds on what a run may ask for, checked before any work: a typo must cost a one-line
error, not hours of training, a 33 GiB allocation or a video that fails at the end.

Every check raises :class:`~pe_mujoco.core.config.ConfigError` naming the option and what is
allowed. The bounds:

    --seeds                 1 .. MAX_SEEDS (1000)
    --jobs                  1 .. 4 x the cores here
    --max-plays, --horizon  at most MAX_PLAYS (1e6) control periods
    --width, --height       16 .. 7680 and 16 .. 4320 pixels (what the renderer can allocate)
    --fps                   (0, 240]
    --video-seconds         (0, 1e5]
    --start                 finite, within 1e6 m
    qlambda.state_step, qlambda.action_step, qlambda.state_limit: at least 2 states per input
                            and 2 actions per robot, at most MAX_Q_ENTRIES (4 million) entries
                            per Q table
    --set KEY=VALUE         the value's type must be the parameter's (a number, an integer, a
                            list of n numbers, true/false, a string); not scale, seed or mode
                            (their own options --scale, --seed(s), --mode(s))
    populations             stage1/stage2/reward_ga.population in [2, MAX_POPULATION], iterations
                            in [1, MAX_ITERATIONS], candidates and validation_starts bounded
    batches                 every batch of games (a population; candidates^2 x validation starts;
                            regimes' --starts) must fit in MEMORY_SHARE of this machine's memory
                            at an estimated GAME_BYTES per game (and per period kept, for paths)
    physics                 physics.timestep divides game.control_period (in physics mode, or
                            when a study plays physics); physics.solver_iterations <= 100000
    --starts (regimes)      1 .. MAX_STARTS
"""
from __future__ import annotations

import dataclasses
import math
import os

from ...core.config import MAX_SOLVER_ITERATIONS, PHYSICS_PRESETS, ConfigError, RunConfig, with_overrides

MAX_SEEDS = 1000
MAX_PLAYS = 1_000_000
MAX_EPISODES = 1_000_000
WIDTH_RANGE = (16, 7680)
HEIGHT_RANGE = (16, 4320)
MAX_FPS = 240.0
MAX_VIDEO_SECONDS = 1e5
MAX_COORDINATE = 1e6
MAX_Q_ENTRIES = 4_000_000
MIN_STATES_PER_AXIS = 2
MIN_ACTIONS = 2
MAX_POPULATION = 1_000_000
MAX_ITERATIONS = 1_000_000
MAX_STARTS = 100_000
MEMORY_SHARE = 0.5                              # of this machine's physical memory, for one batch of games
GAME_BYTES = {"kinematic": 4096, "physics": 262_144}   # per game of a batch (a MuJoCo world and its buffers)
TOP_LEVEL = {"scale": "--scale", "seed": "--seed (or --seeds N for seeds 0..N-1)", "mode": "--mode (or --modes)"}


def max_jobs() -> int:
    return 4 * (os.cpu_count() or 1)


def check_int(name: str, value, low: int, high: int) -> int:
    if not isinstance(value, int) or isinstance(value, bool) or not low <= value <= high:
        raise ConfigError(f"{name} must be an integer in [{low}, {high}], got {value!r}")
    return value


def check_number(name: str, value, low: float, high: float, *, low_open: bool = True) -> float:
    """A finite number in (low, high] (or [low, high] with low_open=False)."""
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) \
        and (value > low if low_open else value >= low) and value <= high
    if not ok:
        interval = f"{'(' if low_open else '['}{low:g}, {high:g}]"
        raise ConfigError(f"{name} must be a finite number in {interval}, got {value!r}")
    return float(value)


def check_seeds(seeds) -> int:
    return check_int("--seeds", seeds, 1, MAX_SEEDS)


def check_jobs(jobs) -> int:
    return check_int("--jobs", jobs, 1, max_jobs())


def check_plays(name: str, plays) -> int:
    return check_int(name, plays, 1, MAX_PLAYS)


def check_horizon(horizon_s, control_period: float) -> int:
    """--horizon in seconds -> control periods (1 .. MAX_PLAYS)."""
    check_number("--horizon", horizon_s, 0.0, MAX_PLAYS * control_period)
    plays = int(round(horizon_s / control_period))
    if plays < 1:
        raise ConfigError(f"--horizon must be at least one control period ({control_period:g} s), got {horizon_s!r}")
    return plays


def check_start(start) -> tuple[float, float] | None:
    if start is None:
        return None
    return tuple(check_number("--start", float(v), -MAX_COORDINATE, MAX_COORDINATE, low_open=False) for v in start)


def camera_names() -> list[str]:
    from ...core import scene
    model = scene.compile_model()
    return sorted(model.camera(i).name for i in range(model.ncam))


def check_video(settings: dict) -> dict:
    """The video settings (width, height, fps, quality, camera, max_seconds), each checked."""
    from ...envs.render import QUALITIES
    settings = dict(settings)
    check_int("--width", settings.get("width", 640), *WIDTH_RANGE)
    check_int("--height", settings.get("height", 480), *HEIGHT_RANGE)
    if settings.get("fps") is not None:
        check_number("--fps", settings["fps"], 0.0, MAX_FPS)
    if settings.get("max_seconds") is not None:
        check_number("--video-seconds", settings["max_seconds"], 0.0, MAX_VIDEO_SECONDS)
    quality = settings.get("quality", "fast")
    if quality not in QUALITIES:
        raise ConfigError(f"--quality must be one of {list(QUALITIES)}, got {quality!r}")
    camera = settings.get("camera", "follow")
    if camera not in ("follow", "chase"):
        names = camera_names()
        if camera not in names:
            raise ConfigError(f"--camera must be follow, chase or one of the model's cameras {names}, got {camera!r}")
    return settings


# --- configuration values ---------------------------------------------------------------------------
def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


TEAM_STARTS = ("game.pursuer_start", "game.eval_evader_start")     # a pose, or (teams) a list of one per member
MEMBER_LISTS = tuple(f"game.{role}_{kind}" for role in ("pursuer", "evader")
                     for kind in ("speeds", "wheelbases", "steer_limits"))   # one number per member: GameConfig checks the length


def check_value(name: str, template, value) -> None:
    """`value` has the kind of `template` (a parameter's current value): else ConfigError."""
    if isinstance(template, bool):
        ok, kind = isinstance(value, bool), "true or false"
    elif isinstance(template, int):
        ok, kind = isinstance(value, int) and not isinstance(value, bool), "an integer"
    elif isinstance(template, float):
        ok, kind = _is_number(value), "a number"
    elif template is None:
        ok, kind = value is None or _is_number(value), "a number or null"
    elif isinstance(template, (tuple, list)) and name.endswith(TEAM_STARTS) and isinstance(value, (tuple, list)) \
            and value and all(isinstance(v, (tuple, list)) for v in value):     # a team's poses: GameConfig checks them
        ok, kind = all(all(_is_number(x) for x in v) for v in value), "a list of poses of numbers"
    elif isinstance(template, (tuple, list)) and name.endswith(MEMBER_LISTS):
        ok, kind = isinstance(value, (tuple, list)) and all(_is_number(v) for v in value), "a list of numbers"
    elif isinstance(template, (tuple, list)):
        ok = isinstance(value, (tuple, list)) and len(value) == len(template) and all(_is_number(v) for v in value)
        kind = f"a list of {len(template)} numbers like {list(template)}"
    elif isinstance(template, str):
        ok, kind = isinstance(value, str), "a string"
    elif isinstance(template, dict):
        ok, kind = isinstance(value, dict), "an object of parameters"
    else:
        ok, kind = True, ""
    if not ok:
        raise ConfigError(f"{name} must be {kind}, got {value!r}")


def memory_bytes() -> int:
    """This machine's physical memory (bytes); 0 when it cannot be read."""
    try:
        return int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        return 0


def check_memory(what: str, needed: float) -> None:
    """`needed` bytes fit in MEMORY_SHARE of this machine's memory: else ConfigError naming `what`."""
    total = memory_bytes()
    if total and needed > MEMORY_SHARE * total:
        raise ConfigError(f"{what} needs about {needed / 2**30:,.1f} GiB, more than the {MEMORY_SHARE * total / 2**30:,.1f} "
                          f"GiB (half the memory) allowed here: ask for less")


def check_overrides(config: RunConfig, overrides: dict) -> None:
    """Each --set KEY=VALUE names a parameter and has its type (and is not a top-level option)."""
    for key, value in overrides.items():
        if key in TOP_LEVEL:
            raise ConfigError(f"--set {key}=... is refused: {key} has its own option, {TOP_LEVEL[key]}")
        section, _, name = key.partition(".")
        sub = getattr(config, section, None) if section in {f.name for f in dataclasses.fields(config)} else None
        if key == "physics.preset":                   # a named starting point for the physics options
            if value not in PHYSICS_PRESETS:
                raise ConfigError(f"--set physics.preset must be one of {list(PHYSICS_PRESETS)}, got {value!r}")
            continue
        if name:
            if sub is None or not dataclasses.is_dataclass(sub) or name not in {f.name for f in dataclasses.fields(sub)}:
                raise ConfigError(f"unknown parameter {key!r}")
            check_value(f"--set {key}", getattr(sub, name), value)
        elif dataclasses.is_dataclass(sub):
            raise ConfigError(f"{key} is a section: set one of its parameters, e.g. --set {key}."
                              f"{dataclasses.fields(sub)[0].name}=...")
        elif section in {f.name for f in dataclasses.fields(config)}:
            check_value(f"--set {key}", sub, value)


def apply_overrides(config: RunConfig, overrides: dict, *, teams: bool = False) -> RunConfig:
    """with_overrides, with every key and type checked first and the result bounded (a team game
    only where the command plays teams: `teams`)."""
    overrides = {k: _tuples(v) for k, v in dict(overrides or {}).items()}  # as config.json loads
    check_overrides(config, overrides)
    try:
        config = with_overrides(config, overrides)
    except (TypeError, ValueError, AttributeError, OverflowError) as error:
        if isinstance(error, ConfigError):
            raise
        raise ConfigError(f"--set {', '.join(overrides)}: {error}") from None
    return check_run_config(config, teams=teams)


def _tuples(value):
    return tuple(_tuples(v) for v in value) if isinstance(value, list) else value


def check_run_config(config: RunConfig, *, teams: bool = False) -> RunConfig:
    """Bounds the dataclasses leave open: Q-table sizes, horizons (see the module doc). A team game
    (game.pursuers or game.evaders above 1) only where the command plays teams (`teams`)."""
    if config.game.is_team and not teams:
        raise ConfigError(f"game.pursuers = {config.game.pursuers}, game.evaders = {config.game.evaders}: this command "
                          "studies 1v1 games; team games play with `pe-mujoco play --pursuers N --evaders M`, learn "
                          "with `pe-mujoco reproduce --set game.pursuers=N` and are studied by `pe-mujoco teams`")
    q = config.qlambda
    check_plays("eval_plays", config.eval_plays)
    check_plays("qlambda.max_plays", q.max_plays)
    check_int("qlambda.episodes", q.episodes, 1, MAX_EPISODES)
    ratio = 2 * q.state_limit / q.state_step
    if not math.isfinite(ratio) or ratio > math.sqrt(MAX_Q_ENTRIES):
        per_axis = f"{ratio + 1:,.0f}" if math.isfinite(ratio) else "infinitely many"
        raise ConfigError(f"qlambda.state_step = {q.state_step!r} (state_limit {q.state_limit!r}) gives {per_axis} states "
                          f"per input, a Q table beyond the {MAX_Q_ENTRIES:,} entries allowed")
    if round(ratio) + 1 < MIN_STATES_PER_AXIS:
        raise ConfigError(f"qlambda.state_step = {q.state_step!r} leaves a single state per input; it must be below "
                          f"4 x state_limit = {4 * q.state_limit:g} for {MIN_STATES_PER_AXIS} states")
    states = (int(round(ratio)) + 1) ** 2
    game = config.game
    starts = game.start_poses()
    evader_xy = [v for pose in starts[game.pursuers:] for v in pose[:2]]
    pursuer_xy = [v for pose in starts[:game.pursuers] for v in pose[:2]]
    for name, values in (("game.eval_evader_start", evader_xy), ("game.pursuer_start", pursuer_xy),
                         ("game.train_start_distance", game.train_start_distance)):
        for value in values:
            check_number(name, value, -MAX_COORDINATE, MAX_COORDINATE, low_open=False)
    check_int("physics.solver_iterations", config.physics.solver_iterations, 1, MAX_SOLVER_ITERATIONS)
    if config.mode == "physics":
        config.physics.substeps(config.game.control_period)
    check_batches(config, (config.mode,))
    for role, limit in zip(("pursuer", "evader"), config.game.steer_limits):
        count = 2 * limit / q.action_step
        actions = int(round(count)) + 1 if math.isfinite(count) else math.inf
        if actions < MIN_ACTIONS:
            raise ConfigError(f"qlambda.action_step = {q.action_step!r} leaves the {role} a single action (steering "
                              f"range +-{limit:g} rad); it must be below {4 * limit:g} rad for 2 actions")
        if states * actions > MAX_Q_ENTRIES:
            raise ConfigError(f"qlambda.state_step = {q.state_step!r} and action_step = {q.action_step!r} give the "
                              f"{role} a Q table of {states:,} x {actions:,} entries; at most {MAX_Q_ENTRIES:,} allowed")
    return config


def check_batches(config: RunConfig, modes) -> None:
    """The GA sizes are bounded, and each batch of games fits in memory in every one of `modes`."""
    per_game = max(GAME_BYTES.get(mode, GAME_BYTES["physics"]) for mode in modes)
    for stage in ("stage1", "stage2", "reward_ga"):
        ga = getattr(config, stage)
        check_int(f"{stage}.population", ga.population, 2, MAX_POPULATION)
        check_int(f"{stage}.iterations", ga.iterations, 1, MAX_ITERATIONS)
        check_plays(f"{stage}.plays", ga.plays)
        check_int(f"{stage}.candidates", ga.candidates, 1, MAX_POPULATION)
        check_int(f"{stage}.validation_starts", ga.validation_starts, 1, MAX_STARTS)
        if stage != "stage1":
            check_memory(f"{stage}.population = {ga.population:,} (a batch of {ga.population:,} games)",
                         ga.population * per_game)
        if ga.select == "validation":
            k = min(ga.candidates, ga.population)
            games = k * k * ga.validation_starts
            check_memory(f"{stage}.candidates = {ga.candidates:,} and validation_starts = {ga.validation_starts:,} "
                         f"(a batch of {games:,} games)", games * per_game)


def check_starts(name: str, starts, plays: int, modes=("kinematic", "physics")) -> int:
    """A count of starts played as one batch for `plays` periods, keeping every path: bounded and in memory."""
    check_int(name, starts, 1, MAX_STARTS)
    per_game = max(GAME_BYTES.get(mode, GAME_BYTES["physics"]) for mode in modes)
    check_memory(f"{name} {starts:,} ({plays:,} periods each)", starts * (per_game + 2 * 48 * (plays + 1)) * len(modes))
    return starts


__all__ = ["MAX_PLAYS", "MAX_Q_ENTRIES", "MAX_SEEDS", "apply_overrides", "check_horizon", "check_int", "check_jobs",
           "check_batches", "check_memory", "check_number",
           "check_overrides", "check_starts", "check_plays", "check_run_config", "check_seeds", "check_start",
           "check_value", "check_video", "max_jobs"]
