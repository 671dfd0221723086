"""The physics model's fidelity, to the ideal model (eq. 1) where tyres grip and to converged physics where
they slide, and its cost: `pe-mujoco models`.

Four bounds, each measured against an independent expectation at the game's speeds:

* ``radius``: constant steering u (pursuer 0.1, 0.3, 0.5 rad; evader 0.2, 0.6 rad) gives a circle
  of radius R / tan u (least-squares circle through 30 s of reference-point positions after 2 s of
  settling); the worst relative error must stay within 1%;
* ``full_lock``: the evader at full lock (u = +-1 rad) within 2% of R / tan 1;
* ``open_loop``: the same random steering sequence (a new angle every period for 20 s) in both
  modes keeps the two trajectories within 0.4 m of each other: the median over 64 sequences
  (seeds 0-63; the test of earlier releases used sequence 0 alone, which is luck: at 10 ms it
  gives 0.21 m, the median of 16 sequences 0.43 m, of 64 0.34 m; p90 and sequence 0 are kept too);
* ``capture``: the classical pursuer against the classical evader from the evaluation start
  captures within 1 s of the kinematic capture time.

These bounds are eq. (1)'s, and hold only where the tyres grip (at the paper's speeds). Where they
slide eq. (1) is wrong by design, and :func:`steady_table` measures every model's steady states on the
grid of :data:`pe_mujoco.core.steady.GRID` against the preset "converged" instead (the same car at a step
fine enough that halving it changes 3 of the grid's 200 answers; `--check` measures it): each point's class
(grip, drift, spin-out, unsteady) and its radius and speed within 5% of the reference's.

The cost of a model is the closed-loop throughput of a batch of games (fuzzy controllers playing
from far apart, so no world stops early), in game-plays per second and in simulated seconds per
second of wall time, measured alternately with the reference model in one run. The table's
markdown is :mod:`pe_mujoco.study.reports.models`'s.
"""
from __future__ import annotations

import dataclasses
import math
import time
import warnings

import numpy as np

from ...control.policies import ClassicalPolicy, random_fuzzy_players
from ...control.rollout import play_games
from ...core import steady
from ...core.config import EVADER, PURSUER, SLIDING_STEPS, GameConfig, PhysicsConfig
from ...core.game import BatchedGame
from ..metrics import fitted_circle_radius

BOUNDS = {"radius": 0.01, "full_lock": 0.02, "open_loop": 0.4, "capture": 1.0}
UNITS = {"radius": "", "full_lock": "", "open_loop": "m", "capture": "s"}
PURSUER_STEERING = (0.1, 0.3, 0.5)
EVADER_STEERING = (0.2, 0.6)
FULL_LOCK = (1.0, -1.0)            # x the evader's steering limit
SETTLE_S, CIRCLE_S, OPEN_LOOP_S = 2.0, 30.0, 20.0
OPEN_LOOP_SEQUENCES = 64           # the bound is on their median; sequence 0 alone is the old test's figure


def _circle_errors(game_config: GameConfig, physics: PhysicsConfig) -> tuple[float, float]:
    """(worst relative radius error at the ordinary steering angles, worst at the evader's full lock)."""
    limit_e = game_config.evader_steer_limit
    pursuer_u = np.array([*PURSUER_STEERING, PURSUER_STEERING[-1], PURSUER_STEERING[-1]])
    evader_u = np.array([*EVADER_STEERING, 0.0, *(s * limit_e for s in FULL_LOCK)])
    evader_u[2] = EVADER_STEERING[0]
    worlds = len(pursuer_u)
    game = BatchedGame(game_config, worlds, "physics", physics)
    period = game_config.control_period
    plays = int(round((SETTLE_S + CIRCLE_S) / period))
    try:
        game.reset(np.full((worlds, 2), 40.0), max_plays=plays + 1)
        track = []
        for _ in range(plays):
            game.step(pursuer_u, evader_u)
            track.append(game.simulator.poses.copy())
        failed = game.failed.copy()
    finally:
        game.close()
    if failed.any():
        return math.inf, math.inf
    track = np.array(track)[int(round(SETTLE_S / period)):]          # (plays, worlds, 2, 3)
    ordinary, lock = [], []
    for w in range(worlds):
        for robot, steer, wheelbase in ((PURSUER, pursuer_u[w], game_config.pursuer_wheelbase),
                                        (EVADER, evader_u[w], game_config.evader_wheelbase)):
            error = abs(fitted_circle_radius(track[:, w, robot, :2]) / (wheelbase / math.tan(abs(steer))) - 1.0)
            (lock if robot == EVADER and abs(steer) == limit_e else ordinary).append(error)
    return max(ordinary), max(lock)


