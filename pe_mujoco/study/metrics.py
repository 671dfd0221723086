"""What the studies measure, below both the studies and their reports: means with Student-t
confidence intervals, capture rates, how far apart two games' paths are, the circle a car turns on,
and the shape of a Q(lambda) run's tables."""
from __future__ import annotations

import math

import numpy as np

from ..core.geometry import fitted_circle

# two-sided 95% Student-t quantiles for 1-30 degrees of freedom (standard tables); beyond 30 a
# Cornish-Fisher expansion around the normal quantile is accurate to better than 1e-4
_T975_SMALL = dict(enumerate([12.7062, 4.3027, 3.1824, 2.7764, 2.5706, 2.4469, 2.3646, 2.3060, 2.2622, 2.2281,
                              2.2010, 2.1788, 2.1604, 2.1448, 2.1314, 2.1199, 2.1098, 2.1009, 2.0930, 2.0860,
                              2.0796, 2.0739, 2.0687, 2.0639, 2.0595, 2.0555, 2.0518, 2.0484, 2.0452, 2.0423], start=1))
_Z975 = 1.959963984540054


def t_quantile_975(dof: int) -> float:
    """The 0.975 quantile of Student's t with `dof` degrees of freedom."""
    if dof < 1:
        raise ValueError(f"degrees of freedom must be >= 1, got {dof}")
    if dof in _T975_SMALL:
        return _T975_SMALL[dof]
    z, v = _Z975, float(dof)
    return (z + (z ** 3 + z) / (4 * v) + (5 * z ** 5 + 16 * z ** 3 + 3 * z) / (96 * v ** 2)
            + (3 * z ** 7 + 19 * z ** 5 + 17 * z ** 3 - 15 * z) / (384 * v ** 3))


def mean_ci(samples) -> dict:
    """Mean and 95% confidence interval (Student t) of finite samples; NaN entries are ignored."""
    values = np.asarray(samples, dtype=float)
    values = values[np.isfinite(values)]
    n = int(values.size)
    if n == 0:
        return {"n": 0, "mean": None, "ci95": [None, None], "half_width": None}
    mean = float(values.mean())
    if n == 1:
        return {"n": 1, "mean": mean, "ci95": [None, None], "half_width": None}
    half = t_quantile_975(n - 1) * float(values.std(ddof=1)) / math.sqrt(n)
    return {"n": n, "mean": mean, "ci95": [mean - half, mean + half], "half_width": half}


def capture_rate(capture_times, failed=None) -> dict:
    """Share of the games played to an outcome that ended in capture (a capture time is finite;
    NaN is an escape). Failed games (a diverged world, `failed` True) are neither: they are counted
    on their own and left out of the rate."""
    times = np.asarray(capture_times, dtype=float)
    failed = np.zeros(times.shape, dtype=bool) if failed is None else np.asarray(failed, dtype=bool)
    played = times[~failed]
    captured = int(np.isfinite(played).sum())
    return {"captured": captured, "escaped": int(played.size - captured), "failed": int(failed.sum()),
            "games": int(times.size), "rate": captured / played.size if played.size else None}


# --- how far apart two games' paths are ----------------------------------------------------------
# Four measures, each with its own use (a path is (plays + 1, 2, 3): per period, each robot's x, y,
# heading; a batch of paths is (plays + 1, B, 2, 3)):
#   mean_path_distance                 both robots, over the longer game: the shorter holds its end pose
#   mean_path_distance_over_games      the same, averaged over a batch of games from the same starts
#   path_distance_while_both_play      both robots, over the time both games still play: (mean, max)
#   mean_larger_robot_distance_while_both_play   the farther-apart robot at each period, over that time
def mean_path_distance(path: np.ndarray, reference: np.ndarray) -> float:
    """Mean distance (m) between two games' robot positions at equal times; the shorter game
    holds its last pose. Paths are (plays + 1, 2, 3)."""
    length = max(len(path), len(reference))
    pad = lambda p: np.concatenate([p, np.repeat(p[-1:], length - len(p), axis=0)])   # noqa: E731
    return float(np.linalg.norm(pad(path)[..., :2] - pad(reference)[..., :2], axis=-1).mean())


