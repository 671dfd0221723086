"""The PPO baseline over seeds and training budgets: how long must PPO train before its pursuer catches
the classical evader as often as the classical pursuer does, in every seed?

    python experiments/sb3_ppo_seeds.py --out runs/sb3_seeds --seeds 3 --timesteps 480000 --eval-at 120000,240000

Each seed S is one run of experiments/sb3_ppo.py (its defaults, `--seed S`, the arguments after `--`
passed on), trained once to --timesteps and scored on the same held-out starts at each --eval-at step
count and at the end, in each --eval-mode; the classical pursuer is scored on the same starts. A seed
whose run ends finished leaves `seed_S.json`, so a second call runs only the missing seeds. Writes
summary.json and summary.md: at each budget and mode, the held-out capture rate as a mean over seeds
with its 95% t-interval, each seed's rate, and whether every seed reaches the classical pursuer's rate.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))


def summarise(runs: dict[int, dict]) -> dict:
    """{"budgets": [{"steps", "learning_time_s": mean_ci, "modes": {mode: {"rate": mean_ci, "per_seed": [...],
    "time_s": mean_ci of the seeds' mean capture times, "classical": rate, "classical_time_s",
    "every_seed_reaches_classical": bool}}}], "seeds": [...]}."""
    from pe_mujoco.study.metrics import mean_ci
    seeds = sorted(runs)
    steps = sorted({point["steps"] for run in runs.values() for point in run["checkpoints"]})
    budgets = []
    for budget in steps:
        points = {seed: next(p for p in runs[seed]["checkpoints"] if p["steps"] == budget) for seed in seeds}
        modes = {}
        for mode in points[seeds[0]]["held_out"]:
            rates = [points[seed]["held_out"][mode]["capture_rate"] for seed in seeds]
            times = [points[seed]["held_out"][mode]["mean_capture_time_s"] for seed in seeds]
            classical = runs[seeds[0]]["compare"][mode]["classical"]
            modes[mode] = {"rate": mean_ci(rates), "per_seed": rates,
                           "time_s": mean_ci([t for t in times if t is not None]), "classical": classical["capture_rate"],
                           "classical_time_s": classical["mean_capture_time_s"],
                           "every_seed_reaches_classical": all(rate >= classical["capture_rate"] for rate in rates)}
        budgets.append({"steps": budget, "modes": modes,
                        "learning_time_s": mean_ci([points[seed]["learning_time_s"] for seed in seeds])})
    return {"seeds": seeds, "budgets": budgets}


def markdown(summary: dict, command: str, wall_s: float, reused: list[int]) -> str:
    from pe_mujoco.study.reports.format import percent, plus_minus
    modes = list(summary["budgets"][0]["modes"])
    lines = ["# PPO over seeds and budgets", "",
             f"{len(summary['seeds'])} seeds ({', '.join(map(str, summary['seeds']))}); each cell: the held-out "
             "capture rate against the classical evader, the mean over seeds ± its 95% t-interval, then each "
             "seed's rate, then the mean capture time (the mean over seeds of each seed's mean ± its interval); * "
             "where every seed reaches the classical pursuer's rate on the same starts.", "",
             "| steps | training time a seed | " + " | ".join(modes) + " |", "|---:|---:|" + "---|" * len(modes)]
    for budget in summary["budgets"]:
        cells = []
        for mode in modes:
            entry = budget["modes"][mode]
            cells.append(f"{plus_minus(entry['rate'], percent)} ({', '.join(percent(r) for r in entry['per_seed'])})"
                         + (" *" if entry["every_seed_reaches_classical"] else "")
                         + (f"; {plus_minus(entry['time_s'], lambda v: f'{v:.2f}')} s" if entry["time_s"]["mean"] else ""))
        lines.append(f"| {budget['steps']:,} | {budget['learning_time_s']['mean']:.0f} s | " + " | ".join(cells) + " |")
    first = summary["budgets"][0]["modes"]
    lines += ["", "The classical pursuer on the same starts: "
              + ", ".join(f"{percent(first[mode]['classical'])}"
                          + (f" in {first[mode]['classical_time_s']:.2f} s" if first[mode]["classical_time_s"] else "")
                          + f" in {mode}" for mode in modes) + ".", "",
              f"Command: `{command}` ({wall_s / 60:.0f} min"
              + (f"; seeds {', '.join(map(str, reused))} reused from an earlier call" if reused else "") + ")."]
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     epilog="arguments after -- go to experiments/sb3_ppo.py")
    parser.add_argument("--out", required=True, help="the folder of the seeds' policies and results")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--timesteps", type=int, default=480_000)
    parser.add_argument("--eval-at", default="120000,240000")
    parser.add_argument("--eval-mode", nargs="+", default=["kinematic", "physics"], choices=["kinematic", "physics"])
    argv = list(sys.argv[1:] if argv is None else argv)
    passed = argv[argv.index("--") + 1:] if "--" in argv else []
    args = parser.parse_args(argv[:argv.index("--")] if "--" in argv else argv)
    if args.seeds < 1:
        raise SystemExit("--seeds must be >= 1")
    import sb3_ppo

    from pe_mujoco.core.files import read_json, write_json, write_text
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    runs, reused = {}, []
    for seed in range(args.seeds):
        results = out / f"seed_{seed}.json"
        if results.is_file():
            reused.append(seed)
        else:
            code = sb3_ppo.main(["--seed", str(seed), "--timesteps", str(args.timesteps), "--eval-at", args.eval_at,
                                 "--eval-mode", *args.eval_mode, "--compare", "classical",
                                 "--out", str(out / f"ppo_pursuer_seed{seed}.json"), "--results", str(results), *passed])
            if code:
                return code
        runs[seed] = read_json(results)
    summary = summarise(runs)
    command = "python experiments/sb3_ppo_seeds.py " + " ".join(argv)
    write_json(out / "summary.json", {**summary, "command": command})
    write_text(out / "summary.md", markdown(summary, command, time.perf_counter() - started, reused))
    print((out / "summary.md").read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
