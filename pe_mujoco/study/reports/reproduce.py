"""report.md and tables.md: the paper's reported figures beside this run's, said plainly."""
from __future__ import annotations

import functools
import json
import math
from importlib import resources

import numpy as np

from ...control.fuzzy import decision_table
from ...core.config import EVADER, PURSUER, RunConfig
from ..pipeline import techniques as tech
from .format import capture_time, mean_and_range, percent
from .seeds import caveat, headline, seed_name

# What the paper reports (section VII, Table I, Fig. 8-10).
PAPER = {
    "q_norm_final": {"pursuer": 24.0, "evader": 15.0},
    "q_range": {"pursuer": [-0.6, 0.45], "evader": [-0.28, 0.37]},
    "learning_time_min": {"phase1": 2.88, "stage1": 0.16, "stage2": 12.91, "reward_ga": 29.55},
    "qlbgfc_total_min": 15.95,
}


def _seconds(value, outcome: str | None = None) -> str:
    return capture_time(value, outcome, failed="FAILED (diverged physics: not a result)", escape="escape (no capture)")


def _table_rows(table: dict) -> list[str]:
    labels = table["labels"]
    rows = ["| δ \\ δ̇ | " + " | ".join(f"{label} ({c:+.2f})" for label, c in zip(labels, table["delta_rate_centers"])) + " |",
            "|---|---|---|---|"]
    for label, center, row in zip(labels, table["delta_centers"], table["K"]):
        rows.append(f"| {label} ({center:+.2f}) | " + " | ".join(f"{k:+.3f}" for k in row) + " |")
    return rows


def tables_markdown(results: dict, config: RunConfig, controllers) -> str:
    times = results["learning_time_s"]
    lines = ["# Tables I-III", "", f"Mode `{results['mode']}`, scale `{results['scale']}`, seed {results['seed']}.", "",
             "## Table I: GA parameters and learning time", "",
             "| | Phase 2 stage 1 | Phase 2 stage 2 | Reward-based GA |", "|---|---|---|---|"]
    s1, s2, rg = config.stage1, config.stage2, config.reward_ga
    lines += [f"| Number of iterations | {s1.iterations} | {s2.iterations} | {rg.iterations} |",
              f"| Population size | {s1.population} | {s2.population} | {rg.population} |",
              f"| Number of plays | - | {s2.plays} | {rg.plays} |",
              f"| Crossover probability | {s1.crossover_prob} | {s2.crossover_prob} | {rg.crossover_prob} |",
              f"| Mutation probability | {s1.mutation_prob} | {s2.mutation_prob} | {rg.mutation_prob} |",
              f"| Parents kept (share) | {s1.parent_fraction} | {s2.parent_fraction} | {rg.parent_fraction} |",
              f"| Mutation std (share of gene range) | {s1.mutation_scale} | {s2.mutation_scale} | {rg.mutation_scale} |",
              "| Fitness function | MSE (eq. 20) | capture time | reward (eq. 8) |",
              "| Objective | minimize | minimize (pursuer), maximize (evader) | maximize |",
              "| Learning time, paper (min) | " + " | ".join(str(PAPER["learning_time_min"][stage])
                                                           for stage in ("stage1", "stage2", "reward_ga")) + " |",
              f"| Learning time, this run (s) | {times['stage1']:.2f} | {times['stage2']:.2f} | {times['reward_ga']:.2f} |",
              "", f"Phase 1 (Q(λ)): paper {PAPER['learning_time_min']['phase1']} min, this run {times['phase1']:.2f} s.", ""]
    for number, role, r in (("II", "pursuer", PURSUER), ("III", "evader", EVADER)):
        lines += [f"## Table {number}: fuzzy decision table after tuning ({role})", "",
                  "Consequent K (rad) of each rule; MFs labelled by their centres.", ""]
        lines += _table_rows(decision_table(np.asarray(controllers[r]))) + [""]
    return "\n".join(lines)


