"""The team-size study's report (`pe-mujoco teams`): report.md and figures/, from results.json alone."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ...core.files import read_json
from ..pipeline import techniques as tech
from .figures import save
from .format import percent, plus_minus

SETTING_LABELS = {"kinematic": "ideal (kinematic)", "physics": "physics", "physics+collide": "physics, cars collide"}


def matchup_label(key: str) -> str:
    """"qlbgfc@kinematic/team/vs_learned" -> "QLBGFC (trained in kinematic, team games) vs its learned evaders"."""
    if key.startswith("classical/"):
        return f"classical team vs the {key.split('vs_')[1]} evader"
    controller, source, versus = key.split("/")
    technique, _, mode = controller.partition("@")
    trained = "team games" if source == "team" else "1v1 games, transferred"
    against = "its learned evaders" if versus == "vs_learned" else f"the {versus[3:]} evader"
    return f"{tech.LABELS[technique]} (trained in {mode}, {trained}) vs {against}"


def cell(entry: dict | None) -> str:
    if entry is None:
        return "–"
    rate = entry["rate"]
    text = (plus_minus(rate, percent) if rate["mean"] is not None else "–")
    time = entry["time_s"]
    if time["mean"] is not None:
        text += f", {plus_minus(time, lambda v: f'{v:.1f}')} s"
    if entry["failed"]:
        text += f" ({entry['failed']} failed)"
    return text


def report_markdown(results: dict) -> str:
    settings, data = results["settings"], results["results"]
    sizes = settings["sizes"]
    lines = ["# Teams: what team size changes", "",
             f"{settings['seeds']} seed(s), scale `{settings['scale']}`, trained in {', '.join(settings['modes'])}; "
             f"{settings['starts']} held-out team starts per size (drawn for that size, never trained on), horizon "
             f"{settings['horizon_s']:.0f} s. Each cell: the capture rate (every evader caught), then the team's "
             "capture time over the captured games, each a mean over seeds with its 95% t-interval; failed games "
             "(diverged physics) are counted apart, never as captures or escapes. Each seed's figures are in "
             "results.json.", ""]
    for setting, matchups in data.items():
        lines += [f"## Evaluated in {SETTING_LABELS.get(setting, setting)}", "",
                  "| matchup | " + " | ".join(sizes) + " |", "|---|" + "---|" * len(sizes)]
        for key in sorted(matchups, key=lambda k: (not k.startswith("classical"), k)):
            lines.append(f"| {matchup_label(key)} | " + " | ".join(cell(matchups[key].get(size)) for size in sizes) + " |")
        lines.append("")
    lines += reading(results)
    return "\n".join(lines) + "\n"


def _verdict(first: dict, second: dict) -> str:
    """"beats" / "trails" where the two 95% intervals over seeds do not overlap, else "is level with"."""
    def bounds(entry):
        half = entry["half_width"] or 0.0
        return entry["mean"] - half, entry["mean"] + half
    (low1, high1), (low2, high2) = bounds(first), bounds(second)
    if low1 > high2:
        return "beats"
    if high1 < low2:
        return "trails"
    return "is level with (the 95% intervals overlap)"


def reading(results: dict) -> list[str]:
    """A plain reading: where more pursuers help, where transfer matches team training, where physics differs."""
    data, sizes = results["results"], results["settings"]["sizes"]
    lines = ["## Reading", ""]
    for setting, matchups in data.items():
        for evader in ("classical", "sharp-turn"):
            classical = matchups.get(f"classical/vs_{evader}", {})
            rates = [classical.get(size, {}).get("rate", {}).get("mean") for size in sizes]
            times = [classical.get(size, {}).get("time_s", {}).get("mean") for size in sizes]
            if any(r is not None for r in rates):
                shown = ", ".join(f"{size} {percent(r) if r is not None else '–'}"
                                  + (f" in {t:.1f} s" if t is not None else "") for size, r, t in zip(sizes, rates, times))
                lines.append(f"- {SETTING_LABELS.get(setting, setting)}: the classical team against the {evader} evader: "
                             f"{shown}.")
        for key in sorted(k for k in matchups if k.endswith("/team/vs_classical")):
            transfer = key.replace("/team/", "/1v1/")
            for size in sizes:
                team_rate = matchups[key].get(size, {}).get("rate", {}).get("mean")
                moved = matchups.get(transfer, {}).get(size, {}).get("rate", {}).get("mean")
                if team_rate is not None and moved is not None and size != "1v1":
                    verdict = _verdict(matchups[key][size]["rate"], matchups[transfer][size]["rate"])
                    technique, _, mode = key.split("/")[0].partition("@")
                    lines.append(f"- {SETTING_LABELS.get(setting, setting)}, {size}: {tech.LABELS[technique]} trained in "
                                 f"{mode} team games {verdict} its 1v1 controllers (trained in {mode}) transferred, "
                                 f"against the classical evader ({percent(team_rate)} against {percent(moved)}, "
                                 "means over seeds).")
    return lines + [""]


def draw_all(out: Path, results: dict | None = None) -> list[Path]:
    """figures/capture_time_vs_size.png: the team's capture time (mean over seeds, 95% interval) against the
    team size, each technique (team-trained, against the classical evader) and the classical team, one panel
    per evaluation setting."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    out = Path(out)
    results = results or read_json(out / "results.json")
    data, sizes = results["results"], results["settings"]["sizes"]
    fig, axes = plt.subplots(1, len(data), figsize=(5 * len(data), 4), squeeze=False)
    for ax, (setting, matchups) in zip(axes[0], data.items()):
        keys = ["classical/vs_classical"] + sorted(k for k in matchups if k.endswith("/team/vs_classical"))
        for key in keys:
            if key not in matchups:
                continue
            technique = key.split("@")[0].split("/")[0]
            means = [matchups[key].get(s, {}).get("time_s", {}).get("mean") for s in sizes]
            half = [matchups[key].get(s, {}).get("time_s", {}).get("half_width") for s in sizes]
            x = np.arange(len(sizes))
            y = np.array([np.nan if v is None else v for v in means], dtype=float)
            err = np.array([0.0 if v is None else v for v in half], dtype=float)
            ax.errorbar(x, y, yerr=err, marker="o", capsize=3, color=tech.COLORS.get(technique, "k"),
                        label=matchup_label(key).split(" vs ")[0])
        ax.set_xticks(range(len(sizes)), sizes)
        ax.set_xlabel("team size (pursuers v evaders)")
        ax.set_ylabel("team capture time (s)")
        ax.set_title(f"against the classical evader: {SETTING_LABELS.get(setting, setting)}", fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6)
    path = out / "figures" / "capture_time_vs_size.png"
    save(fig, path)
    written = [path]
    played = results.get("paths")
    if played and (out / "paths.npz").is_file():
        written.append(draw_paths(out, played))
    return written


