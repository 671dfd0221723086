"""The README's table of classical team capture times: 1v1, 2v1 and 3v1 from fixed starts, in the
ideal model, in physics, and in physics with the cars colliding.

    python experiments/teams_table.py --out runs/teams_table

The pursuers start in the default formation (line abreast at (0, 0), heading 0, game.formation_spacing
apart), the evader at (6, 7); every robot plays its 1v1 strategy toward its assigned opponent
(game.assignment = nearest): classical pursuers against the classical and the sharp-turn evader.
Writes table.md and results.json (each game's capture time, captor and outcome, and the whole
configuration, MuJoCo options included) to --out, and prints the table.
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

from pe_mujoco.control.policies import ClassicalPolicy, SharpTurnEvader
from pe_mujoco.control.teams import TeamPlayers, play_team_games
from pe_mujoco.core import files as storage
from pe_mujoco.core.config import EVADER, PURSUER, GameConfig, PhysicsConfig
from pe_mujoco.core.team_game import TeamGame

SIZES = (1, 2, 3)
COLUMNS = (("ideal (kinematic)", "kinematic", False), ("physics", "physics", False),
           ("physics, cars collide", "physics", True))
PLAYS = 6000                  # 600 s


def play(game: GameConfig, evader: str, mode: str, collide: bool) -> dict:
    players = TeamPlayers(game, ClassicalPolicy(PURSUER, game),
                          ClassicalPolicy(EVADER, game) if evader == "classical" else SharpTurnEvader(game))
    team = TeamGame(game, 1, mode, PhysicsConfig(collide_cars=collide))
    try:
        outcome = play_team_games(team, players, None, PLAYS)
    finally:
        team.close()
    time = float(outcome.team_time[0])
    return {"outcome": outcome.outcomes()[0], "capture_time_s": time if time == time else None,
            "captured_by": int(outcome.captured_by[0, 0])}


def cell(result: dict) -> str:
    if result["outcome"] == "captured":
        return f"{result['capture_time_s']:.2f} s (pursuer_{result['captured_by']})"
    return "failed" if result["outcome"] == "failed" else f"escapes ({PLAYS // 10} s)"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("runs/teams_table"))
    args = parser.parse_args()
    rows, results = [], []
    for evader in ("classical", "sharp-turn"):
        for spacing in ((2.0,) if evader == "classical" else (2.0, 6.0)):
            for pursuers in SIZES:
                if pursuers == 1 and spacing != 2.0:
                    continue
                game = GameConfig(pursuers=pursuers, formation_spacing=spacing)
                cells = {}
                for name, mode, collide in COLUMNS:
                    cells[name] = play(game, evader, mode, collide)
                    results.append({"evader": evader, "pursuers": pursuers, "formation_spacing": spacing, "mode": mode,
                                    "collide_cars": collide, **cells[name]})
                spaced = "" if pursuers == 1 else f", {spacing:g} m apart"
                rows.append(f"| {pursuers}v1{spaced} | {evader} | " + " | ".join(cell(cells[name]) for name, _, _ in COLUMNS) + " |")
    header = "| team | evader | " + " | ".join(name for name, _, _ in COLUMNS) + " |"
    table = "\n".join([header, "|" + "---|" * (len(COLUMNS) + 2), *rows])
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "table.md").write_text(table + "\n")
    storage.write_json(args.out / "results.json", {
        "games": results, "plays": PLAYS, "game": dataclasses.asdict(GameConfig()),
        "physics": {"collide_cars=False": dataclasses.asdict(PhysicsConfig()),
                    "collide_cars=True": dataclasses.asdict(PhysicsConfig(collide_cars=True))}})
    print(table)
    print(f"wrote {args.out / 'table.md'}, {args.out / 'results.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