def across_seeds_lead(results: dict, config: RunConfig, summary: dict | None) -> list[str]:
    """The opening of report.md: the figures over seeds (when this run is one seed of a
    `--seeds K` study), else a note that one seed is one sample; and the geometry caveat."""
    if summary is None:
        return ["## One seed", "",
                f"This report is one training run (seed {results['seed']}). The learned controllers, the evader's "
                "above all, differ from seed to seed: `pe-mujoco reproduce --out DIR --seeds K` trains seeds 0 … K−1 "
                "and measures every technique on 200 held-out random starts (`DIR/summary.md`).", "",
                f"- {caveat(config.game)}", ""]
    k = len(summary["seeds"])
    mine = next((e for e in summary["per_seed"] if e["seed"] == results["seed"]), None)
    lines = [f"## Across {k} seeds (this run is seed {results['seed']}, one of them)", ""] + headline(summary)
    if mine is not None:
        h = mine["heldout"]
        lines.append(f"- This seed: the QLBGFC pursuer captures the classical evader from "
                     f"{percent(h['qlbgfc_vs_classical']['capture_rate'])} of the held-out starts; the classical "
                     f"pursuer catches the QLBGFC evader from {percent(h['classical_vs_qlbgfc']['capture_rate'])}.")
    lines += [f"- {caveat(config.game)}", "",
              f"Figures over seeds: `../summary.md`; the held-out games of this seed: `heldout.json` "
              f"(`../{seed_name(results['seed'])}`).", ""]
    return lines


def q_shape_lines(results: dict, config: RunConfig) -> list[str]:
    """The Q-table mismatch as one of shape, not scale: N_eff, the steady-pursuit fixed point and
    where the training range comes from, computed from this run."""
    game, q = config.game, config.qlambda
    gamma = q.discount
    vp, ve = game.speeds
    steady = (vp - ve) / (vp + ve)                   # eq. (8) per play when the pursuer closes at V_p - V_e
    fixed = steady / (1.0 - gamma)
    states = int(round(2 * q.state_limit / q.state_step)) + 1
    entries = {role: states ** 2 * (int(round(2 * limit / q.action_step)) + 1)
               for role, limit in zip(("pursuer", "evader"), game.steer_limits)}
    lines = ["", "## The Q tables: shape, not scale", "",
             "A reward scale multiplies every Q value, ‖Q‖₁ and the fixed point alike; it cannot change a ratio. "
             "Two ratios compare the tables' shape: N_eff = ‖Q‖₁ / max|Q| (how many entries of full size the mass "
             "would fill), and max Q over the steady-pursuit fixed point.", "",
             "| quantity | paper | this run |", "|---|---|---|"]
    paper_neff = {}
    for role in ("pursuer", "evader"):
        low, high = PAPER["q_range"][role]
        paper_neff[role] = PAPER["q_norm_final"][role] / max(abs(low), abs(high))
        qlow, qhigh = results["q_range"][role]
        flow, fhigh = results["q_range_final"][role]
        norm = results["q_norm_final"][role]
        lines.append(f"| N_eff, {role} (‖Q‖₁ at the end / max\\|Q\\| over training; {entries[role]} entries) | "
                     f"{paper_neff[role]:.0f} | {norm / max(abs(qlow), abs(qhigh), 1e-300):.0f} |")
        lines.append(f"| N_eff, {role}, final table alone (‖Q‖₁ / its own max\\|Q\\|) | – | "
                     f"{norm / max(abs(flow), abs(fhigh), 1e-300):.0f} |")
    lines.append(f"| steady-pursuit fixed point (V_p − V_e)/(V_p + V_e) / (1 − γ) | {fixed:.2f} (same γ, same reward) | {fixed:.2f} |")
    for role in ("pursuer", "evader"):
        low, high = PAPER["q_range"][role]
        flow, fhigh = results["q_range_final"][role]
        lines.append(f"| max Q / fixed point, {role} (final table) | {high / fixed:.2f} (max over training) | {fhigh / fixed:.2f} |")
    for role in ("pursuer", "evader"):
        flow, fhigh = results["q_range_final"][role]
        lines.append(f"| Q range of the final table, {role} | – | [{flow:.2f}, {fhigh:.2f}] |")
        qlow, qhigh = results["q_range"][role]
        episodes = results.get("q_range_episode", {}).get(role)
        where = f" (min in episode {episodes[0]}, max in episode {episodes[1]})" if episodes else ""
        lines.append(f"| Q range over training, {role}{where} | {list(PAPER['q_range'][role])} | [{qlow:.2f}, {qhigh:.2f}] |")
        after = results.get("q_range_after_episode1", {}).get(role)
        if after is not None:
            lines.append(f"| Q range over training after episode 1, {role} | – | [{after[0]:.2f}, {after[1]:.2f}] |")
    rescaled = {role: results["q_norm_final"][role] / max(abs(v) for v in results["q_range"][role])
                * max(abs(v) for v in PAPER["q_range"][role]) for role in ("pursuer", "evader")}
    lines += ["", f"- Steady pursuit closes the distance by (V_p − V_e)T per play, an eq. (8) reward of "
              f"{steady:.3f}; its discounted return is {steady:.3f}/(1 − {gamma:g}) ≈ {fixed:.2f}. A pursuer that has "
              f"learned to close in has Q near that value in the states it holds; the paper's maximum "
              f"{PAPER['q_range']['pursuer'][1]} is {PAPER['q_range']['pursuer'][1] / fixed:.2f} of it, so the paper's "
              "tables cannot be this algorithm's tables rescaled: a reward scaled by c scales the fixed point by c too, "
              "and no c reproduces Fig. 9 and Fig. 10 together.",
              "- Rescaled so that its largest |Q| over training equals the paper's, this run's final ‖Q‖₁ would be "
              + " and ".join(f"{rescaled[role]:.0f} ({role})" for role in ("pursuer", "evader"))
              + f", not {PAPER['q_norm_final']['pursuer']:g} and {PAPER['q_norm_final']['evader']:g}.",
              f"- N_eff: the paper's ≈ {paper_neff['pursuer']:.0f} (pursuer) and ≈ {paper_neff['evader']:.0f} (evader) "
              "mean its ‖Q‖₁ sits in a few dozen entries; this run spreads it over many more, as the trace update over "
              "visited states gives. This is a difference of shape (which entries hold value), not of scale."]
    for role in ("pursuer", "evader"):
        episodes = results.get("q_range_episode", {}).get(role)
        after = results.get("q_range_after_episode1", {}).get(role)
        if episodes and after is not None:
            qlow, qhigh = results["q_range"][role]
            where = ("is set in episode 1 (α = 1)" if episodes == [1, 1] else
                     f"has its minimum in episode {episodes[0]} and its maximum in episode {episodes[1]}")
            lines.append(f"- The {role}'s range over training, [{qlow:.2f}, {qhigh:.2f}], {where}; after episode 1 it is "
                         f"[{after[0]:.2f}, {after[1]:.2f}], and the final table spans "
                         f"[{results['q_range_final'][role][0]:.2f}, {results['q_range_final'][role][1]:.2f}].")
    lines += q_ablation_lines(config)
    return lines


