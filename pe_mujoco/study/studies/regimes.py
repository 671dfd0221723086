"""`pe-mujoco regimes`: where the ideal model fails.

A grid over any parameters (``physics.NAME``, ``game.NAME`` or ``speed_scale``, which multiplies
both speeds and so keeps their ratio, the game's geometry), on the default physics as a run steps it
(``physics.sliding = "refine"``: a finer step where a full-lock circle needs more grip than the 20 ms
step resolves, so every point runs the converged steady state; ``--set physics.preset=exact`` or
``--grid physics.drive_force_limit=null,5`` change the model). At every grid point:

* a **probe**: each robot alone at full lock in physics mode (:func:`pe_mujoco.core.steady.steady_states`):
  its steady state (grip, drift, spin-out or none), turning radius against the ideal R / tan(u_max), speed
  against the command and rear-axle slip angle, and the lateral acceleration the ideal circle needs,
  a = v^2 tan(u_max) / R, against the most friction can give, mu g (a Coulomb bound: a car cannot turn
  tighter than v^2 / (mu g));
* **games**: the classical pair and the learned pairs (QLBGFC, reward-based GA, Q(lambda) only)
  from a fixed set of starts in both modes: capture rate, capture time (mean, 95% interval), the
  divergence of the kinematic and physics paths, the peak lateral slip.

The learned pairs come from ``--policies RUN_DIR`` (a reproduce run's policies/*.json), or, without
it, are trained once by this study in kinematic mode at the quick scale (the trainers ``qlbgfc``,
which also gives Q(lambda), and ``reward_ga``, on the paper's game with the ``--set`` game and
training overrides, never a grid value), and saved in OUT/policies/; ``--policies none`` plays the
classical pair only. Every policy is played at every grid point as it is (trained at the paper's
speeds). Training is two jobs and every grid point one more (:mod:`pe_mujoco.study.runs.jobs`, with a
fingerprint of what each was made under), so a study resumes where it stopped, a training job from
its checkpoints, and refuses a folder made under other settings.
Output: results.json (a ``points`` list), figures/ (heat maps of the kinematic-physics gap and of
the radius ratio over the grid, radius against a / mu g), report.md (a plain reading), policies/;
the figures and report.md are :mod:`pe_mujoco.study.reports.regimes`'s.
"""
from __future__ import annotations

import dataclasses
import itertools
import json
import math
import time
from pathlib import Path

import numpy as np

from ...core import files as storage
from ...core import steady
from ...core.config import (
    EVADER,
    MODES,
    PURSUER,
    ROLES,
    ConfigError,
    GameConfig,
    PhysicsConfig,
    RunConfig,
    preset,
)
from ...core.errors import RunFailed
from .. import metrics as stats
from ..reports.regimes import NO_POLICIES, draw, report_markdown
from ..runs import jobs as job_runner
from ..runs import outdir, validation
from ..runs.checkpoint import fingerprint

G = 9.81
PAIRS_LEARNED = ("qlbgfc", "reward_ga", "qlambda")
QUICK_GRID = {"physics.friction": [1.2, 0.4, 0.1], "speed_scale": [1, 2, 4]}
HOLDS_RADIUS = 0.01                  # the ideal prediction "holds" within 1% of R / tan(u)
PRESETS = {"quick": {"starts": 13, "horizon_s": 60.0}, "full": {"starts": 25, "horizon_s": 120.0}}
TRAINERS = ("qlbgfc", "reward_ga")   # qlbgfc's training also gives the Q(lambda) tables: all of PAIRS_LEARNED
TRAIN_SCALE = "quick"
TRAINING_SECTIONS = ("qlambda", "stage1", "stage2", "reward_ga")   # --set keys that shape training, not the points
POLICIES_FOLDER = "policies"