def open_loop_gaps(game_config: GameConfig, physics: PhysicsConfig, sequences: int = OPEN_LOOP_SEQUENCES) -> np.ndarray:
    """(sequences,) the largest distance between the two modes' reference points (either robot)
    under each random steering sequence (seed k: a new angle every period for 20 s), played as
    one batch per mode; inf where the physics world failed."""
    plays = int(round(OPEN_LOOP_S / game_config.control_period))
    limits = np.array(game_config.steer_limits)
    steering = np.stack([np.random.default_rng(k).uniform(-1, 1, (plays, 2)) * limits for k in range(sequences)], axis=1)
    tracks = {}
    for mode in ("kinematic", "physics"):
        game = BatchedGame(game_config, sequences, mode, physics)
        try:
            game.reset(np.tile([5.0, 5.0], (sequences, 1)), max_plays=plays)
            poses = []
            for u in steering:                                      # (sequences, 2) this period
                game.step(u[:, 0], u[:, 1])
                poses.append(game.simulator.poses.copy())
            failed = game.failed.copy()
        finally:
            game.close()
        tracks[mode] = np.array(poses)
    gaps = np.linalg.norm(tracks["kinematic"][..., :2] - tracks["physics"][..., :2], axis=-1).max(axis=(0, 2))
    return np.where(failed | ~np.isfinite(gaps), math.inf, gaps)


def classical_capture_times(game_config: GameConfig, physics: PhysicsConfig, plays: int = 6000,
                            outcomes: dict | None = None) -> dict:
    """Capture time (s) of the classical pursuer against the classical evader from the evaluation
    start in each mode (NaN: no capture or a failure); `outcomes`, if given, receives each mode's
    "captured", "escaped" or "failed"."""
    times = {}
    for mode in ("kinematic", "physics"):
        game = BatchedGame(game_config, 1, mode, physics)
        try:
            rollout = play_games(game, ClassicalPolicy(PURSUER, game_config), ClassicalPolicy(EVADER, game_config),
                                 np.array(game_config.eval_evader_start), plays)
        finally:
            game.close()
        times[mode] = float(rollout.capture_time[0]) if rollout.captured[0] else math.nan
        if outcomes is not None:
            outcomes[mode] = rollout.outcomes()[0]
    return times


def measure_fidelity(physics: PhysicsConfig | dict | None = None, game_config: GameConfig | None = None) -> dict:
    """The four bounds' measured values ({name: value}), and {name: holds} under "holds"."""
    physics = PhysicsConfig.coerce(physics)
    game_config = game_config or GameConfig()
    radius, full_lock = _circle_errors(game_config, physics)
    outcomes: dict = {}
    times = classical_capture_times(game_config, physics, outcomes=outcomes)
    capture = abs(times["physics"] - times["kinematic"])
    gaps = open_loop_gaps(game_config, physics)
    values = {"radius": radius, "full_lock": full_lock, "open_loop": float(np.median(gaps)),
              "capture": capture if math.isfinite(capture) else math.inf}
    p90 = float(np.quantile(gaps, 0.9)) if np.isfinite(gaps).all() else math.inf
    return {**values, "open_loop_sequence_0": float(gaps[0]), "open_loop_p90": p90,
            "capture_times": times, "capture_outcomes": outcomes, "holds": {name: bool(values[name] <= BOUNDS[name]) for name in BOUNDS}}


def _json_ready(measured: dict) -> dict:
    """inf (a failed world) as None, so results.json stays JSON."""
    def clean(value):
        if isinstance(value, dict):
            return {k: clean(v) for k, v in value.items()}
        return None if isinstance(value, float) and not math.isfinite(value) else value
    return clean(measured)