# --- the two Q ablations (experiments/q_ablations.py) -------------------------------------------
Q_READINGS = (("episode", "paper"), ("play", "paper"), ("episode", "difference"), ("play", "difference"))
Q_ABLATIONS_COMMAND = "python experiments/q_ablations.py --out runs/q_ablations --seeds 5"


def reading_name(alpha_schedule: str, reward: str) -> str:
    return f"{alpha_schedule}/{reward}"


def paper_n_eff() -> dict:
    return {role: PAPER["q_norm_final"][role] / max(abs(v) for v in PAPER["q_range"][role]) for role in ("pursuer", "evader")}


def closest_reading(aggregate: dict) -> str:
    """The reading whose mean N_eff (both robots) is nearest the paper's, on a log scale."""
    paper = paper_n_eff()
    return min(aggregate, key=lambda name: sum(abs(math.log(aggregate[name]["q"][role]["n_eff"]["mean"] / paper[role]))
                                                for role in paper))


def q_ablation_markdown(summary: dict) -> list[str]:
    """The comparison table of experiments/q_ablations.py (its summary.json: mean over seeds,
    min–max in brackets) and which reading comes closest to Fig. 9/10."""
    agg, paper = summary["aggregate"], paper_n_eff()
    pct = lambda e: mean_and_range(e, "{:.0%}")                                                  # noqa: E731
    rng = lambda e: f"[{e['low']['mean']:.2f}, {e['high']['mean']:.2f}]"                                        # noqa: E731
    lines = [f"{len(summary['seeds'])} seeds ({summary['seeds'][0]}–{summary['seeds'][-1]}), scale `{summary['scale']}`, "
             f"mode `{summary['mode']}`; mean over seeds (min–max). N_eff = final ‖Q‖₁ / max|Q| over training; "
             f"“levels off” = first episode after which ‖Q‖₁ stays within 5% of its final value; held-out: "
             f"{summary['heldout_starts']} starts, horizon {summary['horizon_s']:.0f} s.", "",
             "| reading (α / reward) | N_eff P | N_eff E | N_eff of the final table P / E | final Q range P | final Q range E "
             "| Q range over training P | Q range over training E | ‖Q‖₁ final P / E | ‖Q‖₁ rising steps P / E "
             "| levels off (episode) P / E | peak / final P / E | QLBGFC P vs classical E: capture rate, mean time "
             "| classical P vs QLBGFC E: capture rate |",
             "|" + "---|" * 14,
             f"| paper (Fig. 9/10) | {paper['pursuer']:.0f} | {paper['evader']:.0f} | – | – | – "
             f"| {PAPER['q_range']['pursuer']} | {PAPER['q_range']['evader']} "
             f"| {PAPER['q_norm_final']['pursuer']:g} / {PAPER['q_norm_final']['evader']:g} | rises, levels off | – | ≈ 1 | – | – |"]
    for name, entry in agg.items():
        q = entry["q"]
        both = lambda key, fmt="{:.0f}", q=q: " / ".join(mean_and_range(q[r][key], fmt) for r in ("pursuer", "evader"))  # noqa: E731
        lines.append(f"| {name} | {mean_and_range(q['pursuer']['n_eff'])} | {mean_and_range(q['evader']['n_eff'])} | {both('n_eff_final')} "
                     f"| {rng(q['pursuer']['q_range_final'])} | {rng(q['evader']['q_range_final'])} "
                     f"| {rng(q['pursuer']['q_range'])} | {rng(q['evader']['q_range'])} | {both('q_norm_final', '{:.1f}')} "
                     f"| {both('rising_share', '{:.2f}')} | {both('levels_off_episode')} | {both('peak_over_final', '{:.2f}')} "
                     f"| {pct(entry['heldout']['qlbgfc_vs_classical'])}, "
                     f"{mean_and_range(entry['heldout_capture_time_mean_s']['qlbgfc_vs_classical'], '{:.1f} s')} "
                     f"| {pct(entry['heldout']['classical_vs_qlbgfc'])} |")
    return lines + [""] + q_ablation_findings(summary)


