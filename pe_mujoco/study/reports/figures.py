"""The paper's figures (Fig. 5-10), drawn from a run folder's saved files, never from memory,
so they can be redrawn without retraining (`experiments/redraw_figures.py`)."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ...control.fuzzy import membership_functions  # noqa: E402
from ...core.config import ROLES  # noqa: E402
from ...core.files import read_json, read_npz, save_figure  # noqa: E402
from ..pipeline import techniques as tech  # noqa: E402

SHARP_TURN = tech.matchup_key("classical", "sharp_turn")          # the classical pursuer against the sharp-turn evader
LABELS = {**tech.LABELS, SHARP_TURN: "classical vs sharp-turn evader"}
COLORS = {**tech.COLORS, SHARP_TURN: "tab:purple"}


def plot_paths(ax, paths: dict, names, *, title: str, max_samples: int = 601, pursuers: int = 1) -> None:
    """Pursuers solid, evaders dashed (every robot of a team game: paths (T + 1, R, 3), the first
    `pursuers` the pursuers); a game longer than max_samples (60 s at T = 0.1 s) is cut there."""
    for name in names:
        path = paths[name]
        label = LABELS[name]
        if len(path) > max_samples:
            label += f" (first {max_samples - 1} of {len(path) - 1} plays)"
            path = path[:max_samples]
        robots = path.shape[1]
        for r in range(robots):
            role, member = ("pursuer", r) if r < pursuers else ("evader", r - pursuers)
            who = role if robots == 2 else f"{role}_{member}"
            ax.plot(path[:, r, 0], path[:, r, 1], "-" if r < pursuers else "--", color=COLORS[name],
                    label=f"{label}: {who}" if robots == 2 or member == 0 else None)
            if r < pursuers:
                ax.plot(path[-1, r, 0], path[-1, r, 1], "o", color=COLORS[name], ms=4)
    ax.plot(0, 0, "k^", ms=6)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title(title)


def save(fig, path: Path) -> None:
    """Lay out, save atomically as PNG and close a figure."""
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)


def draw_all(out: Path, results: dict | None = None) -> list[Path]:
    """Draw Fig. 5-10 into out/figures from out's history, trajectories and policies."""
    out = Path(out)
    figures = out / "figures"
    written = []
    paths = read_npz(out / "trajectories.npz")
    tag = f"({results['mode']}, seed {results['seed']})" if results else ""
    team = (results or {}).get("team")
    pursuers = team["pursuers"] if team else 1
    if team:
        tag = f"({team['pursuers']}v{team['evaders']}, " + tag[1:]

    fig, ax = plt.subplots(figsize=(6, 5))
    plot_paths(ax, paths, ["qlambda"], title=f"Fig. 7: paths with Q(λ)-learning only {tag}", pursuers=pursuers)
    save(fig, figures / "fig7_paths_qlambda.png")
    fig, ax = plt.subplots(figsize=(6, 5))
    plot_paths(ax, paths, ["classical", "reward_ga", "qlbgfc"], title=f"Fig. 8: paths of the techniques {tag}",
               pursuers=pursuers)
    save(fig, figures / "fig8_paths_techniques.png")
    written += [figures / "fig7_paths_qlambda.png", figures / "fig8_paths_techniques.png"]

    history = read_npz(out / "history" / "phase1.npz")
    episodes = np.arange(1, len(history["q_norm"]) + 1)
    curves = {"fig9_q_norm.png": ("‖Q‖₁ (eq. 25)", "Fig. 9: convergence of Q(λ)-learning", [("q_norm", "")]),
              "fig10_q_range.png": ("Q", "Fig. 10: upper and lower bounds of the Q values",
                                    [("q_max", " max"), ("q_min", " min")])}
    for name, (ylabel, title, series) in curves.items():
        fig, ax = plt.subplots(figsize=(6, 4))
        for r, role in enumerate(ROLES):
            for key, suffix in series:
                ax.plot(episodes, history[key][:, r], label=role + suffix)
        ax.set_xlabel("episode")
        ax.set_ylabel(ylabel)
        ax.set_title(title)
        ax.legend()
        ax.grid(alpha=0.3)
        save(fig, figures / name)
    written += [figures / "fig9_q_norm.png", figures / "fig10_q_range.png"]

    x = np.linspace(-1, 1, 201)
    for number, role in ((5, "pursuer"), (6, "evader")):
        params = np.asarray(read_json(out / "policies" / f"qlbgfc_{role}.json")["params"])
        mf = membership_functions(params, x)
        fig, axes = plt.subplots(1, 2, figsize=(8, 3))
        for n, (ax, name) in enumerate(zip(axes, ("δ", "δ̇"))):
            for k, label in zip(np.argsort(params[3 * n: 3 * n + 3]), ("N", "Z", "P")):
                ax.plot(x, mf[n, k], label=label)
            ax.set_xlabel(f"{name} ({role})")
            ax.set_ylim(0, 1.05)
            ax.legend()
            ax.grid(alpha=0.3)
        fig.suptitle(f"Fig. {number}: tuned MFs of the {role}'s controller")
        path = figures / f"fig{number}_{role}_mfs.png"
        save(fig, path)
        written.append(path)
    return written
