"""summary.md of a `reproduce --seeds K` study (:mod:`pe_mujoco.study.studies.seeds`), and the
across-seeds sentences that lead each seed's report.md and the CLI's closing line: drawn from the
study's summary.json alone."""
from __future__ import annotations

import math

from ..pipeline import techniques as tech
from .format import capture_time, number, percent, plus_minus, rate_over_seeds


def seed_name(seed: int) -> str:
    """The folder (and job) of seed N in a `--seeds K` study; the reports link to it."""
    return f"seed_{seed}"


def caveat(game_config) -> str:
    """The geometry of the paper's start: why (6, 7) alone says little."""
    x, y = game_config.eval_evader_start
    px, py, _ = game_config.pursuer_start
    d0 = math.hypot(x - px, y - py)
    vp, ve = game_config.speeds
    return (f"From ({x:g}, {y:g}) any pursuer that steers toward the line of sight catches an evader that flees "
            f"straight away in about D₀/(V_p − V_e) = {d0:.2f}/({vp:g} − {ve:g}) ≈ {d0 / (vp - ve):.1f} s, so the one "
            "capture time from that start says little about a learned controller; the held-out starts do.")


def fixed_evaders(summary: dict) -> list[str]:
    """The evaders of the held-out games that are no technique's (the sharp-turn evader), in order."""
    found = [tech.parse_matchup_key(key)[1] for key in summary["aggregate"]["heldout"]]
    return [e for e in dict.fromkeys(found) if e not in tech.LABELS]


def headline(summary: dict) -> list[str]:
    """The across-seeds sentences that lead summary.md, report.md and the README."""
    k = len(summary["seeds"])
    agg, n = summary["aggregate"]["heldout"], summary["heldout_starts"]
    span = lambda e: percent(e["min"]) if e["min"] == e["max"] else f"{percent(e['min'])}–{percent(e['max'])}"   # noqa: E731
    secs = lambda e: plus_minus(e, lambda v: f"{v:.1f}") + " s"                                          # noqa: E731
    classical = agg["classical_vs_classical"]
    lines = failure_lead(summary)

    def played(entry) -> str:
        """ "the 200 held-out starts", or, when games failed, how many were played to an outcome."""
        failed = entry.get("failed", 0)
        if not failed:
            return f"the {n} held-out starts"
        return (f"the held-out starts played to an outcome ({failed} of the {n * k} games over the seeds failed and are "
                "not counted)")
    for learned, label in (("qlbgfc", "QLBGFC"), ("reward_ga", "reward-based GA")):
        p = agg[tech.matchup_key(learned, "classical")]
        e = agg[tech.matchup_key("classical", learned)]
        lines.append(
            f"- The learned **{label}** pursuer captures the classical evader from {span(p['capture_rate'])} of "
            f"{played(p)} in each of the {k} seeds (mean {percent(p['capture_rate']['mean'])}), in "
            f"{secs(p['capture_time_mean_s'])} on average (the classical pursuer: {percent(classical['capture_rate']['mean'])} "
            f"in {secs(classical['capture_time_mean_s'])}). The learned {label} evader is caught by the classical pursuer "
            f"from {span(e['capture_rate'])} of " + ("them" if not e.get("failed") else played(e))
            + f" across seeds (mean {percent(e['capture_rate']['mean'])}, in "
            f"{secs(e['capture_time_mean_s'])}).")
    for evader in fixed_evaders(summary):
        rates = "; ".join(f"{tech.LABELS[p]} {span(agg[tech.matchup_key(p, evader)]['capture_rate'])}"
                          for p in ("classical", "qlbgfc", "reward_ga", "qlambda")
                          if tech.matchup_key(p, evader) in agg)
        lines.append(f"- Against the {evader} evader, which no technique trains against, the pursuers capture from "
                     f"(range over the seeds of each one's held-out rate): {rates}.")
    return lines


def failure_lead(summary: dict) -> list[str]:
    """When games failed: how many (of the held-out games and the games from (6, 7)), first; they are in no figure."""
    agg, k, n = summary["aggregate"], len(summary["seeds"]), summary["heldout_starts"]
    failed = sum(entry.get("failed", 0) for entry in agg["heldout"].values())
    games = n * k * len(agg["heldout"])
    start = sum(entry.get("failed", 0) for entry in agg["capture_time_s"].values())
    if not failed and not start:
        return []
    most = "**Most games failed**: " if 2 * failed > games else ""
    return [f"- {most}{failed} of the {games} held-out games and {start} of the {k * len(agg['capture_time_s'])} games "
            "from (6, 7) failed (diverged physics). They are not results: every rate, time and path gap here is over "
            "the games that did not fail."]