def q_ablation_findings(summary: dict) -> list[str]:
    """Sentences computed from an ablation summary: which reading is closest to Fig. 9/10 by N_eff,
    by range and by curve shape, and what each does to QLBGFC against the default reading."""
    agg, paper = summary["aggregate"], paper_n_eff()
    roles = ("pursuer", "evader")
    mean = lambda e: e["mean"]                                                                   # noqa: E731
    neff = closest_reading(agg)
    paper_max = {role: max(abs(v) for v in PAPER["q_range"][role]) for role in roles}

    def range_distance(name):
        q = agg[name]["q"]
        return sum(abs(math.log(max(abs(mean(q[r]["q_range"]["low"])), abs(mean(q[r]["q_range"]["high"])), 1e-300)
                                / paper_max[r])) for r in roles)
    by_range = min(agg, key=range_distance)
    by_shape = max(agg, key=lambda name: mean(agg[name]["q"]["pursuer"]["rising_share"]))
    default = reading_name(*Q_READINGS[0])
    lines = [f"- By N_eff (shape, scale-free): **{neff}** comes closest, "
             + ", ".join(f"{name} {mean(e['q']['pursuer']['n_eff']):.0f} / {mean(e['q']['evader']['n_eff']):.0f}"
                         for name, e in agg.items())
             + f" against the paper's {paper['pursuer']:.0f} / {paper['evader']:.0f} (pursuer / evader).",
             f"- By the size of the Q values over training (max|Q| against the paper's {paper_max['pursuer']:g} / "
             f"{paper_max['evader']:g}, log distance): **{by_range}**.",
             f"- By the shape of the ‖Q‖₁ curve (Fig. 9 rises and levels off): **{by_shape}** has the most rising "
             f"steps for the pursuer ({mean(agg[by_shape]['q']['pursuer']['rising_share']):.2f} of episode-to-episode "
             f"steps; the default {default}: {mean(agg[default]['q']['pursuer']['rising_share']):.2f}, where ‖Q‖₁ is "
             f"set by episode {mean(agg[default]['q']['pursuer']['levels_off_episode']):.0f} on average and then "
             "jitters)."]
    base = agg[default]["heldout"]
    for name, entry in agg.items():
        if name == default:
            continue
        h = entry["heldout"]
        lines.append(f"- {name} on QLBGFC: its pursuer catches the classical evader from "
                     f"{percent(mean(h['qlbgfc_vs_classical']))} of the held-out starts (default "
                     f"{percent(mean(base['qlbgfc_vs_classical']))}, worst seed {percent(h['qlbgfc_vs_classical']['min'])}); "
                     f"the classical pursuer catches its evader from {percent(mean(h['classical_vs_qlbgfc']))} "
                     f"(default {percent(mean(base['classical_vs_qlbgfc']))}; lower is a better evader).")
    return lines


