"""The table of `pe-mujoco models` (:func:`pe_mujoco.study.studies.fidelity.model_table`) as
markdown: each physics model's closed-loop cost and its four fidelity bounds."""
from __future__ import annotations


def table_markdown(table: dict) -> str:
    """The table as markdown: cost (relative time per simulated second, 1 = the first row) and bounds."""
    def cell(bounds: dict, name: str) -> str:
        value = bounds[name]
        if value is None:       # no value: a failed world, or (capture) no capture within the game
            escaped = name == "capture" and "failed" not in bounds.get("capture_outcomes", {}).values()
            text = "no capture" if escaped else "failed"
        else:
            text = f"{value:.2%}" if name in ("radius", "full_lock") else f"{value:.2f}"
        return f"{text} {'✓' if bounds['holds'][name] else '✗'}"

    def cost(row: dict) -> str:
        if row["game_plays_per_s"] is None:
            return "– (worlds failed) | –"
        ratio = "–" if row["cost_ratio"] is None else f"{row['cost_ratio']:.2f}"
        return f"{row['game_plays_per_s']:,.0f} | {ratio}"
    lines = [f"| model | MuJoCo steps per period | game-plays/s | time vs `{table['reference']}` | radius (≤ 1%) | "
             "full lock (≤ 2%) | open loop, median of 64 [m] (≤ 0.4) | classical capture [s] (≤ 1) | all bounds |",
             "|---|---|---|---|---|---|---|---|---|"]
    for row in table["rows"]:
        b = row["bounds"]
        lines.append(f"| {row['name']} | {row['substeps']} | {cost(row)} | "
                     + " | ".join(cell(b, name) for name in b["holds"]) + f" | {'yes' if row['holds'] else 'no'} |")
    return "\n".join(lines) + "\n"