def summary_markdown(summary: dict, game_config) -> str:
    seeds, agg = summary["seeds"], summary["aggregate"]
    k, n = len(seeds), summary["heldout_starts"]
    names = list(summary["per_seed"][0]["capture_time_s"])
    evaders = names + fixed_evaders(summary)
    low, high = game_config.train_start_distance          # the held-out starts are drawn as training's are
    lines = [f"# Across {k} seeds: {summary['mode']} mode, scale `{summary['scale']}`", "",
             f"Seeds {seeds[0]}–{seeds[-1]}; held-out set: {n} random starts (bearing U[−π, π), distance U[{low:g}, {high:g}] m, "
             f"`default_rng({summary['heldout_seed']})`, the same for every seed and technique); horizon "
             f"{summary['horizon_s']:.0f} s. Means are over seeds with a 95% Student-t interval (±).", ""]
    if getattr(game_config, "is_team", False):
        lines += [f"**A team game: {game_config.pursuers} pursuer(s) against {game_config.evaders} evader(s)** "
                  f"(game.end = {game_config.end}, game.assignment = {game_config.assignment}). Each team shares its "
                  "role's controller, every robot steering toward its assigned opponent; \"pursuer\" and \"evader\" below "
                  "are the teams, a held-out start places every robot (the pursuers in formation, each evader drawn "
                  "around its centre) and a capture is the team's (every evader caught under end = all).", ""]
    lines += headline(summary)
    lines += ["", f"- {caveat(game_config)}", "",
              "## Held-out capture rate, pursuer (rows) against evader (columns): mean over seeds (range over seeds)", "",
              "| pursuer \\ evader | " + " | ".join(tech.LABELS.get(e, e) for e in evaders) + " |",
              "|---|" + "---|" * len(evaders)]
    for p in names:
        lines.append(f"| {tech.LABELS[p]} | " + " | ".join(
            rate_over_seeds(agg["heldout"][tech.matchup_key(p, e)]["capture_rate"]) for e in evaders) + " |")
    lines += ["", "## Held-out mean capture time (s, over the captures), mean over seeds", "",
              "| pursuer \\ evader | " + " | ".join(tech.LABELS[e] for e in names) + " |", "|---|" + "---|" * len(names)]
    for p in names:
        lines.append(f"| {tech.LABELS[p]} | " + " | ".join(
            plus_minus(agg["heldout"][tech.matchup_key(p, e)]["capture_time_mean_s"], lambda v: f"{v:.1f}") for e in names) + " |")
    failed = sum(entry["failed"] for entry in agg["heldout"].values())
    if failed:
        lines += ["", f"{failed} held-out games failed (diverged physics); they count as neither capture nor escape."]
    lines += ["", "## Per seed", "",
              "| seed | " + " | ".join(f"(6, 7): {tech.LABELS[m]}" for m in names)
              + " | QLBGFC P vs classical E | classical P vs QLBGFC E | reward GA P vs classical E | classical P vs reward GA E"
              " | QLBGFC path gap, held-out (m) |",
              "|---|" + "---|" * (len(names) + 5)]
    for entry in summary["per_seed"]:
        h = entry["heldout"]
        outcomes = entry.get("outcome", {})
        lines.append(f"| {entry['seed']} | " + " | ".join(capture_time(entry["capture_time_s"][m], outcomes.get(m)) for m in names) + " | "
                     + " | ".join(percent(h[key]["capture_rate"]) for key in ("qlbgfc_vs_classical", "classical_vs_qlbgfc",
                                                                            "reward_ga_vs_classical", "classical_vs_reward_ga"))
                     + f" | {number(entry['path_gap_to_classical_m']['heldout'].get('qlbgfc'), none='– (failed)')} |")
    cap = agg["capture_time_s"]
    lines.append("| mean (± 95%; rates: range) | " + " | ".join(
        plus_minus(cap[m], lambda v: f"{v:.2f} s") + (f" ({cap[m]['escapes']} escapes)" if cap[m]["escapes"] else "")
        + (f" ({cap[m]['failed']} failed)" if cap[m].get("failed") else "") for m in names)
        + " | " + " | ".join(rate_over_seeds(agg["heldout"][key]["capture_rate"]) for key in (
            "qlbgfc_vs_classical", "classical_vs_qlbgfc", "reward_ga_vs_classical", "classical_vs_reward_ga"))
        + f" | {plus_minus(agg['path_gap_to_classical_m']['heldout'].get('qlbgfc', {'mean': None}), lambda v: f'{v:.2f}')} |")
    lines += ["", "Capture times from (6, 7): the mean is over the seeds with a capture; escapes and failed games (not "
              "results) are counted beside it.", "",
              "## Path gap to the classical strategy (m), mean over seeds", "", "| technique | from (6, 7) | held-out starts |",
              "|---|---|---|"]
    for name in agg["path_gap_to_classical_m"]["eval_start"]:
        lines.append(f"| {tech.LABELS[name]} | {plus_minus(agg['path_gap_to_classical_m']['eval_start'][name], lambda v: f'{v:.2f}')} | "
                     f"{plus_minus(agg['path_gap_to_classical_m']['heldout'][name], lambda v: f'{v:.2f}')} |")
    lines += selection_markdown(summary)
    lines += ["", "Each seed's own report: `seed_N/report.md`; every held-out game: `seed_N/heldout.json`."]
    return "\n".join(lines) + "\n"