def q_ablation_digest(summary: dict) -> dict:
    """What q_ablation_markdown reads of an ablation summary, each figure {mean, min, max} to 4
    significant digits: the form of q_ablations.json (experiments/q_ablations.py writes it as digest.json)."""
    def keep(value):
        if isinstance(value, dict):
            if "mean" in value:
                return {k: (None if value[k] is None else float(f"{value[k]:.4g}")) for k in ("mean", "min", "max")}
            return {k: keep(v) for k, v in value.items()}
        return value
    aggregate = {name: {key: keep(entry[key]) for key in ("q", "heldout", "heldout_capture_time_mean_s")}
                 for name, entry in summary["aggregate"].items()}
    return {**{k: summary[k] for k in ("seeds", "scale", "mode", "heldout_starts", "horizon_s", "command", "wall_time_s")},
            "aggregate": aggregate}


# The measured finding (a reproduce run trains one reading only): the digest.json of
# Q_ABLATIONS_COMMAND (paper scale, kinematic, seeds 0-4), shipped beside this module. Regenerate it
# with that command and copy OUT/digest.json over q_ablations.json.
Q_ABLATIONS_FILE = "q_ablations.json"


@functools.cache
def measured_q_ablations() -> dict:
    """The documented finding of the four readings: q_ablations.json, the package's data."""
    return json.loads(resources.files(__package__).joinpath(Q_ABLATIONS_FILE).read_text(encoding="utf-8"))


def q_ablation_lines(config: RunConfig, summary: dict | None = None) -> list[str]:
    """report.md's part on the two ablations: this run's reading, and the four readings compared
    (from `summary`, an experiments/q_ablations.py summary.json, else the documented finding)."""
    q, game = config.qlambda, config.game
    reading = reading_name(q.alpha_schedule, game.reward)
    default = reading == reading_name(*Q_READINGS[0])
    lines = ["", "### Two ablations of phase 1 (documented, not defaults)", "",
             "- `qlambda.alpha_schedule`: `episode` = α = 1/i in episode i (eq. 21, the paper), `play` = α = 1/t at "
             "the t-th play counted over all episodes.",
             "- `game.reward`: `paper` = eq. (8); `difference` = the difference of successive eq. (8) values, "
             "r′ₜ₊₁ = rₜ₊₁ − rₜ with r₀ = 0 at a start. Its discounted return is (1 − γ) times eq. (8)'s minus rₜ "
             "(a term set by the period before, not by the state), so steady pursuit is worth about 0, not "
             f"{(game.speeds[0] - game.speeds[1]) / sum(game.speeds) / (1 - q.discount):.2f}: the fixed point above "
             "is eq. (8)'s.",
             f"- This run's reading: **{reading}**" + (" (the paper's, the default)." if default else
                                                         " (an ablation: the N_eff and ranges above are this reading's).")]
    summary = summary if summary is not None else measured_q_ablations()
    lines += ["", *q_ablation_markdown(summary), "", f"Measured by `{Q_ABLATIONS_COMMAND}`."]
    lines += summary.get("findings", [])
    return lines


