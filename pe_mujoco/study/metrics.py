"""Summary statistics for studies over seeds and starts: means with Student-t confidence
intervals and capture rates."""
from __future__ import annotations

import math

import numpy as np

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
