"""Runs side by side at fixed env-step marks: the markdown table of docs/results.md's comparisons.

    python scripts/compare_marks.py RUN_DIR [RUN_DIR ...] --every 100000 [--levels 0.2 0.5] [--upto STEPS]
        [--window START END]

One row per run: test success at every multiple of `--every` env steps that the run logged, then the first
env-step count where success reached each `--levels` value in two consecutive evaluations (one evaluation
of 100 episodes is ±0.05 at these rates, so a single lucky one does not count), and R_E's size and the
discriminator's expert accuracy at the last row. `--upto` cuts every run at the same budget. A method with
several seeds gets a mean row as well, over the steps all its seeds logged (runs are grouped into methods
as `sagail compare` groups them into lines). `--window` adds the mean of each run's evaluations from START to
END env steps (both included; blank where a run stops before END), where single evaluations are too noisy to
rank runs, and the mean row gives the seeds' mean of it ± their standard deviation.
"""

from __future__ import annotations

import argparse
import sys
from collections import defaultdict

import numpy as np

from learner.compare import line_names
from learner.runs import read_config, read_metrics


def first_sustained(steps: list[int], success: list[float], level: float) -> int | None:
    """First step whose evaluation and the next both reach `level` (the last evaluation alone counts at the end)."""
    for i, (s, y) in enumerate(zip(steps, success, strict=True)):
        nxt = success[i + 1] if i + 1 < len(success) else y
        if y >= level and nxt >= level:
            return s
    return None


def curve_cells(name: str, seed: str, at: dict[int, float], marks: list[int], levels: list[float],
                window_cell: str | None = None) -> list[str]:  # fmt: skip
    steps = sorted(at)
    success = [at[s] for s in steps]
    cells = [name, seed, f"{steps[-1]:,}" if steps else "-"]
    cells += [f"{at[m]:.2f}" if m in at else "" for m in marks]
    if window_cell is not None:  # only tables made with --window have the column
        cells.append(window_cell)
    for level in levels:
        hit = first_sustained(steps, success, level)
        cells.append("-" if hit is None else f"{hit:,}")
    return cells


def success_at(rows: list[dict]) -> dict[int, float]:
    return {int(r["env_steps"]): float(r["success_rate"]) for r in rows}


def window_mean(at: dict[int, float], window: tuple[int, int]) -> float | None:
    """Mean success over the evaluations in [start, end]; None unless the run logged through `end`."""
    start, end = window
    inside = [y for s, y in at.items() if start <= s <= end]
    return float(np.mean(inside)) if inside and max(at) >= end else None


def row_cells(cfg, name: str, rows: list[dict], marks: list[int], levels: list[float], window) -> list[str]:
    at = success_at(rows)
    cell = None
    if window:
        mean = window_mean(at, window)
        cell = "" if mean is None else f"{mean:.3f}"
    cells = curve_cells(name, f"{cfg.seed}", at, marks, levels, cell)
    last = rows[-1] if rows else {}
    cells.append(last.get("expert_buffer_episodes") or "-")
    acc = last.get("disc_expert_acc") or ""
    cells.append(f"{float(acc):.3f}" if acc else "-")
    return cells


def mean_cells(name: str, seed_rows: list[list[dict]], marks: list[int], levels: list[float], window) -> list[str]:
    """The seeds' mean success at the steps all of them logged (a seed logged every 100k limits it to those)."""
    curves = [success_at(rows) for rows in seed_rows]
    common = set.intersection(*(set(c) for c in curves))
    mean = {s: sum(c[s] for c in curves) / len(curves) for s in common}
    cell = None
    if window:
        per_seed = [window_mean(c, window) for c in curves]
        cell = f"{np.mean(per_seed):.3f} ± {np.std(per_seed):.3f}" if None not in per_seed else ""
    return curve_cells(f"{name} (mean)", f"{len(curves)} seeds", mean, marks, levels, cell) + ["", ""]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+")
    ap.add_argument("--every", type=int, default=100_000, help="env steps between the table's columns")
    ap.add_argument("--levels", type=float, nargs="*", default=[0.2, 0.5])
    ap.add_argument("--upto", type=int, default=None, help="cut every run at this many env steps")
    ap.add_argument("--window", type=int, nargs=2, metavar=("START", "END"), help="add each run's mean over it")
    args = ap.parse_args(argv)
    if args.window and not 0 <= args.window[0] <= args.window[1]:
        ap.error(f"--window {args.window[0]} {args.window[1]}: START must be >= 0 and <= END")
    runs = [(read_config(d), [r for r in read_metrics(d) if args.upto is None or int(r["env_steps"]) <= args.upto])
            for d in args.runs]  # fmt: skip
    longest = max(int(r["env_steps"]) for _, rows in runs for r in rows)
    marks = list(range(args.every, longest + 1, args.every))
    head = ["method", "seed", "env steps"] + [f"@{m // 1000}k" for m in marks]
    head += [f"mean {args.window[0] // 1000}-{args.window[1] // 1000}k"] if args.window else []
    head += [f"first >= {lv:g} (twice)" for lv in args.levels] + ["R_E episodes", "D expert acc"]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    by_name = defaultdict(list)  # a method is a line of `sagail compare`: algorithm plus differing settings
    for (cfg, rows), name in zip(runs, line_names([cfg for cfg, _ in runs]), strict=True):
        print("| " + " | ".join(row_cells(cfg, name, rows, marks, args.levels, args.window)) + " |")
        by_name[name].append(rows)
    for name, seed_rows in by_name.items():
        if len(seed_rows) > 1:
            print("| " + " | ".join(mean_cells(name, seed_rows, marks, args.levels, args.window)) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
