"""`sagail compare`: learning curves of several runs (mean and spread over seeds, a line per configuration)."""

from __future__ import annotations

import argparse
import os
from pathlib import Path


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("run_dirs", nargs="+", metavar="RUN_DIR")
    p.add_argument("--out", help="folder for compare.png and summary.csv (default: RUNS_PARENT/compare)")


def run(args) -> int:
    from learner.compare import compare_runs, format_table

    parents = [os.path.dirname(os.path.abspath(d)) for d in args.run_dirs]
    out = args.out or Path(os.path.commonpath(parents)) / "compare"
    table, plot = compare_runs(args.run_dirs, out)
    print(format_table(table))
    print(f"plot: {plot}")
    return 0
