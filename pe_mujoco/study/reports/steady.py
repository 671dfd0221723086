"""The steady-state part of `pe-mujoco models` (:func:`pe_mujoco.study.studies.fidelity.steady_table`) as
markdown: each model against the converged reference on the grid, and the reference's steady states."""
from __future__ import annotations

from ...core.steady import point_label
from .format import NONE, number, percent

SHORT = {"grip": "grip", "drift": "drift", "spin-out": "spin", "unsteady": "unsteady", "failed": "failed",
         "refused": "refused"}


def _steps(physics_points: list[dict]) -> str:
    """The steps (ms) a model's points ran at, e.g. "20 / 2" (refused points aside)."""
    steps = sorted({p["timestep"] for p in physics_points if p["timestep"] is not None}, reverse=True)
    return " / ".join(f"{s * 1000:g}" for s in steps) or NONE


def models_markdown(table: dict) -> str:
    """One row a model: the steps it ran at, how many grid points give the reference's steady state, and the
    least lateral demand a / μg of the sliding rule (both cars' full-lock circles) at which one does not."""
    count = len(table["reference"]["points"])
    lines = [f"| model | step [ms] | right (of {count}) | wrong | refused | first wrong at the rule's demand | "
             "worst radius error | worst speed error | worst at |", "|---|---|---|---|---|---|---|---|---|"]
    rows = {**table.get("checks", {}), **table["models"]}
    for name, row in rows.items():
        first = row.get("wrong_from_demand")
        lines.append(f"| {name} | {_steps(row['points'])} | {row['right']} | {row['wrong']} | {row['refused']} | "
                     f"{NONE if first is None else f'{first:.2f}'} | {percent(row['worst_radius'], 1)} | "
                     f"{percent(row['worst_speed'], 1)} | {row['worst_at'] or NONE} |")
    return "\n".join(lines) + "\n"


def _cell(point: dict) -> str:
    if point["radius_m"] is None:
        return SHORT[point["class"]]
    return f"{SHORT[point['class']]} {point['radius_m']:.2f} / {point['speed_m_s']:.2f}"


def reference_markdown(table: dict) -> str:
    """The reference's steady state at every grid point: a row per car, μ, steering and drive, a column per
    speed scale; each cell the class and radius [m] / speed [m/s] of the reference point."""
    points = table["reference"]["points"]
    scales = sorted({p["speed_scale"] for p in points})
    rows: dict[tuple, dict] = {}
    for p in points:
        drive = "unlimited" if p["force_limit"] is None else f"≤ {p['force_limit']:g} N"
        key = (p["role"], p["friction"], round(p["steer"], 6), drive)
        rows.setdefault(key, {})[p["speed_scale"]] = p
    header = " | ".join(f"×{s:g}" for s in scales)
    lines = [f"| car | μ | u [rad] | drive | {header} |", "|---|---|---|---|" + "---|" * len(scales)]
    for (role, friction, steer, drive), cells in rows.items():
        speeds = [cells[s] for s in scales if s in cells]
        cell = " | ".join(_cell(c) for c in speeds)
        lines.append(f"| {role} | {friction:g} | {steer:g} | {drive} | {cell} |")
    return "\n".join(lines) + "\n"


def wrong_points_markdown(table: dict, model: str) -> str:
    """The points where `model` does not give the reference's steady state, one line each."""
    lines = [f"- {point_label(p)}: {_cell(p)} against {p['reference_class']} (radius "
             f"{number(p['radius_error'], '.1%')}, speed {number(p['speed_error'], '.1%')} off)"
             for p in table["models"][model]["points"] if p["right"] is False]
    return "\n".join(lines) + ("\n" if lines else "")


def steady_markdown(table: dict) -> str:
    return ("Models against the converged reference (`" + table["reference"]["name"] + "`) on the grid\n\n"
            + models_markdown(table) + "\nThe converged steady states (class, radius [m] / speed [m/s] of the rear "
            "axle centre)\n\n" + reference_markdown(table))