def mean_path_distance_over_games(rollout, reference) -> float | None:
    """Mean over games of mean_path_distance between two recorded rollouts from the same starts,
    over the games that failed in neither (a failed game has no path to compare); None when every
    game failed in one or the other."""
    failed = np.zeros(rollout.trajectory.shape[1], dtype=bool)
    for played in (rollout, reference):
        if getattr(played, "failed", None) is not None:
            failed |= np.asarray(played.failed, dtype=bool)
    gaps = [mean_path_distance(rollout.trajectory[: rollout.plays[b] + 1, b], reference.trajectory[: reference.plays[b] + 1, b])
            for b in range(rollout.trajectory.shape[1]) if not failed[b]]
    return float(np.mean(gaps)) if gaps else None


def path_distance_while_both_play(first: np.ndarray, first_plays: np.ndarray, second: np.ndarray, second_plays: np.ndarray):
    """Per game: (mean, max) distance between the two runs' reference points (both robots) over
    the time both are still playing. Trajectories are (T + 1, B, 2, 3)."""
    means, maxima = [], []
    for b in range(first.shape[1]):
        length = int(min(first_plays[b], second_plays[b])) + 1
        gap = np.linalg.norm(first[:length, b, :, :2] - second[:length, b, :, :2], axis=-1)
        means.append(float(gap.mean()))
        maxima.append(float(gap.max()))
    return np.array(means), np.array(maxima)


def mean_larger_robot_distance_while_both_play(a: dict, b: dict) -> np.ndarray:
    """(B,) per start: the mean over the time both games ran of the larger of the two robots'
    distances between the two games' paths (`a`, `b`: {"paths": (plays + 1, B, 2, 3), "plays": (B,)});
    NaN where either game played no period."""
    steps = np.minimum(a["plays"], b["plays"])
    gap = np.full(len(steps), np.nan)
    for i, n in enumerate(steps):
        n = int(n)
        if n < 1:
            continue
        d = np.linalg.norm(a["paths"][: n + 1, i, :, :2] - b["paths"][: n + 1, i, :, :2], axis=-1).max(axis=-1)
        gap[i] = d.mean()
    return gap


# --- the circle a car turns on ------------------------------------------------------------------
def fitted_circle_radius(xy: np.ndarray) -> float:
    """Radius (m) of the least-squares circle (Kasa fit) through points (N, 2)
    (:func:`pe_mujoco.core.geometry.fitted_circle`: a track that does not move gives 0)."""
    return fitted_circle(xy)[2]


# --- the shape of a Q(lambda) run's tables (experiments/q_ablations.py) -----------------------
def q_curve_shape(q_norm, tolerance: float = 0.05) -> dict:
    """The shape of a ||Q||_1 curve (episodes,): the share of episode-to-episode steps that do not
    fall (1 = monotone), the first episode (1-based) after which it stays within `tolerance` of its
    final value (levels off), and its peak over its final value (1 = no overshoot)."""
    curve = np.asarray(q_norm, dtype=float)
    final = curve[-1]
    steps = np.diff(curve)
    outside = np.flatnonzero(np.abs(curve - final) > tolerance * abs(final))
    return {"rising_share": float(np.mean(steps >= 0)) if steps.size else 1.0,
            "levels_off_episode": int(outside[-1] + 2) if outside.size else 1,
            "peak_over_final": float(curve.max() / final) if final else None,
            "at_episode": {str(e): float(curve[e - 1]) for e in (1, 10, 100, len(curve) // 2, len(curve)) if e <= len(curve)}}


def q_statistics(q_norm, q_min, q_max) -> dict:
    """Per robot, from phase 1's history (episodes, 2): N_eff = final ||Q||_1 / max|Q| over training
    (the paper's reading of Fig. 9 / Fig. 10) and over the final table's own max|Q|, the final
    range, the range over training, the final ||Q||_1 and the curve's shape."""
    stats = {}
    for r, role in enumerate(("pursuer", "evader")):
        norm = float(q_norm[-1, r])
        train = [float(q_min[:, r].min()), float(q_max[:, r].max())]
        final = [float(q_min[-1, r]), float(q_max[-1, r])]
        stats[role] = {"n_eff": norm / max(abs(train[0]), abs(train[1]), 1e-300),
                       "n_eff_final": norm / max(abs(final[0]), abs(final[1]), 1e-300),
                       "q_range_final": final, "q_range": train, "q_norm_final": norm,
                       "curve": q_curve_shape(q_norm[:, r])}
    return stats