def team_lead(team: dict) -> list[str]:
    """The team game's sizes, rules and starts, for the head of report.md."""
    n, m = team["pursuers"], team["evaders"]
    starts = team["starts"]
    where = ", ".join(f"pursuer_{i} ({starts[i][0]:g}, {starts[i][1]:g})" for i in range(n))
    where += "; " + ", ".join(f"evader_{j} ({starts[n + j][0]:g}, {starts[n + j][1]:g})" for j in range(m))
    return [f"**A team game: {n} pursuer(s) against {m} evader(s)** (game.end = {team['end']}, game.assignment = "
            f"{team['assignment']}, qlambda.sharing = {team['sharing']}): each team shares its role's controller, every "
            "robot steering toward its assigned opponent; the team's capture time is the last capture under end = all, "
            "the first under end = first. Learning in team games is this project's choice where the paper is silent "
            "(see the README's Teams).", "", f"Evaluation start: {where}.", ""]


def team_captures(team: dict, failures: dict, sharp_key: str) -> list[str]:
    """Each evader's capture time and captor, per technique."""
    m = team["evaders"]
    lines = ["### Each evader", "", "| technique | " + " | ".join(f"evader_{j}" for j in range(m)) + " |",
             "|---|" + "---|" * m]
    for name, played in team["games"].items():
        label = tech.LABELS.get(name, "classical pursuer vs sharp-turn evader" if name == sharp_key else name)
        if name in failures:
            cells = ["failed"] * m
        else:
            cells = [f"{t:.2f} s (pursuer_{by})" if t is not None else "escape"
                     for t, by in zip(played["capture_time_s"], played["captured_by"])]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return lines + [""]


def report_markdown(results: dict, config: RunConfig, *, across_seeds: dict | None = None) -> str:
    """report.md; `across_seeds` (a `--seeds K` summary) puts the figures over seeds first."""
    times = results["learning_time_s"]
    capture = results["capture_time_s"]
    # wall time: stage 1's validation choice (not in the paper, nor in its stage 1 time) counts too
    qlbgfc_total = tech.qlbgfc_wall_s(times)
    gaps = results["path_gap_to_classical_m"]
    failures = results.get("failures", {})
    lines = [f"# Reproduction report: {results['mode']} mode, scale `{results['scale']}`, seed {results['seed']}", ""]
    if failures:
        games = len(results["capture_time_s"]) + len(results.get("baselines", {}))
        most = "**Most evaluation games failed**" if 2 * len(failures) > games else "**Evaluation games failed**"
        lines += [f"{most}: {len(failures)} of the {games} games from the evaluation start failed ({', '.join(sorted(failures))}: "
                  "diverged physics). They are not results: no capture time, escape or path gap is read from them.", ""]
    lines += across_seeds_lead(results, config, across_seeds)
    team = results.get("team")
    if team:
        lines += team_lead(team)
    else:
        lines += [f"Evaluation start: evader at {tuple(results['eval_start'])}, pursuer at the origin; "
                  f"horizon {results['eval_horizon_s']:.0f} s.", ""]
    lines += ["## Capture time from the evaluation start", "",
              "| technique | capture time |" if not team else "| technique | the team's capture time |", "|---|---|"]
    for name in tech.NAMES:
        lines.append(f"| {tech.LABELS[name]} | {_seconds(capture[name], results.get('outcome', {}).get(name))} |")
    sharp_key = tech.matchup_key("classical", "sharp_turn")
    sharp = "failed" if sharp_key in failures else None
    lines += [f"| classical pursuer vs sharp-turn evader | {_seconds(results['baselines']['classical_vs_sharp_turn_s'], sharp)} |",
              ""]
    if team:
        lines += team_captures(team, failures, sharp_key)
    lines += ["## Paper vs this run", "", "| quantity | paper | this run |", "|---|---|---|"]
    for role in ("pursuer", "evader"):
        lines.append(f"| ‖Q‖₁ at the end, {role} (Fig. 9) | {PAPER['q_norm_final'][role]:g} | {results['q_norm_final'][role]:.1f} |")
    for role in ("pursuer", "evader"):
        low, high = PAPER["q_range"][role]
        qlow, qhigh = results["q_range"][role]
        lines.append(f"| Q range over training, {role} (Fig. 10) | [{low}, {high}] | [{qlow:.2f}, {qhigh:.2f}] |")
    for key, label in (("phase1", "phase 1"), ("stage1", "stage 1"), ("stage2", "stage 2"), ("reward_ga", "reward-based GA")):
        lines.append(f"| learning time, {label} | {PAPER['learning_time_min'][key]} min | {times[key]:.2f} s |")
    if "stage1_validation" in times:
        lines.append(f"| learning time, stage 1 validation choice | - | {times['stage1_validation']:.2f} s |")
    lines.append(f"| learning time, QLBGFC total | {PAPER['qlbgfc_total_min']} min | {qlbgfc_total:.2f} s |")
    lines.append(f"| path closest to the classical strategy's (Fig. 8) | QLBGFC | {_closest_text(gaps)} |")
    lines += ["", "Mean distance of each technique's path from the classical path (m): "
              + ", ".join(f"{k} {_gap(v)}" for k, v in gaps.items()) + "."
              + (" A gap needs both games to have played out: none where either failed." if None in gaps.values() else ""),
              "", "## Where this run differs from the paper", ""]
    lines += differences(results, qlbgfc_total, config.qlambda.discount)
    lines += q_shape_lines(results, config)
    lines += ["", "Figures: `figures/fig5_pursuer_mfs.png` ... `figures/fig10_q_range.png`; tables: `tables.md`."]
    return "\n".join(lines) + "\n"


