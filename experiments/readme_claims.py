"""Check the README's reading of a `reproduce --seeds K` study against its summary.json.

    pe-mujoco reproduce --out runs/seeds10 --seeds 10 --no-video
    python experiments/readme_claims.py runs/seeds10            # README.md of this checkout

Every figure that the README's "Results across seeds" quotes is computed here from summary.json,
with the reports' own formatters (one rounding rule: `pe_mujoco.study.reports.format`), and
printed beside the claim that quotes it. A claim passes when the README holds its text exactly
(wherever its lines wrap);
the per-seed table passes when each of its rows is the row summary.md writes for that seed.
Exit status 1 when any claim fails, each failure printed with what the data says.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from pe_mujoco.core import files as storage
from pe_mujoco.study.reports.format import percent, plus_minus

ROOT = Path(__file__).resolve().parents[1]


def span(entry: dict) -> str:
    """A rate over seeds as the README writes it: "100%" when every seed agrees, else "min–max"."""
    return percent(entry["min"]) if entry["min"] == entry["max"] else f"{percent(entry['min'])}–{percent(entry['max'])}"


def seconds(entry: dict) -> str:
    return plus_minus(entry, lambda v: f"{v:.1f}") + " s"


def seeds_where(summary: dict, test) -> list[int]:
    return [entry["seed"] for entry in summary["per_seed"] if test(entry)]


def listed(seeds: list[int]) -> str:
    """"seed 4", "seeds 2, 4, 6, 7" or "no seed"."""
    if not seeds:
        return "no seed"
    return ("seed " if len(seeds) == 1 else "seeds ") + ", ".join(str(s) for s in seeds)


def claims(summary: dict) -> list[tuple[str, str]]:
    """(what the sentence says, the text it must hold) for every quoted figure."""
    agg, k = summary["aggregate"]["heldout"], len(summary["seeds"])
    rate = lambda key: agg[key]["capture_rate"]                                          # noqa: E731
    time = lambda key: agg[key]["capture_time_mean_s"]                                   # noqa: E731
    out = [
        ("seeds in the study", f"Across {k} seeds"),
        ("QLBGFC pursuer vs classical evader, held-out rate over seeds",
         f"captures the classical evader from {span(rate('qlbgfc_vs_classical'))} of {summary['heldout_starts']} held-out"),
        ("... its mean capture time", f"in {seconds(time('qlbgfc_vs_classical'))} on average"),
        ("classical pair's mean capture time", f"(the classical pursuer: {time('classical_vs_classical')['mean']:.1f} s)"),
        ("classical pursuer vs QLBGFC evader, range and mean",
         f"from {span(rate('classical_vs_qlbgfc'))} of the starts depending on the seed "
         f"(mean {percent(rate('classical_vs_qlbgfc')['mean'])})"),
        ("reward-based GA pursuer vs classical evader",
         f"reward-based GA's pursuer from {span(rate('reward_ga_vs_classical'))} of the starts, in "
         f"{seconds(time('reward_ga_vs_classical'))}"),
        ("Q(lambda) pursuer vs classical evader",
         f"Q(λ) alone from {percent(rate('qlambda_vs_classical')['mean'])} ({span(rate('qlambda_vs_classical'))})"),
        ("classical pursuer vs reward-based GA evader",
         f"the reward-based GA's evader from {span(rate('classical_vs_reward_ga'))} "
         f"(mean {percent(rate('classical_vs_reward_ga')['mean'])})"),
    ]
    for pursuer, label in (("classical", "classical"), ("qlbgfc", "QLBGFC"), ("reward_ga", "reward-based GA"),
                           ("qlambda", "Q(λ)")):
        key = f"{pursuer}_vs_sharp-turn"
        if key in agg:
            out.append((f"{label} pursuer vs the sharp-turn evader", f"{label} {span(rate(key))}"))
    classical = summary["per_seed"][0]["capture_time_s"]["classical"]
    faster = seeds_where(summary, lambda e: e["capture_time_s"]["qlbgfc"] is not None
                         and e["capture_time_s"]["qlbgfc"] < classical)
    out.append(("seeds whose QLBGFC pair from (6, 7) ends before the classical pair's",
                f"below the classical {classical:.2f} s from (6, 7) ({listed(faster)})"))
    never = seeds_where(summary, lambda e: e["heldout"]["classical_vs_qlbgfc"]["capture_rate"] == 0.0)
    out.append(("seeds whose QLBGFC evader the classical pursuer never catches",
                f"never catches it from any held-out start ({listed(never)})"))
    sel = summary["aggregate"]["selection"]
    zero = seeds_where(summary, lambda e: e["selection"]["heldout"]["last"]["reward_ga_vs_classical"]["capture_rate"] == 0)
    out.append(("reward-based GA pursuer under select = last",
                f"against {percent(sel['last']['reward_ga_vs_classical']['capture_rate']['mean'])} for `last` "
                f"({len(zero)} at 0%: {listed(zero)})"))
    gaps = summary["aggregate"]["path_gap_to_classical_m"]
    start = {name: entry["mean"] for name, entry in gaps["eval_start"].items()}
    nearest_at_start = seeds_where(summary, lambda e: min(
        (v, n) for n, v in e["path_gap_to_classical_m"]["eval_start"].items() if v is not None)[1] == "qlbgfc")
    out.append(("path gaps from (6, 7), mean over seeds, and the seeds where QLBGFC's is the smallest",
                f"{start['qlbgfc']:.2f} m against {start['reward_ga']:.2f} m (reward-based GA) and {start['qlambda']:.2f} m "
                f"(Q(λ)), but it is the nearest in only {len(nearest_at_start)} of {k} seeds ({listed(nearest_at_start)})"))
    held = {name: entry["mean"] for name, entry in gaps["heldout"].items()}
    out.append(("path gaps over the held-out starts, mean over seeds",
                f"over the held-out starts {held['qlbgfc']:.2f}, {held['reward_ga']:.2f} and {held['qlambda']:.2f} m"))
    return out


def per_seed_rows(summary_md: str) -> list[str]:
    """summary.md's per-seed table rows (those starting "| <seed> |")."""
    part = summary_md.split("## Per seed", 1)[1].split("\n## ", 1)[0]
    return [line for line in part.splitlines() if line.startswith("| ") and line[2:3].isdigit()]


def check(study: Path, readme: Path) -> int:
    summary = storage.read_json(study / "summary.json")
    text = " ".join(readme.read_text().split())         # a sentence may wrap anywhere
    failures = 0
    for what, expected in claims(summary):
        ok = expected in text
        failures += not ok
        print(f"{'ok  ' if ok else 'FAIL'} {what}: {expected}")
    for row in per_seed_rows((study / "summary.md").read_text()):
        ok = " ".join(row.split()) in text
        failures += not ok
        print(f"{'ok  ' if ok else 'FAIL'} per-seed row: {row}")
    print(f"{failures} claim(s) fail" if failures else "every claim holds")
    return 1 if failures else 0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("study", type=Path, help="a folder written by `pe-mujoco reproduce --seeds K`")
    parser.add_argument("--readme", type=Path, default=ROOT / "README.md")
    args = parser.parse_args()
    sys.exit(check(args.study, args.readme))


if __name__ == "__main__":
    main()