def model_costs(models: dict[str, PhysicsConfig], game_config: GameConfig | None = None, *, population: int = 100,
                plays: int = 30, rounds: int = 3) -> dict[str, dict]:
    """{name: {"game_plays_per_s", "sim_s_per_s", "mujoco_steps_per_s", "substeps", "worlds_failed"}} of
    each model: the closed loop of `population` fuzzy games, medians of `rounds` measurements taken
    in turn. A model with a failed world has no cost (its rates are None, worlds_failed True): a
    diverged world stops early, and its plays per second would measure the failure, not the model."""
    game_config = game_config or GameConfig()
    pursuer, evader = random_fuzzy_players(game_config, population)
    far = np.tile([1000.0, 0.0], (population, 1))                  # no capture: every world plays every period
    games = {name: BatchedGame(game_config, population, "physics", physics) for name, physics in models.items()}
    rates: dict[str, list[float]] = {name: [] for name in models}
    failed = dict.fromkeys(models, False)
    try:
        for game in games.values():
            play_games(game, pursuer, evader, far, 3)               # warm-up
        for _ in range(rounds):
            for name, game in games.items():
                start = time.perf_counter()
                rollout = play_games(game, pursuer, evader, far, plays)
                rates[name].append(float(rollout.plays.sum()) / (time.perf_counter() - start))
                failed[name] = failed[name] or bool(rollout.failed.any())
    finally:
        substeps = {name: game.simulator.substeps for name, game in games.items()}
        for game in games.values():
            game.close()
    out = {}
    for name, samples in rates.items():
        if failed[name]:
            out[name] = {"game_plays_per_s": None, "sim_s_per_s": None, "mujoco_steps_per_s": None,
                         "substeps": substeps[name], "worlds_failed": True}
            continue
        plays_per_s = float(np.median(samples))
        out[name] = {"game_plays_per_s": plays_per_s, "sim_s_per_s": plays_per_s * game_config.control_period,
                     "mujoco_steps_per_s": plays_per_s * substeps[name], "substeps": substeps[name],
                     "worlds_failed": False}
    return out


def replace(physics: PhysicsConfig, **changes) -> PhysicsConfig:
    return dataclasses.replace(physics, **changes)


# --- the table of `pe-mujoco models`: each choice changed alone from the exact model -------------------
def table_models() -> dict[str, PhysicsConfig]:
    """The models of the table: the preset "exact", each option changed alone from it, the default, and the default
    at the steps and impratio that physics.sliding = refine runs where tyres slide (their cost)."""
    exact = PhysicsConfig.preset("exact")
    rows = {"exact (preset)": exact,
            "timestep 5 ms": replace(exact, timestep=0.005),
            "timestep 20 ms": replace(exact, timestep=0.02),
            "cone pyramidal": replace(exact, cone="pyramidal"),
            "impratio 1": replace(exact, impratio=1.0),
            "solver 10 iterations, tol 1e-6": replace(exact, solver_iterations=10, solver_tolerance=1e-6),
            "solver 3 iterations, tol 1e-4": replace(exact, solver_iterations=3, solver_tolerance=1e-4),
            "cylinder collision wheels": replace(exact, wheel_geometry="cylinder"),
            "rigid rear axle (a body, joint fewer)": replace(exact, rear_axle="rigid"),
            "20 ms + impratio 1": replace(exact, timestep=0.02, impratio=1.0),
            "default (20 ms, impratio 1, servos 200/12)": PhysicsConfig()}
    return {**rows, **refined_models()}


def refined_models() -> dict[str, PhysicsConfig]:
    """The default at each finer step of the sliding rule (:data:`~pe_mujoco.core.config.SLIDING_STEPS`), named
    by the lateral demand it covers."""
    rows, below = {}, None
    for limit, step, impratio in SLIDING_STEPS:
        if math.isfinite(step):
            covers = f"up to {limit:g} μg" if math.isfinite(limit) else f"above {below:g} μg"
            rows[f"default as refined {covers} ({step * 1000:g} ms, impratio {impratio:g})"] = PhysicsConfig(
                timestep=step, impratio=impratio)
        below = limit
    return rows


def model_table(models: dict[str, PhysicsConfig] | None = None, game_config: GameConfig | None = None, *,
                rounds: int = 3, log=None) -> dict:
    """{"rows": [{name, physics, cost..., bounds...}], "reference": name}: each model's closed-loop
    cost (relative to the first, measured in turn in one run) and its four bounds."""
    models = models or table_models()
    game_config = game_config or GameConfig()
    with warnings.catch_warnings():            # a model whose worlds diverge is a row of failures, said in the table
        warnings.simplefilter("ignore", RuntimeWarning)
        costs = model_costs(models, game_config, rounds=rounds)
        measured = {}
        for name, physics in models.items():
            if log:
                log(f"  bounds of {name}")
            measured[name] = _json_ready(measure_fidelity(physics, game_config))
    reference = next(iter(models))
    rows = []
    for name, physics in models.items():
        bounds = measured[name]
        here, there = costs[name]["game_plays_per_s"], costs[reference]["game_plays_per_s"]
        rows.append({"name": name, "physics": dataclasses.asdict(physics), **costs[name],
                     "cost_ratio": None if here is None or there is None else there / here,
                     "bounds": bounds, "holds": all(bounds["holds"].values())})
    return {"rows": rows, "reference": reference, "bounds": BOUNDS}


