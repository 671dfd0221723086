"""`pe-mujoco regimes`: where the ideal model fails.

A grid over any parameters (``physics.NAME``, ``game.NAME`` or ``speed_scale``, which multiplies
both speeds and so keeps their ratio, the game's geometry), on the physics preset "exact" (10 ms
steps: the default 20 ms model keeps its fidelity bounds at the paper's speeds only; ``--set
physics.preset=default`` runs it instead, and every point reports the bounds of both). At every
grid point:

* a **probe**: each robot at full lock for 30 s in physics mode; its achieved turning radius
  against the ideal R / tan(u_max), its speed against the command, the peak sideways speed of its
  rear axle, and the lateral acceleration the ideal circle needs, a = v^2 tan(u_max) / R, against
  the most friction can give, mu g (a Coulomb bound: a car cannot turn tighter than v^2 / (mu g));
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
the radius ratio over the grid, radius against a / mu g), report.md (a plain reading), policies/.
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
    with_overrides,
)
from .. import metrics as stats
from ..pipeline.techniques import LABELS
from ..runs import jobs as job_runner
from ..runs.checkpoint import fingerprint
from . import fidelity

G = 9.81
PAIRS_LEARNED = ("qlbgfc", "reward_ga", "qlambda")
QUICK_GRID = {"physics.friction": [1.2, 0.4, 0.1], "speed_scale": [1, 2, 4]}
PROBE_PERIODS = 300                  # 30 s at full lock
PROBE_SETTLE = 50                    # the first 5 s are left out of the circle fit
HOLDS_RADIUS = 0.01                  # the ideal prediction "holds" within 1% of R / tan(u)
PATH_GAP_HOLDS_M = 0.5               # ... and the classical pair's paths within 0.5 m (5 capture radii) on average
PRESETS = {"quick": {"starts": 13, "horizon_s": 60.0}, "full": {"starts": 25, "horizon_s": 120.0}}
TRAINERS = ("qlbgfc", "reward_ga")   # qlbgfc's training also gives the Q(lambda) tables: all of PAIRS_LEARNED
TRAIN_SCALE = "quick"
TRAINING_SECTIONS = ("qlambda", "stage1", "stage2", "reward_ga")   # --set keys that shape training, not the points
NO_POLICIES = "none"                 # --policies none: the classical pair only
POLICIES_FOLDER = "policies"


# --- the grid -------------------------------------------------------------------------------------
def parse_grid_item(text: str) -> tuple[str, list]:
    """'KEY=V1,V2,...' -> (KEY, [values]); each value is read as JSON (numbers, true/false, null)."""
    key, sep, values = text.partition("=")
    key = key.strip()
    if not sep or not key or not values.strip():
        raise ValueError(f"--grid takes KEY=V1,V2,... (for example physics.friction=1.2,0.4,0.1), got {text!r}")
    parsed = []
    for item in values.split(","):
        item = item.strip()
        try:
            parsed.append(json.loads(item))
        except json.JSONDecodeError:
            parsed.append(item)
    return key, parsed


PHYSICS_PRESET = "exact"             # beyond the paper's speeds the default 20 ms model's bounds do not hold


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
    return with_overrides(preset(TRAIN_SCALE, seed=seed, mode="kinematic"), dict(overrides or {}))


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
        raise RuntimeError(f"training left no {', '.join(missing)} in {folder}")
    log(f"regimes: learned pairs trained in kinematic mode at the {config.scale} scale (seed {config.seed}), "
        f"policies in {folder}")
    return {"mode": config.mode, "scale": config.scale, "seed": config.seed, "trainers": list(TRAINERS),
            "learning_time_s": {r["trainer"]: r["learning_time_s"] for r in results},
            "job_time_s": float(sum(r.get("wall_time_s", 0.0) for r in results)), "policies": POLICIES_FOLDER,
            "config": {section: data[section] for section in ("game", *TRAINING_SECTIONS)}}


# --- one grid point -------------------------------------------------------------------------------
def _fitted_radius(xy: np.ndarray) -> float:
    a = np.c_[2 * xy[:, 0], 2 * xy[:, 1], np.ones(len(xy))]
    cx, cy, k = np.linalg.lstsq(a, (xy ** 2).sum(axis=1), rcond=None)[0]
    return float(math.sqrt(max(k + cx * cx + cy * cy, 0.0)))


def probe(game: GameConfig, physics: PhysicsConfig) -> dict:
    """Each robot alone at full lock in physics mode: radius, speed, slip against the ideal model."""
    from ...core.game import BatchedGame
    sim_game = BatchedGame(game, 1, "physics", physics)
    sim_game.reset(np.array([[200.0, 200.0]]), max_plays=PROBE_PERIODS)       # far apart: they never meet
    limits = game.steer_limits
    poses, slip = [], []
    try:
        for _ in range(PROBE_PERIODS):
            sim_game.step([limits[PURSUER]], [limits[EVADER]])
            if sim_game.failed[0]:
                break
            poses.append(sim_game.simulator.poses[0].copy())
            slip.append(sim_game.simulator.lateral_slip()[0].copy())
    finally:
        sim_game.close()
    poses, slip = np.array(poses), np.abs(np.array(slip))
    out = {}
    for r, role in enumerate(ROLES):
        speed, wheelbase, limit = game.speeds[r], game.wheelbases[r], limits[r]
        ideal = wheelbase / math.tan(limit)
        demand = speed ** 2 * math.tan(limit) / wheelbase
        entry = {"speed": speed, "wheelbase": wheelbase, "steer": limit, "radius_ideal_m": ideal,
                 "lateral_demand_m_s2": demand, "friction_limit_m_s2": physics.friction * G,
                 "demand_over_friction": demand / (physics.friction * G),
                 "friction_circle_m": speed ** 2 / (physics.friction * G)}
        if len(poses) > PROBE_SETTLE + 10:
            track = poses[PROBE_SETTLE:, r]
            achieved = float(np.linalg.norm(np.diff(track[:, :2], axis=0), axis=1).mean() / game.control_period)
            radius = _fitted_radius(track[:, :2])
            entry.update(radius_m=radius, radius_ratio=radius / ideal, speed_achieved=achieved,
                         speed_ratio=achieved / speed, peak_slip_m_s=float(slip[:, r].max()),
                         holds=bool(abs(radius / ideal - 1) <= HOLDS_RADIUS))
        else:
            entry.update(radius_m=None, radius_ratio=None, speed_achieved=None, speed_ratio=None, peak_slip_m_s=None,
                         holds=False, diverged=True)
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


def path_gap(a: dict, b: dict) -> np.ndarray:
    """(B,) per start: the mean over the time both games ran of the larger of the two robots'
    distances between the kinematic and the physics path."""
    steps = np.minimum(a["plays"], b["plays"])
    gap = np.full(len(steps), np.nan)
    for i, n in enumerate(steps):
        n = int(n)
        if n < 1:
            continue
        d = np.linalg.norm(a["paths"][: n + 1, i, :, :2] - b["paths"][: n + 1, i, :, :2], axis=-1).max(axis=-1)
        gap[i] = d.mean()
    return gap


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
        raise RuntimeError(f"no policies for {', '.join(missing)} in {policies}")
    result = {"values": values, "game": dataclasses.asdict(game), "physics": dataclasses.asdict(physics),
              "probe": probe(game, physics), "bounds": fidelity.point_bounds(game, physics), "pairs": {}}
    paths = {}
    for name, pair in players.items():
        played = {mode: _play(game, physics, mode, pair, starts, plays) for mode in MODES}
        entry = {mode: _summary(played[mode]["capture_time"], played[mode]["failed"]) for mode in MODES}
        entry["physics"]["peak_slip_m_s"] = dict(zip(ROLES, map(float, played["physics"]["peak_slip"])))
        entry["physics"]["failed"] = int(played["physics"]["failed"].sum())
        played_out = ~played["kinematic"]["failed"] & ~played["physics"]["failed"]      # failed games compare nothing
        gap = np.where(played_out, path_gap(played["kinematic"], played["physics"]), np.nan)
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
        submit=None, base: dict | None = None, seed: int = 0, log=print) -> dict:
    """The grid study (resumable: finished points in `out` are kept). `grid`: {key: [values]};
    `base`: ``--set`` overrides: game., physics. and speed_scale values for every point, under the
    grid's, and the training sections' (qlambda., stage1., stage2., reward_ga.) for the learned
    pairs (see :func:`split_overrides`). `policies`: a reproduce run's folder (or its policies/
    folder), None (train the learned pairs here, in kinematic mode at the quick scale, with
    `seed`) or "none" (the classical pair only). `submit`: a jobs backend other than the local
    pool (e.g. :func:`pe_mujoco.study.runs.jobs.submitter` for Ray)."""
    base, training_overrides = split_overrides(base)
    if preset not in PRESETS:
        raise ValueError(f"preset must be one of {list(PRESETS)}, got {preset!r}")
    grid = dict(QUICK_GRID if not grid else grid)
    for key, values in grid.items():
        if not isinstance(values, (list, tuple)) or not values:
            raise ValueError(f"grid {key!r} needs a non-empty list of values, got {values!r}")
    points = [dict(zip(grid, combo)) for combo in itertools.product(*grid.values())]
    for values in points:                            # every point is checked before any work starts
        game, physics = point_configs(values, base)
        physics.substeps(game.control_period)
    if policies is not None and str(policies) != NO_POLICIES and not Path(policies).exists():
        raise FileNotFoundError(f"--policies {policies}: no such run folder")
    if training_overrides and policies is not None:
        keys = ", ".join(k for k in training_overrides if k.partition(".")[0] in TRAINING_SECTIONS)
        if keys:
            raise ConfigError(f"--set {keys} shape the training of the learned pairs, which --policies {policies} skips")
    train_config = training_config(training_overrides, seed) if policies is None else None
    count = PRESETS[preset]["starts"] if starts is None else starts
    horizon = PRESETS[preset]["horizon_s"] if horizon_s is None else horizon_s
    plays = round(horizon / GameConfig().control_period)
    start_points = evaluation_starts(count)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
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
            raise ValueError("two grid points have the same name; use distinct values")
        results = job_runner.run_jobs(jobs, out, workers=workers, quiet=quiet, desc="regimes", submit=submit)
    except job_runner.JobMismatch as error:
        raise job_runner.JobMismatch(f"{error.args[0].split(';')[0]}: a regimes study resumes only with the settings "
                                     f"it was made with; use another --out, or delete {out} to start over") from None
    log(f"regimes: {len(jobs)} grid points done")
    study = {"grid": grid, "base": base, "preset": preset, "starts": start_points.tolist(), "horizon_s": horizon,
             "policies": policies, "played_policies": played, "training": training, "points": results,
             "wall_time_s": time.perf_counter() - begin,
             "job_time_s": float(sum(r.get("wall_time_s", 0.0) for r in results)) + (training["job_time_s"] if training else 0.0)}
    storage.write_json(out / "results.json", study)
    figures = draw(out, study)
    storage.write_text(out / "report.md", report_markdown(study, figures))
    return study


# --- figures --------------------------------------------------------------------------------------
def _gap_value(point: dict, pair: str = "classical") -> float:
    value = point["pairs"][pair]["gap"]["path_gap_m"]["mean"]
    return np.nan if value is None else value


def draw(out: Path, study: dict) -> list[str]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    folder = Path(out) / "figures"
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    keys = list(study["grid"])
    points = study["points"]
    quantities = [("gap", "kinematic-physics path gap, classical pair [m]", _gap_value),
                  ("radius", "pursuer's achieved / ideal turning radius at full lock",
                   lambda p: p["probe"]["pursuer"]["radius_ratio"] or np.nan)]
    x_key = keys[0]
    y_key = keys[1] if len(keys) > 1 else None
    xs = list(dict.fromkeys(p["values"][x_key] for p in points))
    ys = list(dict.fromkeys(p["values"][y_key] for p in points)) if y_key else [None]
    rest = [k for k in keys[2:]]
    groups = list(dict.fromkeys(tuple(p["values"][k] for k in rest) for p in points))
    for tag, label, value_of in quantities:
        for group in groups:
            grid = np.full((len(ys), len(xs)), np.nan)
            for p in points:
                if tuple(p["values"][k] for k in rest) != group:
                    continue
                i = ys.index(p["values"][y_key]) if y_key else 0
                grid[i, xs.index(p["values"][x_key])] = value_of(p)
            fig, ax = plt.subplots(figsize=(1.6 + 1.3 * len(xs), 1.4 + 1.0 * len(ys)))
            image = ax.imshow(grid, cmap="magma_r" if tag == "gap" else "viridis", aspect="auto", origin="lower")
            for (i, j), v in np.ndenumerate(grid):
                if np.isfinite(v):
                    ax.text(j, i, f"{v:.2f}", ha="center", va="center",
                            color="white" if v > np.nanmean(grid) else "black", fontsize=9)
            ax.set_xticks(range(len(xs)), [str(x) for x in xs])
            ax.set_xlabel(x_key)
            ax.set_yticks(range(len(ys)), [str(y) for y in ys] if y_key else [""])
            if y_key:
                ax.set_ylabel(y_key)
            suffix = "" if not rest else "_" + "_".join(f"{k}={v}" for k, v in zip(rest, group))
            ax.set_title(label + (f"\n{suffix[1:]}" if suffix else ""), fontsize=9)
            fig.colorbar(image, ax=ax)
            fig.tight_layout()
            name = f"heatmap_{tag}{suffix}.png".replace("/", "-")
            fig.savefig(folder / name, dpi=120)
            plt.close(fig)
            written.append(f"figures/{name}")
    pairs = list(points[0]["pairs"]) if points else []
    if len(pairs) > 1:                    # every pair side by side: the path gap and the two capture rates
        from matplotlib.colors import LogNorm
        for group in groups:
            chosen = [p for p in points if tuple(p["values"][k] for k in rest) == group]
            gaps = np.full((len(pairs), len(ys), len(xs)), np.nan)
            rates = np.full((len(pairs), len(ys), len(xs), 2), np.nan)
            for p in chosen:
                i = ys.index(p["values"][y_key]) if y_key else 0
                j = xs.index(p["values"][x_key])
                for n, pair in enumerate(pairs):
                    gaps[n, i, j] = _gap_value(p, pair)
                    rates[n, i, j] = [p["pairs"][pair][mode]["capture_rate"]["rate"] for mode in MODES]
            finite = gaps[np.isfinite(gaps) & (gaps > 0)]
            norm = LogNorm(vmin=max(finite.min(), 1e-3), vmax=max(finite.max(), 1e-2)) if finite.size else None
            fig, axes = plt.subplots(1, len(pairs), figsize=(0.4 + (1.3 * len(xs) + 0.6) * len(pairs), 1.6 + 1.0 * len(ys)),
                                     squeeze=False)
            for n, (pair, ax) in enumerate(zip(pairs, axes[0])):
                image = ax.imshow(gaps[n], cmap="magma_r", norm=norm, aspect="auto", origin="lower")
                for (i, j), v in np.ndenumerate(gaps[n]):
                    if np.isfinite(v):
                        k, ph = rates[n, i, j]
                        dark = norm is not None and norm(v) > 0.55
                        ax.text(j, i, f"{v:.2f} m\n{k:.0%}→{ph:.0%}", ha="center", va="center", fontsize=7,
                                color="white" if dark else "black")
                ax.set_xticks(range(len(xs)), [str(x) for x in xs])
                ax.set_xlabel(x_key)
                ax.set_yticks(range(len(ys)), [str(y) for y in ys] if y_key and n == 0 else [""] * len(ys))
                if y_key and n == 0:
                    ax.set_ylabel(y_key)
                ax.set_title(LABELS.get(pair, pair), fontsize=9)
            suffix = "" if not rest else "_" + "_".join(f"{k}={v}" for k, v in zip(rest, group))
            fig.suptitle("kinematic-physics path gap [m] per pair (log colour); capture rate kinematic→physics"
                         + (f"; {suffix[1:]}" if suffix else ""), fontsize=9)
            fig.colorbar(image, ax=list(axes[0]), shrink=0.9, label="path gap [m]")
            name = f"heatmap_gap_pairs{suffix}.png".replace("/", "-")
            fig.savefig(folder / name, dpi=120, bbox_inches="tight")
            plt.close(fig)
            written.append(f"figures/{name}")
    # achieved radius against the friction demand at the speed each car kept, with the Coulomb bound:
    # R >= v^2 / (mu g), i.e. R / R_ideal >= v^2 tan(u) / (L mu g)
    fig, ax = plt.subplots(figsize=(5.5, 4))
    ratio_axis = np.geomspace(0.01, 20, 200)
    ax.plot(ratio_axis, np.ones_like(ratio_axis), "k:", lw=1, label="ideal model: R / tan u")
    ax.plot(ratio_axis, ratio_axis, "k--", lw=1, label="Coulomb bound: R ≥ v² / (μg)")
    highest = 1.0
    for role, marker in (("pursuer", "o"), ("evader", "s")):
        demand, ratio = [], []
        for p in points:
            q = p["probe"][role]
            if q["radius_ratio"]:
                demand.append(q["speed_achieved"] ** 2 * math.tan(q["steer"]) / (q["wheelbase"] * q["friction_limit_m_s2"]))
                ratio.append(q["radius_ratio"])
        ax.scatter(demand, ratio, marker=marker, label=f"{role} at full lock")
        highest = max([highest, *ratio])
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_ylim(0.7, 1.5 * highest)
    ax.set_xlabel("v² tan u / (L μg) at the speed the car kept")
    ax.set_ylabel("achieved / ideal turning radius")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    fig.savefig(folder / "radius_vs_demand.png", dpi=120)
    plt.close(fig)
    written.append("figures/radius_vs_demand.png")
    return written


# --- report ---------------------------------------------------------------------------------------
def _fmt(value, spec=".2f", none="–"):
    return none if value is None or (isinstance(value, float) and not math.isfinite(value)) else format(value, spec)


def _ci(summary: dict) -> str:
    mean, (low, high) = summary["mean"], summary["ci95"]
    if mean is None:
        return "–"
    return f"{mean:.1f}" + (f" [{low:.1f}, {high:.1f}]" if low is not None else "")


def point_reading(point: dict) -> str:
    """One line: does the ideal prediction hold here, and why (not)."""
    values = ", ".join(f"{k} = {v}" for k, v in point["values"].items())
    probe_p = point["probe"]["pursuer"]
    physics = point["physics"]
    reasons = []
    for role in ROLES:
        p = point["probe"][role]
        if p["radius_ratio"] is None:
            reasons.append(f"the {role}'s physics diverged")
            continue
        if p["demand_over_friction"] > 1:
            kept = p["speed_achieved"]
            text = (f"the {role}'s ideal circle needs v²/R = {p['lateral_demand_m_s2']:.2f} m/s² > μg = "
                    f"{p['friction_limit_m_s2']:.2f} m/s²: it slides and turns on {p['radius_m']:.1f} m "
                    f"(ideal {p['radius_ideal_m']:.2f} m)")
            if abs(p["speed_ratio"] - 1) > 0.02:
                text += (f", its drive also slips: it keeps {kept:.2f} m/s of its {p['speed']:g} m/s, at which friction "
                         f"allows no circle under v²/μg = {kept ** 2 / p['friction_limit_m_s2']:.1f} m")
            else:
                text += f" against the friction circle v²/μg = {p['friction_circle_m']:.1f} m"
            reasons.append(text)
            continue
        elif not p["holds"]:
            reasons.append(f"the {role} turns on {p['radius_m']:.2f} m against the ideal {p['radius_ideal_m']:.2f} m "
                           f"(v²/R = {p['lateral_demand_m_s2']:.2f} m/s² is {p['demand_over_friction']:.0%} of μg: "
                           f"the tyres slip before they saturate)")
        if p["speed_ratio"] is not None and abs(p["speed_ratio"] - 1) > 0.02:
            reasons.append(f"the {role} holds only {p['speed_ratio']:.0%} of its speed")
    rate_note = None
    if physics.get("steer_rate_limit"):
        r = physics["steer_rate_limit"]
        u, v, length = point["game"]["pursuer_steer_limit"], point["game"]["pursuer_speed"], point["game"]["pursuer_wheelbase"]
        lag = v / length * (math.tan(u) * u / r + math.log(math.cos(u)) / r)        # heading lost to the ramp
        rate_note = (f"the steering rate limit of {r:g} rad/s takes {u / r:.2f} s ({u / r / point['game']['control_period']:.0f} "
                     f"control periods) to reach the pursuer's full lock, which costs it {lag:.2f} rad of heading per turn")
    classical = point["pairs"]["classical"]
    gap = classical["gap"]["path_gap_m"]["mean"]
    same = classical["gap"]["same_outcome"]
    if reasons:
        verdict = "fails"
        if rate_note:
            reasons.append(rate_note)
    elif (gap is None or gap < PATH_GAP_HOLDS_M) and same == 1.0:
        verdict = "holds"
        if rate_note:
            reasons.append(rate_note + ", little at this speed")
    else:
        verdict = "holds for the steady turns but not for the paths"
        worst = max(point["probe"][r]["demand_over_friction"] for r in ROLES)
        slip = max(classical["physics"]["peak_slip_m_s"].values())
        if rate_note:
            reasons.append(rate_note + f" (every full-lock circle is within 1%, a/μg up to {worst:.2f} < 1: the late "
                           "turns, not friction, part the paths)")
        else:
            reasons.append(f"every full-lock circle is within 1% (a/μg up to {worst:.2f} < 1), but in the chase's "
                           f"transients the rear axles slip sideways at up to {slip:.2f} m/s and the closed loop amplifies it")
    rate_k = classical["kinematic"]["capture_rate"]["rate"]
    rate_p = classical["physics"]["capture_rate"]["rate"]
    text = (f"**{values}**: the ideal prediction {verdict}"
            f" (pursuer radius {_fmt(probe_p['radius_ratio'], '.3f')}× ideal, classical paths {_fmt(gap)} m apart on average, "
            f"capture rate {_fmt(rate_k, '.0%')} ideal vs {_fmt(rate_p, '.0%')} physics)")
    if reasons:
        text += ": " + "; ".join(reasons)
    learned = []
    for name, entry in point["pairs"].items():
        if name == "classical":
            continue
        k, ph = (entry[mode]["capture_rate"]["rate"] for mode in MODES)
        learned.append(f"{LABELS.get(name, name)} {_fmt(k, '.0%')} → {_fmt(ph, '.0%')}, paths "
                       f"{_fmt(entry['gap']['path_gap_m']['mean'])} m apart")
    if learned:
        text += ". Learned pairs, capture rate ideal → physics: " + "; ".join(learned)
    return text + "."


def _policies_sentence(study: dict) -> str:
    training = study.get("training")
    if training:
        times = training["learning_time_s"]
        spent = sum(sum(t.values()) for t in times.values())
        return (f"The learned pairs (QLBGFC, the reward-based GA, Q(λ) only) were trained once by this study in "
                f"{training['mode']} mode at the {training['scale']} scale (seed {training['seed']}, {spent:.1f} s of "
                f"learning; policies in `{training['policies']}/`) and are played at every grid point as they are: "
                f"trained on the paper's speeds, friction and steering, they meet the point's physics and speeds untrained.")
    if study.get("policies") in (None, NO_POLICIES):
        return "Only the classical pair is played (`--policies none`)."
    return (f"The learned pairs are those of `{study['policies']}`, played at every grid point as they are "
            f"(trained on the run's own game).")


def report_markdown(study: dict, figures: list[str] | None = None) -> str:
    points = study["points"]
    pairs = list(points[0]["pairs"]) if points else []
    lines = ["# Where the ideal model fails", "",
             f"Grid: {', '.join(f'`{k}` = {v}' for k, v in study['grid'].items())}; {len(study['starts'])} evader starts "
             f"(the paper's (6, 7) first), {study['horizon_s']:g} s per game, pairs: {', '.join(pairs)}; "
             f"the jobs took {study.get('job_time_s', study['wall_time_s']):.0f} s of compute "
             f"({study['wall_time_s']:.0f} s wall clock for this call, finished jobs resumed)."
             + (f" Every point also has {', '.join(f'`{k}` = {v}' for k, v in study['base'].items())}." if study.get("base") else ""),
             "", _policies_sentence(study), "",
             "The ideal model (eq. 1) turns each car on the circle R / tan u at its speed v. That needs a lateral "
             "acceleration a = v² tan u / R; tyre friction can give at most μg, so a car whose ideal circle needs "
             "more cannot follow it and slides onto a circle of at least v² / (μg) (Coulomb). A steering-rate limit "
             "r delays every turn: ramping to u costs (v / R)(u tan u + ln cos u) / r of heading. The probe (each "
             "robot alone at full lock for 30 s in physics mode) measures the friction effect at each grid point; "
             "the games measure what both do to the chase.", "",
             "## Reading", ""]
    lines += [f"- {point_reading(p)}" for p in points]
    lines += ["", "## Probe: each robot at full lock in physics mode", "",
              "| point | robot | v [m/s] | a / μg | radius / ideal | speed / command | peak slip [m/s] |",
              "|---|---|---|---|---|---|---|"]
    for p in points:
        values = ", ".join(f"{k}={v}" for k, v in p["values"].items())
        for role in ROLES:
            q = p["probe"][role]
            lines.append(f"| {values} | {role} | {q['speed']:g} | {q['demand_over_friction']:.2f} | "
                         f"{_fmt(q['radius_ratio'], '.3f')} | {_fmt(q['speed_ratio'], '.3f')} | {_fmt(q['peak_slip_m_s'], '.3f')} |")
    if points and "bounds" in points[0]:
        lines += ["", "## Fidelity bounds at each grid point", "",
                  "The four bounds of `pe-mujoco models` (radius within 1%, full lock within 2%, open-loop gap "
                  "within 0.4 m over 20 s, classical capture within 1 s of the ideal model) measured at each point, "
                  "for the model this study ran and for the other preset's step and servos (`exact`: 10 ms; "
                  "`default`: 20 ms) at the same point: a bound that fails for both is the physics leaving the ideal "
                  "model; one that fails for the 20 ms model only is its coarser step.", "",
                  "| point | model | radius | full lock | open loop [m] | capture [s] |", "|---|---|---|---|---|---|"]
        for p in points:
            values = ", ".join(f"{k}={v}" for k, v in p["values"].items())
            for model, b in p["bounds"].items():
                lines.append(f"| {values} | {model} | " + " | ".join(
                    f"{_fmt(b[name], '.1%' if name in ('radius', 'full_lock') else '.2f')} {'✓' if b['holds'][name] else '✗'}"
                    for name in fidelity.BOUNDS) + " |")
    lines += ["", "## Games: capture and the kinematic-physics gap", "",
              "| point | pair | capture rate kin / phys | capture time kin [s] (95% CI) | capture time phys [s] (95% CI) | "
              "path gap [m] (max) | same outcome | peak slip phys (p / e) [m/s] |",
              "|---|---|---|---|---|---|---|---|"]
    for p in points:
        values = ", ".join(f"{k}={v}" for k, v in p["values"].items())
        for name, entry in p["pairs"].items():
            k, ph, gap = entry["kinematic"], entry["physics"], entry["gap"]
            slip = ph["peak_slip_m_s"]
            lines.append(f"| {values} | {name} | {_fmt(k['capture_rate']['rate'], '.0%')} / {_fmt(ph['capture_rate']['rate'], '.0%')} | "
                         f"{_ci(k['capture_time_s'])} | {_ci(ph['capture_time_s'])} | {_fmt(gap['path_gap_m']['mean'])} "
                         f"({_fmt(gap['path_gap_max_m'])}) | {_fmt(gap['same_outcome'], '.0%')} "
                         f"| {slip['pursuer']:.3f} / {slip['evader']:.3f} |")
    if figures:
        lines += ["", "## Figures", ""] + [f"![{Path(f).stem}]({f})" for f in figures]
    return "\n".join(lines) + "\n"


__all__ = ["PRESETS", "QUICK_GRID", "TRAINERS", "draw", "parse_grid_item", "point_configs", "point_job", "policies_digest",
           "probe", "report_markdown", "run", "split_overrides", "train_job", "train_policies", "training_config"]