def draw_paths(out: Path, played: dict) -> Path:
    """figures/paths_ideal_vs_physics.png: the one team game of paths.npz in each setting, side by side."""
    import matplotlib.pyplot as plt

    from ...core.files import read_npz
    paths = read_npz(Path(out) / "paths.npz")
    n = played["pursuers"]
    fig, axes = plt.subplots(1, len(paths), figsize=(4.5 * len(paths), 4.2), squeeze=False)
    for ax, (setting, path) in zip(axes[0], paths.items()):
        for r in range(path.shape[1]):
            pursuer = r < n
            color = plt.cm.Reds(0.9 - 0.4 * r / max(n, 1)) if pursuer else plt.cm.Blues(0.9 - 0.4 * (r - n) / max(path.shape[1] - n, 1))
            ax.plot(path[:, r, 0], path[:, r, 1], "-" if pursuer else "--", color=color,
                    label=f"pursuer_{r}" if pursuer else f"evader_{r - n}")
        outcome = played["games"][setting]
        caught = ", ".join("escape" if t is None else f"{t:.1f} s" for t in outcome["capture_time_s"])
        ax.set_title(f"{SETTING_LABELS.get(setting, setting)}: {caught}", fontsize=8)
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6)
    fig.suptitle(f"{tech.LABELS[played['technique']]} ({played['size']}, trained in {played['trained_in']}, seed 0) from "
                 "held-out start 0", fontsize=9)
    path = Path(out) / "figures" / "paths_ideal_vs_physics.png"
    save(fig, path)
    return path