def closest_path(gaps: dict) -> str | None:
    """The technique whose path is closest to the classical one, among the games that did not fail
    (None when every one failed)."""
    measured = {k: v for k, v in gaps.items() if v is not None}
    return min(measured, key=measured.get) if measured else None


def _closest_text(gaps: dict) -> str:
    closest, measured = closest_path(gaps), sum(v is not None for v in gaps.values())
    if closest is None:
        return "none (every game failed)"
    return closest + (f" (of the {measured} whose games did not fail)" if measured < len(gaps) else "")


def _gap(value) -> str:
    return "– (a game failed)" if value is None else f"{value:.2f}"


def differences(results: dict, qlbgfc_total: float, discount: float) -> list[str]:
    """Plain sentences for every reported figure this run does not match."""
    notes = []
    bound = 1.0 / (1.0 - discount)
    for role in ("pursuer", "evader"):
        paper, ours = PAPER["q_norm_final"][role], results["q_norm_final"][role]
        if not 0.5 * paper <= ours <= 2 * paper:
            notes.append(f"- ‖Q‖₁ of the {role} ends at {ours:.1f}, not near the paper's {paper:g}. The paper's figure "
                         "means a mean |Q| of about 0.02 per table entry, while rewards of eq. (8) near ±0.3-0.7 per play "
                         "and γ = 0.8 give returns of order 1; we cannot tell what scaling the paper's tables had.")
        low, high = PAPER["q_range"][role]
        qlow, qhigh = results["q_range"][role]
        flow, fhigh = results["q_range_final"][role]
        if qlow < low - 0.05 or qhigh > high + 0.05:
            within = max(abs(qlow), abs(qhigh)) <= bound
            final_within = max(abs(flow), abs(fhigh)) <= bound
            notes.append(f"- The {role}'s Q values span [{qlow:.2f}, {qhigh:.2f}] over training, wider than the paper's "
                         f"[{low}, {high}]; "
                         + (f"they stay within 1/(1-γ) = {bound:g}." if within else
                            f"they pass 1/(1-γ) = {bound:g} in early episodes, where α = 1/i is near 1 and the traced "
                            "update of eq. (15) is not a contraction; the final table spans "
                            f"[{flow:.2f}, {fhigh:.2f}]" + (" (within the bound)." if final_within else ".")))
    closest = closest_path(results["path_gap_to_classical_m"])
    if closest is not None and closest != "qlbgfc" and results["path_gap_to_classical_m"].get("qlbgfc") is not None:
        notes.append(f"- QLBGFC's path is not the closest to the classical one in this run ({closest} is).")
    capture = results["capture_time_s"]
    for name in tech.LEARNED:
        if results.get("outcome", {}).get(name) == "failed":
            notes.append(f"- With {name} the game from the evaluation start failed ({results['failures'][name]}): "
                         "neither a capture nor an escape.")
        elif capture[name] is None:
            notes.append(f"- With {name} the evader escapes from the evaluation start within the horizon.")
    if results["learning_time_s"]["reward_ga"] < qlbgfc_total:
        notes.append("- The reward-based GA learns faster than QLBGFC here (the paper: QLBGFC takes 54% of its time); "
                     "both are seconds, not minutes.")
    if not notes:
        notes.append("- Nothing: every compared figure is within the paper's reported range.")
    return notes