# --- the grid -------------------------------------------------------------------------------------
def parse_grid_item(text: str) -> tuple[str, list]:
    """'KEY=V1,V2,...' -> (KEY, [values]); each value is read as JSON (numbers, true/false, null)."""
    key, sep, values = text.partition("=")
    key = key.strip()
    if not sep or not key or not values.strip():
        raise ConfigError(f"--grid takes KEY=V1,V2,... (for example physics.friction=1.2,0.4,0.1), got {text!r}")
    parsed = []
    for item in values.split(","):
        item = item.strip()
        try:
            parsed.append(json.loads(item))
        except json.JSONDecodeError:
            parsed.append(item)
    return key, parsed


PHYSICS_PRESET = "default"           # with physics.sliding = refine it steps finer where a full-lock circle slides


def point_configs(values: dict, base: dict | None = None) -> tuple[GameConfig, PhysicsConfig]:
    """The game and physics of one grid point: the paper's game and the physics preset "exact"
    (``physics.preset`` in `base` or the grid picks another), with `base` (e.g. --set overrides)
    and then the point's `values` applied."""
    values = {**(base or {}), **values}
    game, physics, scale = {}, {"preset": PHYSICS_PRESET}, 1.0
    game_fields = {f.name for f in dataclasses.fields(GameConfig)}
    physics_fields = {f.name for f in dataclasses.fields(PhysicsConfig)}
    for key, value in values.items():
        section, _, name = key.rpartition(".")
        if key == "speed_scale":
            if not isinstance(value, (int, float)) or isinstance(value, bool) or not value > 0:
                raise ConfigError(f"speed_scale must be a number > 0, got {value!r}")
            scale = float(value)
        elif section == "physics" and (name in physics_fields or name == "preset"):
            physics[name] = value
        elif section in ("game", "") and name in game_fields:
            game[name] = tuple(value) if isinstance(value, list) else value
        else:
            raise ConfigError(f"unknown grid parameter {key!r}: use speed_scale, physics.NAME ({', '.join(sorted(physics_fields))}) "
                              f"or game.NAME")
    base = GameConfig(**game)
    game_config = dataclasses.replace(base, pursuer_speed=base.pursuer_speed * scale, evader_speed=base.evader_speed * scale)
    return game_config, PhysicsConfig.coerce(physics)


def evaluation_starts(count: int) -> np.ndarray:
    """(count, 2): the paper's (6, 7) first, then evader starts on rings of 4, 8, 12 m (fixed)."""
    ring = []
    for k in range(max(0, count - 1)):
        distance = (4.0, 8.0, 12.0)[k % 3]
        bearing = 2 * math.pi * k / max(1, count - 1)
        ring.append((distance * math.cos(bearing), distance * math.sin(bearing)))
    return np.array([(6.0, 7.0), *ring])[:count]


# --- the learned pairs ----------------------------------------------------------------------------
def split_overrides(base: dict | None) -> tuple[dict, dict]:
    """--set overrides -> (those of every grid point, those of training). Training sections
    (qlambda., stage1., stage2., reward_ga.) shape training only; game.NAME shapes both (the
    learned pairs are trained on the study's own game); physics.NAME and speed_scale the points
    only (training is kinematic)."""
    point, training = {}, {}
    for key, value in (base or {}).items():
        if key in validation.TOP_LEVEL:
            raise ConfigError(f"--set {key}=... is refused: regimes plays both modes and trains its pairs at the "
                              f"{TRAIN_SCALE} scale with --seed; {key} is not a parameter")
        section = key.partition(".")[0] if "." in key else ""
        if section in TRAINING_SECTIONS:
            training[key] = value
        else:
            point[key] = value
            if section == "game":
                training[key] = value
    return point, training


def training_config(overrides: dict | None = None, seed: int = 0) -> RunConfig:
    """The configuration the learned pairs are trained under: kinematic mode, the quick scale."""
    return validation.apply_overrides(preset(TRAIN_SCALE, seed=seed, mode="kinematic"), dict(overrides or {}))


