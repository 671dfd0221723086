"""report.md and figures/ of `pe-mujoco regimes` (:mod:`pe_mujoco.study.studies.regimes`), drawn
from the study's results.json alone: heat maps of the kinematic-physics path gap and of the radius
ratio over the grid, radius against a / mu g, and a plain reading of every grid point."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ...core.config import MODES, ROLES
from ..pipeline.techniques import LABELS
from .format import number as _fmt
from .format import with_interval as _ci

# _fmt and _ci: the names these bodies had in studies/regimes.py, kept for the merge with the physics branch

PATH_GAP_HOLDS_M = 0.5               # ... and the classical pair's paths within 0.5 m (5 capture radii) on average
NO_POLICIES = "none"                 # --policies none: the classical pair only (the study's value, its report's reading)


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
            how = {"spin-out": "it spins out (the drive holds the rear wheels' speed, the rear axle breaks away)",
                   "unsteady": "it slides with no steady state", "drift": "it drifts",
                   "grip": "it still grips"}.get(p.get("steady_state"), "it slides")
            text = (f"the {role}'s ideal circle needs v²/R = {p['lateral_demand_m_s2']:.2f} m/s² > μg = "
                    f"{p['friction_limit_m_s2']:.2f} m/s²: {how} and turns on {p['radius_m']:.1f} m "
                    f"(ideal {p['radius_ideal_m']:.2f} m)")
            if abs(p["speed_ratio"] - 1) > 0.02:
                why = ("its drive's force limit holds" if physics.get("drive_force_limit") is not None
                       else "its drive also slips: it keeps")
                text += (f", {why} {kept:.2f} m/s of its {p['speed']:g} m/s, at which friction "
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


def failure_lead(study: dict) -> list[str]:
    """When games failed: how many of the study's games, first ("Most games failed" when more than half)."""
    entries = [mode for point in study["points"] for pair in point["pairs"].values()
               for key, mode in pair.items() if key != "gap" and isinstance(mode, dict) and "outcomes" in mode]
    games = sum(len(e["outcomes"]) for e in entries)
    failed = sum(e["outcomes"].count("failed") for e in entries)
    if not failed:
        return []
    most = "**Most games failed**: " if 2 * failed > games else ""
    return [f"{most}{failed} of the {games} games failed (diverged physics) and are not results: every rate, time "
            "and gap here is over the games that did not fail.", ""]


def report_markdown(study: dict, figures: list[str] | None = None) -> str:
    points = study["points"]
    pairs = list(points[0]["pairs"]) if points else []
    lines = ["# Where the ideal model fails", "",
             f"Grid: {', '.join(f'`{k}` = {v}' for k, v in study['grid'].items())}; {len(study['starts'])} evader starts "
             f"(the paper's (6, 7) first), {study['horizon_s']:g} s per game, pairs: {', '.join(pairs)}; "
             f"the jobs took {study.get('job_time_s', study['wall_time_s']):.0f} s of compute "
             f"({study['wall_time_s']:.0f} s wall clock for this call, finished jobs resumed)."
             + (f" Every point also has {', '.join(f'`{k}` = {v}' for k, v in study['base'].items())}." if study.get("base") else ""),
             "", *failure_lead(study), _policies_sentence(study), "",
             "The ideal model (eq. 1) turns each car on the circle R / tan u at its speed v. That needs a lateral "
             "acceleration a = v² tan u / R; tyre friction can give at most μg, so a car whose ideal circle needs "
             "more cannot follow it and slides onto a circle of at least v² / (μg) (Coulomb). A steering-rate limit "
             "r delays every turn: ramping to u costs (v / R)(u tan u + ln cos u) / r of heading. The probe (each "
             "robot alone at full lock in physics mode for 80 s, the last 20 s read: `pe_mujoco.core.steady`) "
             "measures the friction effect at each grid point and names its steady state (grip: the ideal circle "
             "within 5%; drift: a steady circle off it; spin-out: rear-axle slip above 45° with the rear wheels "
             "faster than the car; unsteady: none); the games measure what both do to the chase.", "",
             "## Reading", ""]
    lines += [f"- {point_reading(p)}" for p in points]
    lines += ["", "## Probe: each robot at full lock in physics mode", "",
              "| point | robot | v [m/s] | a / μg | step [ms] | steady state | radius / ideal | speed / command | "
              "rear-axle slip [°] |", "|---|---|---|---|---|---|---|---|---|"]
    for p in points:
        values = ", ".join(f"{k}={v}" for k, v in p["values"].items())
        for role in ROLES:
            q = p["probe"][role]
            step = None if q.get("timestep") is None else q["timestep"] * 1000
            lines.append(f"| {values} | {role} | {q['speed']:g} | {q['demand_over_friction']:.2f} | {_fmt(step, 'g')} | "
                         f"{q.get('steady_state', '–')} | {_fmt(q['radius_ratio'], '.3f')} | {_fmt(q['speed_ratio'], '.3f')} | "
                         f"{_fmt(q.get('slip_deg'), '.1f')} |")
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


__all__ = ["NO_POLICIES", "draw", "failure_lead", "point_reading", "report_markdown"]
