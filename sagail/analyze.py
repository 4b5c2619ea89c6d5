"""`sagail analyze DIR [DIR...] [--out DIR]`: the demo-distribution analysis (thin over `teleop.analyze`)."""

from __future__ import annotations

import argparse
import time


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "dirs",
        nargs="+",
        metavar="DIR",
        help="demo folders (episode_*.mcap), one set each; all of 7-d rotation or all of 3-d position goals",
    )
    p.add_argument(
        "--out", default="analysis", metavar="DIR", help="summary.json, distribution.png (default ./analysis)"
    )
    p.add_argument("--per-episode", action="store_true", help="also print one row per episode")
    p.add_argument("--no-plot", action="store_true", help="skip distribution.png")


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from teleop.analyze import analyze, format_report

    t0 = time.perf_counter()
    summary = analyze(args.dirs, args.out, plot=not args.no_plot)
    print(format_report(summary, per_episode=args.per_episode))
    out = Path(args.out)
    written = [out / "summary.json"] + ([] if args.no_plot else [out / "distribution.png"])
    skipped = len(summary["errors"])
    tail = f"; {skipped} file(s) skipped" if skipped else ""
    print(
        f"\nanalyze: {summary['episodes']} episodes in {time.perf_counter() - t0:.2f} s{tail}; wrote "
        + ", ".join(str(p) for p in written)
    )
    return 0