def train_job(folder: Path, *, trainer: str, config: dict) -> dict:
    """Train one technique in kinematic mode (checkpointed in folder/checkpoint and continued from
    there, as compare's training jobs); its policies and curves go into `folder`."""
    from .compare import train_job as compare_train_job
    return compare_train_job(folder, trainer=trainer, config=config)


def _policy_files(folder: Path) -> list[Path]:
    return [folder / f"{name}_{role}.json" for name in PAIRS_LEARNED for role in ROLES]


def policies_digest(folder: Path | None) -> str | None:
    """A fingerprint of the learned pairs a folder holds (what the grid points play)."""
    if folder is None:
        return None
    folder = Path(folder)
    folder = folder / POLICIES_FOLDER if (folder / POLICIES_FOLDER).is_dir() else folder
    return fingerprint({f.name: f.read_text() for f in _policy_files(folder) if f.is_file()})


def train_policies(out: Path, config: RunConfig, *, workers=None, quiet=True, submit=None, log=print) -> dict:
    """Train the learned pairs once (two resumable jobs), copy their policies into OUT/policies/;
    returns what the study records of the training."""
    out = Path(out)
    data = config.to_dict()
    jobs = [job_runner.Job(f"train_{trainer}", "pe_mujoco.study.studies.regimes:train_job", {"trainer": trainer, "config": data},
                           fingerprint=fingerprint({"trainer": trainer, "config": data})) for trainer in TRAINERS]
    results = job_runner.run_jobs(jobs, out, workers=workers, quiet=quiet, desc="regimes: training", submit=submit)
    folder = out / POLICIES_FOLDER
    for job in jobs:
        for source in sorted(job_runner.job_dir(out, job).glob("*_*.json")):
            if source.name.endswith(("_pursuer.json", "_evader.json")):
                storage.write_text(folder / source.name, source.read_text())
    missing = [f.name for f in _policy_files(folder) if not f.is_file()]
    if missing:
        raise RunFailed(f"training left no {', '.join(missing)} in {folder}")
    log(f"regimes: learned pairs trained in kinematic mode at the {config.scale} scale (seed {config.seed}), "
        f"policies in {folder}")
    return {"mode": config.mode, "scale": config.scale, "seed": config.seed, "trainers": list(TRAINERS),
            "learning_time_s": {r["trainer"]: r["learning_time_s"] for r in results},
            "job_time_s": float(sum(r.get("wall_time_s", 0.0) for r in results)), "policies": POLICIES_FOLDER,
            "config": {section: data[section] for section in ("game", *TRAINING_SECTIONS)}}


# --- one grid point -------------------------------------------------------------------------------
def probe(game: GameConfig, physics: PhysicsConfig) -> dict:
    """Each robot alone at full lock in physics mode (:func:`pe_mujoco.core.steady.steady_states`, as a run of this
    point steps it): its steady state's class, radius, speed and rear-axle slip against the ideal model."""
    drives = tuple(steady.Drive(role, physics.friction, game.speeds[r], game.steer_limits[r], physics.drive_force_limit)
                   for r, role in enumerate(ROLES))
    states = steady.steady_states(physics, [drives], game=game)
    out = {}
    for r, (role, state) in enumerate(zip(ROLES, states)):
        speed, wheelbase, limit = game.speeds[r], game.wheelbases[r], game.steer_limits[r]
        ideal = wheelbase / math.tan(limit)
        demand = speed ** 2 * math.tan(limit) / wheelbase
        entry = {"speed": speed, "wheelbase": wheelbase, "steer": limit, "radius_ideal_m": ideal,
                 "lateral_demand_m_s2": demand, "friction_limit_m_s2": physics.friction * G,
                 "demand_over_friction": demand / (physics.friction * G),
                 "friction_circle_m": speed ** 2 / (physics.friction * G), "steady_state": state["class"],
                 "timestep": state["timestep"]}
        if state["radius_m"] is not None:
            entry.update(radius_m=state["radius_m"], radius_ratio=state["radius_m"] / ideal,
                         speed_achieved=state["speed_m_s"], speed_ratio=state["speed_m_s"] / speed,
                         slip_deg=state["slip_deg"], wheel_speed_m_s=state["wheel_speed_m_s"],
                         holds=bool(abs(state["radius_m"] / ideal - 1) <= HOLDS_RADIUS))
        else:
            entry.update(radius_m=None, radius_ratio=None, speed_achieved=None, speed_ratio=None, slip_deg=None,
                         wheel_speed_m_s=None, holds=False, diverged=True)
        out[role] = entry
    return out