# --- the steady states of the grid against the converged reference (`pe-mujoco models --part steady`) --
REFERENCE = "converged"


def _relative(value, reference) -> float | None:
    if value is None or reference is None or not math.isfinite(value) or not math.isfinite(reference) or reference == 0:
        return None
    return abs(value / reference - 1.0)


CIRCLES = ("grip", "drift")        # one family: a steady circle, on eq. (1)'s radius (5%) or off it


def same_kind(here: str, reference: str) -> bool:
    """Whether two steady-state classes name the same kind of motion: equal, or both a steady circle (grip and
    drift part at 5% off eq. (1)'s radius, a line that a 1% difference can cross; their radius decides)."""
    return here == reference or (here in CIRCLES and reference in CIRCLES)


def steady_errors(points: list[dict], reference: list[dict]) -> dict:
    """Each point against the reference's same point: its radius and speed errors, and whether it gives the
    reference's steady state ("right": the same kind of motion (:func:`same_kind`) and, where the reference
    is steady, radius and speed within steady.STEADY_AGREEMENT; a refused point is neither right nor wrong).
    The summary: "right", "wrong", "refused", "count", "worst_radius", "worst_speed", "worst_at" (over the
    points where both are steady), and "wrong_from_demand": the least lateral demand of the sliding rule
    (a point's "rule_demand_over_mu_g") at which a point is wrong (None: no point is wrong, or the points do
    not carry it), so that no point below it is wrong."""
    rows, right, wrong, refused = [], 0, 0, 0
    worst, worst_at = (0.0, 0.0), None
    for point, ref in zip(points, reference):
        radius, speed = _relative(point["radius_m"], ref["radius_m"]), _relative(point["speed_m_s"], ref["speed_m_s"])
        settled = ref["class"] in steady.STEADY_CLASSES
        close = radius is not None and speed is not None and max(radius, speed) <= steady.STEADY_AGREEMENT
        ok = same_kind(point["class"], ref["class"]) and (not settled or close)
        if point["class"] == "refused":
            ok = None
            refused += 1
        else:
            right += bool(ok)
            wrong += not ok
        rows.append({**point, "radius_error": radius, "speed_error": speed, "reference_class": ref["class"],
                     "right": ok})
        if settled and point["class"] in steady.STEADY_CLASSES and radius is not None and speed is not None:
            if max(radius, speed) > max(worst):
                worst_at = steady.point_label(point)
            worst = (max(worst[0], radius), max(worst[1], speed))
    demands = [row.get("rule_demand_over_mu_g") for row in rows if row["right"] is False]
    wrong_from = min(demands) if demands and None not in demands else None
    return {"points": rows, "right": right, "wrong": wrong, "refused": refused, "count": len(rows),
            "worst_radius": worst[0], "worst_speed": worst[1], "worst_at": worst_at, "wrong_from_demand": wrong_from}


def steady_models() -> dict[str, PhysicsConfig]:
    """The models `pe-mujoco models` measures on the grid: the presets as a run steps them (physics.sliding =
    refine: a finer step where a full-lock circle slides, :data:`~pe_mujoco.core.config.SLIDING_STEPS`), and
    fixed steps (physics.sliding = allow: the step kept wherever the tyres slide)."""
    allow = {"sliding": "allow"}
    return {"default (as run: sliding = refine)": PhysicsConfig(),
            "exact (as run: sliding = refine)": PhysicsConfig.preset("exact"),
            "default, 20 ms kept (sliding = allow)": PhysicsConfig(**allow),
            "exact, 10 ms kept (sliding = allow)": PhysicsConfig.preset("exact", **allow),
            "default at 5 ms (allow)": PhysicsConfig(timestep=0.005, **allow),
            "default at 2 ms, impratio 1 (allow)": PhysicsConfig(timestep=0.002, **allow),
            # the fixed steps below 20 ms that the sliding rule's levels (SLIDING_STEPS) are chosen from: a level
            # uses a step up to a demand below the step's first wrong point
            **{f"default at {step * 1000:g} ms, impratio 10 (allow)": PhysicsConfig(timestep=step, impratio=10.0, **allow)
               for step in (0.002, 0.0005, 0.00025)}}


