"""Test / train success averaged over consecutive env-step windows, one row per run: a learning curve as a table.

    python scripts/window_means.py RUN_DIR [RUN_DIR ...] [--every 100000] [--upto STEPS]

A single evaluation of 10 test episodes (the `cpu` preset) moves by 0.1 per success, so a curve that noisy is
read as window means: cell k is the mean of the run's evaluations logged in (k * every, (k + 1) * every],
"test / train" (train: the share of successful training episodes of those epochs, exploration noise on).
Rows are labelled with the run's env id, algorithm and seed; a window the run has not finished is left out.
"""

from __future__ import annotations

import argparse

import numpy as np

from learner.compare import variant_labels
from learner.runs import read_config, read_metrics


def window_means(rows: list[dict], every: int, upto: int | None) -> list[tuple[float, float]]:
    steps = np.array([int(r["env_steps"]) for r in rows])
    test = np.array([float(r["success_rate"]) for r in rows])
    train = np.array([float(r["train_success_rate"]) for r in rows])
    end = min(int(steps.max()), upto or int(steps.max()))
    out = []
    for k in range(end // every):
        m = (steps > k * every) & (steps <= (k + 1) * every)
        out.append((float(test[m].mean()), float(train[m].mean())))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+")
    ap.add_argument("--every", type=int, default=100_000)
    ap.add_argument("--upto", type=int, default=None)
    args = ap.parse_args(argv)
    configs = [read_config(run) for run in args.runs]
    labels = variant_labels(configs)  # "goal-sagail (trivial_return=-4.0)": the setting that makes it a line
    table = [(f"{cfg.env_id} {label} s{cfg.seed}", window_means(read_metrics(run), args.every, args.upto))
             for run, cfg, label in zip(args.runs, configs, labels, strict=True)]  # fmt: skip
    n = max(len(cells) for _, cells in table)
    k = args.every // 1000
    print("| run | " + " | ".join(f"{i * k}-{(i + 1) * k}k" for i in range(n)) + " |")
    print("|---|" + "---|" * n)
    for label, cells in table:
        text = [f"{a:.2f} / {b:.2f}" for a, b in cells] + ["–"] * (n - len(cells))
        print(f"| {label} | " + " | ".join(text) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