def _players(policies: str | None, game: GameConfig) -> dict:
    from ...control.policies import ClassicalPolicy
    players = {"classical": (ClassicalPolicy(PURSUER, game), ClassicalPolicy(EVADER, game))}
    if policies and policies != NO_POLICIES:
        import warnings

        from ...control import policy_files
        folder = Path(policies)
        folder = folder / "policies" if (folder / "policies").is_dir() else folder
        for name in PAIRS_LEARNED:
            files = [folder / f"{name}_{role}.json" for role in ROLES]
            if all(f.is_file() for f in files):
                with warnings.catch_warnings():     # trained at the paper's speeds: played here as they are
                    warnings.simplefilter("ignore")
                    players[name] = tuple(policy_files.load_policy(str(f), r, game) for r, f in enumerate(files))
    return players


def _play(game_config: GameConfig, physics: PhysicsConfig, mode: str, pair, starts: np.ndarray, plays: int) -> dict:
    """The pair from every start: capture times, the paths (plays + 1, B, 2, 3), periods played, peak slip."""
    from ...core.game import BatchedGame
    game = BatchedGame(game_config, len(starts), mode, physics)
    pursuer, evader = pair
    try:
        obs = game.reset(starts, max_plays=plays)
        frames = [obs.poses]
        slip = np.zeros(2)
        played = np.zeros(len(starts), dtype=np.int64)
        while not game.done.all():
            active = ~game.done
            obs = game.step(pursuer(obs), evader(obs)).observation
            played += active
            frames.append(obs.poses)
            if mode == "physics":                  # a world that failed this period has no slip to report
                sane = active & ~game.failed
                slip = np.maximum(slip, np.abs(game.simulator.lateral_slip()[sane]).max(axis=0, initial=0.0))
        return {"capture_time": game.capture_time.copy(), "paths": np.stack(frames), "plays": played,
                "peak_slip": slip, "failed": game.failed.copy()}
    finally:
        game.close()


def _summary(times: np.ndarray, failed: np.ndarray) -> dict:
    """Capture rate (failed games apart, never escapes) and time of one pair in one mode."""
    return {"capture_rate": stats.capture_rate(times, failed), "capture_time_s": stats.mean_ci(times[~failed]),
            "capture_times_s": [None if not np.isfinite(t) else float(t) for t in times],
            "outcomes": ["failed" if f else "captured" if np.isfinite(t) else "escaped" for t, f in zip(times, failed)]}