def convergence_checks(reference: PhysicsConfig) -> dict[str, PhysicsConfig]:
    """The reference refined once more, each way alone: at half its step, and at ten times its impratio (the
    frictional-to-normal impedance ratio: how hard the tyres' friction is, which a finer step does not change)."""
    return {f"{REFERENCE} at half its step ({reference.timestep * 500:g} ms)":
            dataclasses.replace(reference, timestep=reference.timestep / 2),
            f"{REFERENCE} at 10x its impratio ({reference.impratio * 10:g})":
            dataclasses.replace(reference, impratio=reference.impratio * 10)}


def steady_table(models: dict[str, PhysicsConfig] | None = None, game_config: GameConfig | None = None, *,
                 grid: dict | None = None, check: bool = False, duration_s: float = steady.DURATION_S,
                 window_s: float = steady.WINDOW_S, log=None) -> dict:
    """Every model's steady state at every grid point against the converged reference's:
    {"reference": {"name", "physics", "points"}, "models": {name: {"physics", **steady_errors}}, "checks": the
    reference refined once more against it (with `check`: :func:`convergence_checks`), "simulated":
    {options: worlds and wall seconds}, ...}. A world that two models step with the same options is driven once
    (the result is the same)."""
    models = steady_models() if models is None else models
    game_config = game_config or GameConfig()
    grid = {**steady.GRID, **(grid or {})}
    worlds, report = steady.grid_drives(game_config, grid)
    reference_physics = PhysicsConfig.preset(REFERENCE)
    checks = convergence_checks(reference_physics) if check else {}
    named = {REFERENCE: reference_physics, **checks, **models}
    options = {name: steady.world_options(physics, worlds, game_config) for name, physics in named.items()}
    # the distinct (options, world) drives, grouped by options (a world's friction and force limit aside)
    wanted: dict[PhysicsConfig, set[int]] = {}
    for per_world in options.values():
        for w, own in enumerate(per_world):
            if own is not None:
                wanted.setdefault(own, set()).add(w)
    groups: dict[PhysicsConfig, list[tuple[PhysicsConfig, int]]] = {}
    for own, members in wanted.items():
        key = dataclasses.replace(own, friction=1.0, drive_force_limit=None)
        groups.setdefault(key, []).extend((own, w) for w in sorted(members))
    # each world's lateral demand as the sliding rule reads it (both cars' full-lock circles at their speeds)
    demands = [PhysicsConfig(friction=pair[0].friction).demand(steady.world_game(pair, game_config))[0] for pair in worlds]
    results: dict[tuple[PhysicsConfig, int], tuple[dict, int]] = {}
    simulated = {}
    for key, members in groups.items():
        if log:
            log(f"  driving {len(members)} worlds at {key.timestep * 1000:g} ms, impratio {key.impratio:g} "
                f"for {duration_s:g} s")
        begin = time.perf_counter()
        track = steady.drive_worlds([own for own, _ in members], [worlds[w] for _, w in members], game=game_config,
                                    duration_s=duration_s)
        simulated[f"{key.timestep * 1000:g} ms, impratio {key.impratio:g}, servos {key.steer_kp:g}/{key.steer_kv:g}"] = {
            "worlds": len(members), "wall_s": time.perf_counter() - begin}
        for i, (own, w) in enumerate(members):
            results[own, w] = (track, i)

    def points(name: str) -> list[dict]:
        out = []
        for w, (pair, keep) in enumerate(zip(worlds, report)):
            own = options[name][w]
            for r, drive in enumerate(pair):
                if not keep[r]:
                    continue
                if own is None:
                    point = steady.summarise({"refused": [True], "failed": [True], "timestep": [np.nan], "sample_s": 0.1},
                                             0, r, drive, game_config.wheelbases[r], window_s)
                else:
                    track, i = results[own, w]
                    point = steady.summarise(track, i, r, drive, game_config.wheelbases[r], window_s)
                point["speed_scale"] = drive.speed / game_config.speeds[r]
                point["rule_demand_over_mu_g"] = demands[w]
                out.append(point)
        return out

    reference = points(REFERENCE)
    out = {"reference": {"name": REFERENCE, "physics": dataclasses.asdict(reference_physics), "points": reference},
           "checks": {}, "models": {}, "tolerance": steady.STEADY_AGREEMENT, "grid": {k: list(v) for k, v in grid.items()},
           "duration_s": duration_s, "window_s": window_s, "simulated": simulated}
    for name, physics in named.items():
        if name == REFERENCE:
            continue
        row = {"physics": dataclasses.asdict(physics), **steady_errors(points(name), reference)}
        out["checks" if name in checks else "models"][name] = row
    return out
