"""Figures and report of a comparison study, drawn from its results.json and paths.npz alone
(`python experiments/compare_figures.py DIR` redraws them without retraining). Keys as in
:mod:`pe_mujoco.study.pipeline.techniques`: `summary[eval_mode]["qlbgfc@kinematic"]`,
`cross_play[eval_mode]["qlbgfc_vs_classical"]`."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ...core.files import read_npz  # noqa: E402
from ..pipeline import techniques as tech  # noqa: E402
from .figures import LABELS, save  # noqa: E402
from .format import percent, plus_minus  # noqa: E402


def _techniques(results) -> tuple:
    return tuple(results.get("techniques", tech.NAMES))


def _modes(results) -> list:
    """The evaluation modes, each once (a repeated mode is a determinism check, not another column)."""
    return list(dict.fromkeys(results["modes"]))


def _entry(results, technique, train_mode, eval_mode):
    return results["summary"][eval_mode][tech.controller_key(technique, train_mode)]


def _matchup(results, eval_mode, pursuer, evader):
    return results["cross_play"][eval_mode][tech.matchup_key(pursuer, evader)]


def _rate(entry) -> float:
    """The capture rate, NaN when no game was played to an outcome (every one failed)."""
    return np.nan if entry["rate"] is None else entry["rate"]


def _fmt_rate(entry) -> str:
    return percent(entry["rate"])


def _fmt_rate_played(entry) -> str:
    """The rate, and when games failed, over how many games it is and how many failed (not results)."""
    failed = entry.get("failed", 0)
    if not failed:
        return percent(entry["rate"])
    played = entry["games"] - failed
    if not played:
        return f"no rate (all {entry['games']} games failed)"
    return f"{percent(entry['rate'])} of the {played} games played to an outcome ({failed} of {entry['games']} failed)"


def failure_lead(results: dict) -> list[str]:
    """The opening line when games failed: how many, and that they are in no figure ("most" leads in bold)."""
    entries = [e for mode in results["summary"].values() for e in mode.values()]
    entries += [e for mode in results["cross_play"].values() for e in mode.values()]
    failed, games = sum(e.get("failed", 0) for e in entries), sum(e["games"] for e in entries)
    if not failed:
        return []
    most = "**Most games failed**: " if 2 * failed > games else ""
    return [f"- {most}{failed} of the {games} evaluation games failed (diverged physics) and are not results: every "
            "rate, time and distance here is over the games that did not fail."]


def _fmt_seed_rate(entry) -> str:
    """The mean of the seeds' own capture rates ± its 95% t half-width, and each seed's captures
    ("–" where a result of an earlier release lacks them)."""
    over = entry.get("rate_over_seeds")
    if not over or over["mean"] is None:
        return "–"
    return plus_minus(over, percent) + f" ({', '.join(str(c) for c in entry['captured_per_seed'])})"


def _per_seed(entry) -> str:
    """ " (captures per seed: 25, 0, 10)" for a study of several seeds, else nothing."""
    counts = entry.get("captured_per_seed") or []
    return f" (per seed {', '.join(str(c) for c in counts)})" if len(counts) > 1 else ""


def _fmt_time(entry) -> str:
    return plus_minus(entry["capture_time_s"], lambda v: f"{v:.1f}")


def draw_all(out: Path, results: dict) -> list[Path]:
    techniques = _techniques(results)
    out = Path(out)
    figures = out / "figures"
    modes = _modes(results)
    written = []

    paths_file = out / "paths.npz"
    if paths_file.exists():
        paths = read_npz(paths_file)
        fig, axes = plt.subplots(1, len(techniques), figsize=(4 * len(techniques), 4.2), squeeze=False)
        axes = axes[0]
        trained = modes[0]
        for ax, technique in zip(axes, techniques):
            for eval_mode, style in (("kinematic", "--"), ("physics", "-")):
                key = tech.evaluated_key(eval_mode, tech.controller_key(technique, trained))
                if key not in paths:
                    continue
                path = paths[key][:601]
                ax.plot(path[:, 0, 0], path[:, 0, 1], "r" + style, lw=1.2, label=f"pursuer ({eval_mode})")
                ax.plot(path[:, 1, 0], path[:, 1, 1], "b" + style, lw=1.2, label=f"evader ({eval_mode})")
            ax.set_title(f"{LABELS[technique]}" + ("" if technique == "classical" else f" (trained {trained})"), fontsize=9)
            ax.set_aspect("equal", adjustable="datalim")
            ax.grid(alpha=0.3)
        axes[0].legend(fontsize=7)
        fig.suptitle("Paths from (6, 7), seed 0: ideal (dashed) vs physics (solid)")
        save(fig, figures / "paths_ideal_vs_physics.png")
        written.append(figures / "paths_ideal_vs_physics.png")

    fig, ax = plt.subplots(figsize=(8, 4))
    width = 0.8 / len(modes)
    for k, eval_mode in enumerate(modes):
        means, errors = [], []
        for technique in techniques:
            ct = _entry(results, technique, eval_mode, eval_mode)["capture_time_s"]
            means.append(np.nan if ct["mean"] is None else ct["mean"])
            errors.append(0.0 if ct["half_width"] is None else ct["half_width"])
        ax.bar(np.arange(len(techniques)) + k * width, means, width, yerr=errors, capsize=3, label=f"{eval_mode} (trained and evaluated)")
    ax.set_xticks(np.arange(len(techniques)) + width * (len(modes) - 1) / 2, [LABELS[t] for t in techniques], fontsize=8)
    ax.set_ylabel("capture time (s), mean ± 95% CI")
    ax.set_title(f"Capture time over {results['seeds']} seeds x {len(results['starts'])} starts (captures only)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, axis="y")
    save(fig, figures / "capture_time_ci.png")
    written.append(figures / "capture_time_ci.png")

    fig, axes = plt.subplots(1, len(modes), figsize=(6 * len(modes), 5), squeeze=False)
    for ax, eval_mode in zip(axes[0], modes):
        rates = np.array([[_rate(_matchup(results, eval_mode, p, e)) for e in techniques] for p in techniques])
        image = ax.imshow(rates, vmin=0, vmax=1, cmap="viridis")
        for i, p in enumerate(techniques):
            for j, e in enumerate(techniques):
                entry = _matchup(results, eval_mode, p, e)
                ax.text(j, i, f"{_fmt_rate(entry)}\n{_fmt_time(entry)} s", ha="center", va="center", fontsize=7,
                        color="k" if rates[i, j] >= 0.6 else "w")
        ax.set_xticks(range(len(techniques)), [LABELS[t] for t in techniques], rotation=20, fontsize=7)
        ax.set_yticks(range(len(techniques)), [LABELS[t] for t in techniques], fontsize=7)
        ax.set_xlabel("evader")
        ax.set_ylabel("pursuer")
        ax.set_title(f"cross-play capture rate, {eval_mode}")
        fig.colorbar(image, ax=ax, fraction=0.046)
    save(fig, figures / "cross_play.png")
    written.append(figures / "cross_play.png")

    curves = results["learning_curves"]
    fig, axes = plt.subplots(1, 2, figsize=(12, 4))
    for mode in modes:
        norms = next((curves[k]["q_norm"] for k in (tech.controller_key(t, mode) for t in ("qlbgfc", "qlambda"))
                      if "q_norm" in curves.get(k, {})), None)
        if norms:
            mean = np.mean(np.array(norms), axis=0)
            for r, role in enumerate(("pursuer", "evader")):
                axes[0].plot(mean[:, r], label=f"{role}, {mode}", ls="-" if mode == "physics" else "--")
        for name, label in (("qlbgfc", "stage 2 (capture time)"), ("reward_ga", "reward GA (reward)")):
            best = curves.get(tech.controller_key(name, mode), {}).get("ga_best")
            if best:
                axes[1].plot(np.mean(np.array(best), axis=0)[:, 0], label=f"{label}, {mode}", ls="-" if mode == "physics" else "--")
    axes[0].set_xlabel("episode")
    axes[0].set_ylabel("‖Q‖₁ (mean over seeds)")
    axes[1].set_xlabel("GA iteration")
    axes[1].set_ylabel("best pursuer fitness (mean over seeds)")
    for ax in axes:
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:         # a study without that curve leaves the axis empty
            ax.legend(fontsize=7)
    fig.suptitle("Learning curves: ideal (dashed) vs physics (solid)")
    save(fig, figures / "learning_curves.png")
    written.append(figures / "learning_curves.png")
    return written


def reading(results: dict) -> list[str]:
    """A short plain reading of the tables, generated from the numbers."""
    techniques = _techniques(results)
    modes, lines = _modes(results), []
    for eval_mode in modes:
        ranked = sorted(techniques, key=lambda t: (-(_entry(results, t, eval_mode, eval_mode)["rate"] or 0),
                                                   _entry(results, t, eval_mode, eval_mode)["capture_time_s"]["mean"] or np.inf))
        best = _entry(results, ranked[0], eval_mode, eval_mode)
        lines.append(f"- In {eval_mode} mode (trained there), {LABELS[ranked[0]]} captures most often "
                     f"({_fmt_rate_played(best)}, {_fmt_time(best)} s); the order is " + ", ".join(LABELS[t] for t in ranked) + ".")
    if len(modes) == 2:
        source, target = modes
        for technique in techniques[1:]:
            native = _fmt_rate_played(_entry(results, technique, target, target))
            transferred = _fmt_rate_played(_entry(results, technique, source, target))
            lines.append(f"- {LABELS[technique]} trained in {source} mode captures in {transferred} of {target} games, "
                         f"against {native} when trained in {target}.")
    measured = {k: v for k, v in results["divergence"].items() if v["mean_m"]["mean"] is not None}
    if measured:
        worst = max(measured, key=lambda k: measured[k]["mean_m"]["mean"])
        technique, trained = tech.parse_controller_key(worst)
        first, second = results["modes"][:2]
        failed = measured[worst].get("failed", 0)
        lines.append(f"- The same controllers drift furthest apart between the {first} and {second} evaluations for "
                     f"{LABELS[technique]}" + (f" trained in {trained}" if trained else "")
                     + f" ({measured[worst]['mean_m']['mean']:.2f} m on average"
                     + (f", over the {measured[worst]['games'] - failed} games that failed in neither; {failed} did)"
                        if failed else ")") + ".")
    elif results["divergence"]:
        lines.append("- No trajectory divergence is measured: every game failed in one of the two evaluations.")
    for eval_mode in modes:
        pursuer = max(techniques, key=lambda p: np.nan_to_num(np.nanmean([_rate(_matchup(results, eval_mode, p, e))
                                                                           for e in techniques]), nan=-1.0))
        evader = min(techniques, key=lambda e: np.nan_to_num(np.nanmean([_rate(_matchup(results, eval_mode, p, e))
                                                                          for p in techniques]), nan=2.0))
        lines.append(f"- Cross-play in {eval_mode} mode: the strongest pursuer is {LABELS[pursuer]}, the hardest evader "
                     f"to catch {LABELS[evader]}.")
    return lines


def report_markdown(results: dict) -> str:
    techniques = _techniques(results)
    modes = _modes(results)
    n_starts = len(results["starts"])
    lines = [f"# Ideal vs physics: {results['seeds']} seeds x {n_starts} starts, scale `{results['scale']}`", "",
             f"Horizon {results['horizon_s']:.0f} s per game. Capture time: mean ± 95% CI (Student t) over the captured "
             "games of all seeds and starts; rate: captured / games of all seeds and starts, and over seeds: the mean of "
             "each seed's own rate ± its 95% CI (Student t over the seeds), with each seed's captures. "
             "Gap: mean capture time minus the classical "
             "strategy's in the same evaluation mode. A failed game (diverged physics) is neither a capture nor an "
             "escape: it is counted apart and left out of the rate.", "", "## Reading", ""]
    lines += failure_lead(results) + reading(results)
    lines += ["", "## Capture rate and time", "",
              "| technique | trained in | evaluated in | capture rate | over seeds | capture time (s) | gap to classical (s) | failed |",
              "|---|---|---|---|---|---|---|---|"]
    for technique in techniques:
        for train_mode in ([None] if technique == "classical" else modes):
            for eval_mode in modes:
                entry = _entry(results, technique, train_mode, eval_mode)
                gap = entry["gap_to_classical_s"]
                rate = _fmt_rate(entry)
                lines.append(f"| {LABELS[technique]} | {train_mode or '–'} | {eval_mode} | {rate} ({entry['captured']}/{entry['games']}) "
                             f"| {_fmt_seed_rate(entry)} | {_fmt_time(entry)} | {'–' if gap is None else f'{gap:+.1f}'} "
                             f"| {entry.get('failed', 0)} |")
    if results["divergence"]:
        first, second = results["modes"][:2]
        lines += ["", f"## {first.capitalize()} vs {second} trajectories of the same controllers", "",
                  "| technique | trained in | mean distance (m) | max distance (m) | games failed (left out) |",
                  "|---|---|---|---|---|"]
        for key, entry in results["divergence"].items():
            technique, trained = tech.parse_controller_key(key)
            mean = entry["mean_m"]
            shown = "–" if mean["mean"] is None else f"{mean['mean']:.2f} ± {mean['half_width'] or 0:.2f}"
            peak = "–" if entry["max_m"] is None else f"{entry['max_m']:.2f}"
            lines.append(f"| {LABELS[technique]} | {trained or '–'} | {shown} | {peak} | {entry.get('failed', 0)} |")
    for eval_mode in modes:
        lines += ["", f"## Cross-play, {eval_mode} mode (rows: pursuer, columns: evader; rate, capture time)", "",
                  "| pursuer \\ evader | " + " | ".join(LABELS[t] for t in techniques) + " |", "|---" * (len(techniques) + 1) + "|"]
        for p in techniques:
            cells = [_matchup(results, eval_mode, p, e) for e in techniques]
            lines.append(f"| {LABELS[p]} | " + " | ".join(f"{_fmt_rate(c)}, {_fmt_time(c)} s{_per_seed(c)}" for c in cells) + " |")
    lines += ["", "## Learning time per job (s, mean ± 95% CI over seeds)", "", "| training | mode | stage | time |",
              "|---|---|---|---|"]
    for key, stages in results["learning_time_s"].items():
        trainer, mode = tech.parse_controller_key(key)
        for stage, entry in stages.items():
            lines.append(f"| {LABELS[trainer]} | {mode} | {stage} | {entry['mean']:.1f}"
                         + (f" ± {entry['half_width']:.1f}" if entry["half_width"] else "") + " |")
    lines += ["", "Figures: `figures/paths_ideal_vs_physics.png`, `figures/capture_time_ci.png`, `figures/cross_play.png`, "
              "`figures/learning_curves.png`."]
    return "\n".join(lines) + "\n"
