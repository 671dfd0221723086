"""Redraw a reproduce run's figures, tables and report from its saved files, without retraining.

    python experiments/redraw_figures.py runs/paper
"""
import argparse
from pathlib import Path

import numpy as np

from pe_mujoco.core import files as storage
from pe_mujoco.core.config import ROLES, RunConfig
from pe_mujoco.study.reports import figures
from pe_mujoco.study.reports import reproduce as report


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run", type=Path, help="a folder written by `pe-mujoco reproduce`")
    args = parser.parse_args()
    results = storage.read_json(args.run / "results.json")
    config = RunConfig.from_dict(storage.read_json(args.run / "config.json"))
    controllers = [np.asarray(storage.read_json(args.run / "policies" / f"qlbgfc_{role}.json")["params"])
                   for role in ROLES]
    for path in figures.draw_all(args.run, results):
        print(path)
    storage.write_text(args.run / "tables.md", report.tables_markdown(results, config, controllers))
    storage.write_text(args.run / "report.md", report.report_markdown(results, config))
    print(args.run / "tables.md", args.run / "report.md", sep="\n")


if __name__ == "__main__":
    main()
