"""How every report writes a number: one copy of each formatter the markdown writers share.

One rounding rule for percentages: Python's fixed-point rounding of 100 x the value, the
``{:.0%}`` format (so 0.965, whose double is a little under it, prints 96% in every report). A
missing value (None, or NaN from an empty sample) prints as an en dash.
"""
from __future__ import annotations

import math

NONE = "–"


def number(value, spec=".2f", none=NONE):
    """`value` by the format `spec`; `none` for None or a non-finite float."""
    return none if value is None or (isinstance(value, float) and not math.isfinite(value)) else format(value, spec)


def percent(value, digits: int = 0) -> str:
    """A share as a percentage: 0.25 -> "25%" ("–" for None)."""
    return number(value, f".{digits}%")


def capture_time(value, outcome: str | None = None, *, failed: str = "FAILED", escape: str = "escape") -> str:
    """A capture time in seconds; `escape` for None (no capture), `failed` for a failed game."""
    if outcome == "failed":
        return failed
    return escape if value is None else f"{value:.2f} s"


def plus_minus(entry: dict, fmt) -> str:
    """A mean_ci entry as "mean ± half-width" (the mean alone from one sample), each by `fmt`."""
    if entry["mean"] is None:
        return NONE
    if entry["half_width"] is None:
        return fmt(entry["mean"])
    return f"{fmt(entry['mean'])} ± {fmt(entry['half_width'])}"


def with_interval(summary: dict) -> str:
    """A mean_ci entry as "mean [low, high]" (the 95% interval), to 0.1."""
    mean, (low, high) = summary["mean"], summary["ci95"]
    if mean is None:
        return NONE
    return f"{mean:.1f}" + (f" [{low:.1f}, {high:.1f}]" if low is not None else "")


def mean_and_range(entry: dict, fmt="{:.0f}") -> str:
    """A figure over seeds ({mean, min, max}) as "mean (min–max)", or the mean alone when every seed agrees."""
    if entry["mean"] is None:
        return NONE
    if entry["min"] == entry["max"]:
        return fmt.format(entry["mean"])
    return f"{fmt.format(entry['mean'])} ({fmt.format(entry['min'])}–{fmt.format(entry['max'])})"


def rate_over_seeds(entry: dict) -> str:
    """A capture rate over seeds: mean, and the range over seeds (min–max)."""
    if entry["mean"] is not None and entry["min"] == entry["max"] and entry["n"] > 1:
        return f"{percent(entry['mean'])} (all seeds)"
    return mean_and_range(entry, "{:.0%}")
