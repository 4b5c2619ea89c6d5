"""`sagail compare`: learning curves of several runs (mean and spread over seeds, a line per configuration)."""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from sagail.errors import UserError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("run_dirs", nargs="+", metavar="RUN_DIR", help="run folders written by `sagail train`")
    p.add_argument("--out", help="folder for compare.png and summary.csv (default: RUNS_PARENT/compare)")
    p.add_argument("--demos", metavar="DIR", help="draw these demos' own success level (share of demos whose "
                   "last step succeeds) as a dashed line")  # fmt: skip
    p.add_argument("--smooth", type=int, default=1, metavar="K",
                   help="curves and table from each run's running mean over K evaluations (for runs with few "
                   "test episodes an epoch; default 1: as logged)")  # fmt: skip


def run(args) -> int:
    from learner.compare import compare_runs, format_table

    if args.smooth < 1:
        raise UserError(f"--smooth {args.smooth}: must be at least 1")
    parents = [os.path.dirname(os.path.abspath(d)) for d in args.run_dirs]
    out = args.out or Path(os.path.commonpath(parents)) / "compare"
    table, plot = compare_runs(args.run_dirs, out, demos=args.demos, smooth=args.smooth)
    print(format_table(table))
    print(f"plot: {plot}")
    return 0
