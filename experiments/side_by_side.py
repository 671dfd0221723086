"""The 1v1 compiled paths of this checkout against another checkout's, side by side on one machine.

    git worktree add ../before <commit>
    python experiments/side_by_side.py ../before [--rounds 3]

Each round runs the same measurement in a fresh process of each tree (PYTHONPATH), alternating,
so both see the same machine: the compiled Q(lambda) episode (plays/s), the compiled closed-loop
GA rollout of 100 fuzzy controllers (game-plays/s) and the physics batch's closed loop (game-plays/s,
population 100). Prints each tree's median and best round, and this checkout's rate over the other's.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SNIPPET = r"""
import json, time, dataclasses
import numpy as np
from pe_mujoco.core.config import preset
from pe_mujoco.learn import qlambda
from pe_mujoco.study.bench.speed import physics_rates, rollout_rates
config = preset("paper")
sample = dataclasses.replace(config.qlambda, episodes=20)
qlambda.train(config.game, dataclasses.replace(sample, episodes=2), np.random.default_rng(2))   # compile
start = time.perf_counter()
run = qlambda.train(config.game, sample, np.random.default_rng(2))
q = run.episode_plays.sum() / (time.perf_counter() - start)
rollout_rates(config, 100, 20, repeats=1)                                                    # compile
ga = rollout_rates(config, 100, 600)["fused"]
physics = physics_rates(config)["batched_game_plays_per_s"]
print(json.dumps({"qlambda_plays_per_s": q, "ga_game_plays_per_s": ga, "physics_game_plays_per_s": physics}))
"""


def measure(tree: Path) -> dict:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    result = subprocess.run([sys.executable, "-c", SNIPPET], capture_output=True, text=True, env=env, cwd="/",
                            timeout=1800)
    if result.returncode != 0:
        raise SystemExit(f"{tree}: {result.stderr.strip().splitlines()[-1]}")
    return json.loads(result.stdout.strip().splitlines()[-1])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("other", type=Path, help="the other checkout (a git worktree of the commit to compare with)")
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    trees = {"this": ROOT, "other": args.other.resolve()}
    runs = {name: [] for name in trees}
    for _ in range(args.rounds):
        for name, tree in trees.items():
            runs[name].append(measure(tree))
    print(f"1v1 compiled paths, {args.rounds} alternating rounds (this: {ROOT}, other: {trees['other']}); "
          "the median and the best round of each (the rates are bimodal on a busy 2-core machine)")
    for name in trees:
        print(f"  {name}: " + "; ".join(", ".join(f"{v:,.0f}" for v in run.values()) for run in runs[name]))
    for key in runs["this"][0]:
        this = statistics.median(r[key] for r in runs["this"])
        other = statistics.median(r[key] for r in runs["other"])
        best_this, best_other = max(r[key] for r in runs["this"]), max(r[key] for r in runs["other"])
        print(f"  {key}: median this {this:,.0f}, other {other:,.0f}, this / other {this / other:.3f}; "
              f"best this {best_this:,.0f}, other {best_other:,.0f}, this / other {best_this / best_other:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
