"""Redraw a comparison study's figures and report from its results.json and paths.npz, without
retraining (a folder written by `pe-mujoco compare` or `pe-mujoco sweep`; keys as in
pe_mujoco.study.pipeline.techniques).

    python experiments/compare_figures.py runs/compare
"""
import argparse
from pathlib import Path

from pe_mujoco.core import files as storage
from pe_mujoco.study.reports import compare as compare_plots


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("study", type=Path, help="a folder written by `pe-mujoco compare`")
    args = parser.parse_args()
    results = storage.read_json(args.study / "results.json")
    for path in compare_plots.draw_all(args.study, results):
        print(path)
    storage.write_text(args.study / "report.md", compare_plots.report_markdown(results))
    print(args.study / "report.md")


if __name__ == "__main__":
    main()