def point_job(folder: Path, *, values: dict, policies: str | None, starts: list, plays: int,
              base: dict | None = None, expect_pairs: list | None = None) -> dict:
    """One grid point: the probe, then every pair in both modes from the starts. `expect_pairs`:
    the pairs that must be played (e.g. the ones this study trained)."""
    game, physics = point_configs(values, base)
    starts = np.asarray(starts, dtype=float)
    players = _players(policies, game)
    missing = sorted(set(expect_pairs or ()) - set(players))
    if missing:
        raise RunFailed(f"no policies for {', '.join(missing)} in {policies}")
    result = {"values": values, "game": dataclasses.asdict(game), "physics": dataclasses.asdict(physics),
              "probe": probe(game, physics), "pairs": {}}
    paths = {}
    for name, pair in players.items():
        played = {mode: _play(game, physics, mode, pair, starts, plays) for mode in MODES}
        entry = {mode: _summary(played[mode]["capture_time"], played[mode]["failed"]) for mode in MODES}
        entry["physics"]["peak_slip_m_s"] = dict(zip(ROLES, map(float, played["physics"]["peak_slip"])))
        entry["physics"]["failed"] = int(played["physics"]["failed"].sum())
        played_out = ~played["kinematic"]["failed"] & ~played["physics"]["failed"]      # failed games compare nothing
        gap = np.where(played_out, stats.mean_larger_robot_distance_while_both_play(played["kinematic"], played["physics"]),
                       np.nan)
        tk, tp = played["kinematic"]["capture_time"], played["physics"]["capture_time"]
        both = np.isfinite(tk) & np.isfinite(tp) & played_out
        same = (np.isfinite(tk) == np.isfinite(tp))[played_out]
        entry["gap"] = {"path_gap_m": stats.mean_ci(gap[played_out]),
                        "path_gap_max_m": float(np.nanmax(gap)) if np.isfinite(gap).any() else None,
                        "capture_time_gap_s": stats.mean_ci(np.abs(tk - tp)[both]),
                        "same_outcome": float(np.mean(same)) if same.size else None}
        result["pairs"][name] = entry
        for mode in MODES:
            paths[f"{name}_{mode}"] = played[mode]["paths"][:, 0].astype(np.float32)     # from (6, 7)
    storage.write_npz(Path(folder) / "paths.npz", **paths)
    return result


# --- the study ------------------------------------------------------------------------------------
def point_name(values: dict) -> str:
    parts = []
    for key, value in values.items():
        text = f"{value:g}" if isinstance(value, float) else str(value)
        parts.append(f"{key.replace('physics.', '').replace('game.', '')}={text}")
    name = "_".join(parts) or "default"
    return "point_" + "".join(c if c.isalnum() or c in "=._-" else "-" for c in name)


def run(out: Path, *, grid: dict | None = None, policies: str | None = None, preset: str = "quick",
        starts: int | None = None, horizon_s: float | None = None, workers: int | None = None, quiet: bool = True,
        submit=None, base: dict | None = None, seed: int = 0, log=print, resume: bool | None = None) -> dict:
    """The grid study (resumable: finished points in `out` are kept). `grid`: {key: [values]};
    `base`: ``--set`` overrides: game., physics. and speed_scale values for every point, under the
    grid's, and the training sections' (qlambda., stage1., stage2., reward_ga.) for the learned
    pairs (see :func:`split_overrides`). `policies`: a reproduce run's folder (or its policies/
    folder), None (train the learned pairs here, in kinematic mode at the quick scale, with
    `seed`) or "none" (the classical pair only). `submit`: a jobs backend other than the local
    pool (e.g. :func:`pe_mujoco.study.runs.jobs.submitter` for Ray). Every argument is checked
    before `out` is touched; `out` is entered by :func:`outdir.door` (resume=True: `out` must hold
    a regimes study; None: continue one if `out` holds one; False: move earlier outputs aside)."""
    base, training_overrides = split_overrides(base)
    if preset not in PRESETS:
        raise ConfigError(f"preset must be one of {list(PRESETS)}, got {preset!r}")
    grid = dict(QUICK_GRID if not grid else grid)
    for key, values in grid.items():
        if not isinstance(values, (list, tuple)) or not values:
            raise ConfigError(f"grid {key!r} needs a non-empty list of values, got {values!r}")
    points = [dict(zip(grid, combo)) for combo in itertools.product(*grid.values())]
    for values in points:                            # every point is checked before any work starts
        game, physics = point_configs(values, base)
        physics.substeps(game.control_period)
        physics.for_game(game)                                     # physics.sliding = refuse stops here
        validation.check_int("physics.solver_iterations", physics.solver_iterations, 1, validation.MAX_SOLVER_ITERATIONS)
    if policies is not None and str(policies) != NO_POLICIES and not Path(policies).exists():
        raise FileNotFoundError(f"--policies {policies}: no such run folder")
    if training_overrides and policies is not None:
        keys = ", ".join(k for k in training_overrides if k.partition(".")[0] in TRAINING_SECTIONS)
        if keys:
            raise ConfigError(f"--set {keys} shape the training of the learned pairs, which --policies {policies} skips")
    train_config = training_config(training_overrides, seed) if policies is None else None
    count = PRESETS[preset]["starts"] if starts is None else starts
    horizon = PRESETS[preset]["horizon_s"] if horizon_s is None else horizon_s
    plays = validation.check_horizon(horizon, GameConfig().control_period)
    validation.check_starts("--starts", count, plays)
    if workers is not None:
        validation.check_jobs(workers)
    start_points = evaluation_starts(count)
    out = outdir.check_folder(out)
    if policies not in (None, NO_POLICIES) and resume is not True:
        inside = Path(policies).resolve()
        if inside == out.resolve() or out.resolve() in inside.parents:
            raise ConfigError(f"--policies {policies} is inside --out {out}, whose earlier outputs a fresh study moves "
                              "aside: copy the policies elsewhere, or choose another --out")
    settings = {"grid": grid, "base": base, "preset": preset, "starts": count, "horizon_s": horizon, "policies": policies,
                "seed": seed}
    with outdir.door(out, "regimes", settings=settings, resume=resume, log=log):
        return _run(out, points, grid, base, preset, policies, train_config, start_points, horizon, plays, workers,
                    quiet, submit, log)