def selection_markdown(summary: dict) -> list[str]:
    """validation against last, on the same training runs (paired by seed)."""
    sel = summary["aggregate"]["selection"]
    used = summary["per_seed"][0]["selection"]["select"]
    lines = ["", "## Which GA controller is reported: `select = validation` against `last`", "",
             f"This study ran with stage1.select = `{used['stage1']}`, stage2.select = `{used['stage2']}`, "
             f"reward_ga.select = `{used['reward_ga']}`. The other option's controllers come from the same final "
             "populations (selection does not change training), so the two columns are paired seed by seed.", "",
             "| held-out figure | validation | last | seeds where validation is better / worse |", "|---|---|---|---|"]
    better_time = {"qlbgfc_vs_classical": -1, "reward_ga_vs_classical": -1, "classical_vs_qlbgfc": +1,
                   "classical_vs_reward_ga": +1, "qlbgfc_vs_qlbgfc": 0, "reward_ga_vs_reward_ga": 0}
    better_if = {"qlbgfc_vs_classical": +1, "reward_ga_vs_classical": +1, "classical_vs_qlbgfc": -1,
                 "classical_vs_reward_ga": -1, "qlbgfc_vs_qlbgfc": 0, "reward_ga_vs_reward_ga": 0}

    def judged(key: str, figure: str, sign: int) -> str:
        """Seeds where validation is better / worse than last on `figure` (sign: +1 higher is better)."""
        if not sign:
            return "– (self-play)"
        wins = losses = 0
        for entry in summary["per_seed"]:
            v = entry["selection"]["heldout"]["validation"][key][figure]
            last = entry["selection"]["heldout"]["last"][key][figure]
            if v is not None and last is not None:
                wins += (v - last) * sign > 1e-9
                losses += (v - last) * sign < -1e-9
        return f"{wins} / {losses}"

    for key in sel["validation"]:                  # the study's SELECTION_KEYS, in its order
        pursuer, evader = tech.parse_matchup_key(key)
        lines.append(f"| capture rate, {tech.LABELS[pursuer]} pursuer vs {tech.LABELS[evader]} evader | "
                     f"{rate_over_seeds(sel['validation'][key]['capture_rate'])} | {rate_over_seeds(sel['last'][key]['capture_rate'])} | "
                     f"{judged(key, 'capture_rate', better_if[key])} |")
        fmt = lambda v: f"{v:.1f} s"   # noqa: E731
        lines.append(f"| mean capture time, {tech.LABELS[pursuer]} pursuer vs {tech.LABELS[evader]} evader | "
                     f"{plus_minus(sel['validation'][key]['capture_time_mean_s'], fmt)} | "
                     f"{plus_minus(sel['last'][key]['capture_time_mean_s'], fmt)} | "
                     f"{judged(key, 'capture_time_mean_s', better_time[key])} |")
    lines += ["", "A learned pursuer is better with a higher rate and a shorter time against the classical evader; a "
              "learned evader with a lower rate and a longer time against the classical pursuer."]
    return lines


__all__ = ["caveat", "failure_lead", "headline", "seed_name", "selection_markdown", "summary_markdown"]
