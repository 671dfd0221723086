"""The two documented ablations of phase 1, measured over seeds (issue 11, item 4).

For each of the four readings -- qlambda.alpha_schedule (episode = alpha 1/i per episode, eq. 21;
play = 1/t per play overall) times game.reward (paper = eq. 8; difference = successive eq. 8
differences) -- and each seed, train QLBGFC (phase 1, stages 1 and 2; the same random stream as
`reproduce --seed N`) and measure:

    q          per robot: N_eff = final ||Q||_1 / max|Q| over training (and over the final table's
               own max|Q|), the final Q range, the range over training, the final ||Q||_1, and the
               shape of the ||Q||_1 curve (share of rising steps, the episode it levels off at, its
               peak over its final value, samples) -- pe_mujoco.study.metrics.q_statistics
    heldout    on the 200 held-out starts of pe_mujoco.study.studies.seeds (the same for every reading and
               seed): QLBGFC's pursuer against the classical evader and the classical pursuer
               against QLBGFC's evader (capture rate, mean capture time)

Writes OUT/summary.json (per seed and aggregate: mean, 95% interval, min, max over seeds),
OUT/summary.md (the table and findings of pe_mujoco.study.reports.reproduce.q_ablation_markdown) and
OUT/digest.json (the figures report.md cites: copy it over pe_mujoco/study/reports/q_ablations.json,
the package data that pe_mujoco.study.reports.reproduce.measured_q_ablations reads).

    python experiments/q_ablations.py --out runs/q_ablations --seeds 5            # paper scale, kinematic
    python experiments/q_ablations.py --out /tmp/qa --seeds 2 --scale quick
"""
import argparse
import time
from pathlib import Path

from pe_mujoco.core import files as storage
from pe_mujoco.core.config import preset, with_overrides
from pe_mujoco.study import metrics as stats
from pe_mujoco.study.pipeline import driver
from pe_mujoco.study.pipeline import techniques as tech
from pe_mujoco.study.reports import reproduce as report
from pe_mujoco.study.studies.seeds import HELDOUT_STARTS, HeldoutGames, heldout_starts, outcome

MATCHUPS = (("qlbgfc", "classical"), ("classical", "qlbgfc"))
ROLES = ("pursuer", "evader")


def one_run(alpha_schedule: str, reward: str, seed: int, scale: str, mode: str) -> dict:
    config = with_overrides(preset(scale, seed=seed, mode=mode),
                            {"qlambda.alpha_schedule": alpha_schedule, "game.reward": reward})
    start = time.perf_counter()
    trained = {"qlbgfc": driver.train("qlbgfc", config)}
    train_s = time.perf_counter() - start
    phase1 = trained["qlbgfc"].phase1
    players = {name: driver.policies_of(name, trained, config) for name in ("qlbgfc", "classical")}
    games = HeldoutGames(config, heldout_starts(config.game))
    try:
        heldout = {}
        for pursuer, evader in MATCHUPS:
            rollout = games.play(players[pursuer][0], players[evader][1])
            heldout[tech.matchup_key(pursuer, evader)] = outcome(rollout.capture_time, rollout.failed)
    finally:
        games.close()
    return {"seed": seed, "q": stats.q_statistics(phase1.q_norm, phase1.q_min, phase1.q_max),
            "phase1_capture_rate": float(phase1.episode_captured.mean()), "heldout": heldout,
            "learning_time_s": trained["qlbgfc"].learning_time_s, "train_s": train_s}


def over_seeds(values) -> dict:
    values = [float(v) for v in values if v is not None]
    entry = stats.mean_ci(values)
    entry.update(min=min(values) if values else None, max=max(values) if values else None)
    return entry


def aggregate(runs: list[dict]) -> dict:
    q = {}
    for role in ROLES:
        per = [run["q"][role] for run in runs]
        q[role] = {key: over_seeds([p[key] for p in per]) for key in ("n_eff", "n_eff_final", "q_norm_final")}
        for key in ("q_range_final", "q_range"):
            q[role][key] = {"low": over_seeds([p[key][0] for p in per]), "high": over_seeds([p[key][1] for p in per])}
        for key in ("rising_share", "levels_off_episode", "peak_over_final"):
            q[role][key] = over_seeds([p["curve"][key] for p in per])
    heldout = {key: over_seeds([run["heldout"][key]["capture_rate"] for run in runs]) for key in runs[0]["heldout"]}
    times = {key: over_seeds([run["heldout"][key]["capture_time_mean_s"] for run in runs]) for key in runs[0]["heldout"]}
    return {"q": q, "heldout": heldout, "heldout_capture_time_mean_s": times,
            "phase1_capture_rate": over_seeds([run["phase1_capture_rate"] for run in runs]),
            "train_s": over_seeds([run["train_s"] for run in runs])}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, required=True, help="folder for summary.json and summary.md")
    parser.add_argument("--seeds", type=int, default=5, help="seeds 0 ... K-1 (default 5)")
    parser.add_argument("--scale", default="paper", choices=("paper", "quick"))
    parser.add_argument("--mode", default="kinematic", choices=("kinematic", "physics"))
    args = parser.parse_args()
    if args.seeds < 1:
        parser.error(f"--seeds must be >= 1, got {args.seeds}")
    args.out.mkdir(parents=True, exist_ok=True)
    seeds = list(range(args.seeds))
    per_reading, started = {}, time.perf_counter()
    for alpha_schedule, reward in report.Q_READINGS:
        name = report.reading_name(alpha_schedule, reward)
        per_reading[name] = []
        for seed in seeds:
            run = one_run(alpha_schedule, reward, seed, args.scale, args.mode)
            per_reading[name].append(run)
            q = run["q"]
            print(f"{name:20s} seed {seed}: N_eff {q['pursuer']['n_eff']:.0f} / {q['evader']['n_eff']:.0f}, "
                  f"held-out {run['heldout']['qlbgfc_vs_classical']['capture_rate']:.2f} / "
                  f"{run['heldout']['classical_vs_qlbgfc']['capture_rate']:.2f} ({run['train_s']:.1f} s)", flush=True)
    config = preset(args.scale, mode=args.mode)
    summary = {"seeds": seeds, "scale": args.scale, "mode": args.mode, "heldout_starts": HELDOUT_STARTS,
               "horizon_s": config.eval_plays * config.game.control_period,
               "command": f"python experiments/q_ablations.py --out {args.out} --seeds {args.seeds} --scale {args.scale} "
                          f"--mode {args.mode}",
               "wall_time_s": time.perf_counter() - started,
               "per_seed": per_reading, "aggregate": {name: aggregate(runs) for name, runs in per_reading.items()}}
    storage.write_json(args.out / "summary.json", summary)
    storage.write_json(args.out / "digest.json", report.q_ablation_digest(summary))     # q_ablations.json's form
    lines = ["# Q(λ) ablations: α schedule × reward", "", *report.q_ablation_markdown(summary), "",
             f"Command: `{summary['command']}` ({summary['wall_time_s']:.0f} s)."]
    storage.write_text(args.out / "summary.md", "\n".join(lines) + "\n")
    print(args.out / "summary.md")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