def _run(out, points, grid, base, preset, policies, train_config, start_points, horizon, plays, workers, quiet, submit,
         log) -> dict:
    begin = time.perf_counter()
    training = None
    try:
        if train_config is not None:
            training = train_policies(out, train_config, workers=workers, quiet=quiet, submit=submit, log=log)
            played = str(out / POLICIES_FOLDER)
            expect = list(PAIRS_LEARNED)
        else:
            played = None if policies is None else str(policies)
            expect = None
        digest = policies_digest(played) if played not in (None, NO_POLICIES) else None
        jobs = []
        for values in points:
            kwargs = {"values": values, "policies": played, "starts": start_points.tolist(), "plays": plays, "base": base,
                      "expect_pairs": expect}
            made_under = {k: v for k, v in kwargs.items() if k != "policies"}
            jobs.append(job_runner.Job(point_name(values), "pe_mujoco.study.studies.regimes:point_job", kwargs,
                                       fingerprint=fingerprint({**made_under, "policies": digest,
                                                                "classical_only": played == NO_POLICIES})))
        names = [job.name for job in jobs]
        if len(set(names)) != len(names):
            raise ConfigError("two grid points have the same name; use distinct values")
        results = job_runner.run_jobs(jobs, out, workers=workers, quiet=quiet, desc="regimes", submit=submit)
    except job_runner.JobMismatch as error:
        raise job_runner.JobMismatch(f"{error.args[0].split(';')[0]}: a regimes study resumes only with the settings "
                                     f"it was made with; use another --out, or drop --resume to start over (the "
                                     "earlier outputs are moved aside)") from None
    log(f"regimes: {len(jobs)} grid points done")
    study = {"grid": grid, "base": base, "preset": preset, "starts": start_points.tolist(), "horizon_s": horizon,
             "policies": policies, "played_policies": played, "training": training, "points": results,
             "wall_time_s": time.perf_counter() - begin,
             "job_time_s": float(sum(r.get("wall_time_s", 0.0) for r in results)) + (training["job_time_s"] if training else 0.0)}
    storage.write_json(out / "results.json", study)
    figures = draw(out, study)
    storage.write_text(out / "report.md", report_markdown(study, figures))
    return study


__all__ = ["PRESETS", "QUICK_GRID", "TRAINERS", "parse_grid_item", "point_configs", "point_job", "policies_digest",
           "probe", "run", "split_overrides", "train_job", "train_policies", "training_config"]
