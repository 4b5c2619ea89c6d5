"""A run's best policy: the saved epochs whose test success was highest, evaluated again on fresh episodes.

    python scripts/best_policy.py RUN_DIR [--candidates 5] [--window 5] [--episodes 100] [--seed 4242]

An epoch's logged test success is over a handful of episodes (10 in the `cpu` preset), too few to pick a
policy by. Candidates are the epochs with the highest mean logged success over `--window` epochs centred
on them (each with a saved policy under RUN_DIR/policies); each is evaluated on `--episodes` episodes of
its own seed, different from the training run's test seeds, and the best of those is the answer. The table
is markdown; the last line is the chosen epoch, for `sagail evaluate RUN --epoch E --record DIR`.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from learner.evaluate import evaluate_run
from learner.runs import read_metrics


def centred_means(success: np.ndarray, window: int) -> np.ndarray:
    """Each epoch's mean logged success over the `window` epochs centred on it (fewer at the ends)."""
    half = window // 2
    return np.array([success[max(0, i - half) : i + half + 1].mean() for i in range(len(success))])


def candidate_epochs(epochs: np.ndarray, success: np.ndarray, window: int, k: int, saved: set[int]) -> list[int]:
    """The k saved epochs with the highest centred `window`-epoch mean of logged success (ties: later first)."""
    means = centred_means(success, window)
    order = sorted(range(len(epochs)), key=lambda i: (-means[i], -epochs[i]))
    return [int(epochs[i]) for i in order if int(epochs[i]) in saved][:k]


def saved_epochs(run_dir: Path) -> set[int]:
    return {int(p.stem.split("-")[1]) for p in (run_dir / "policies").glob("epoch-*.pt")}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run")
    ap.add_argument("--candidates", type=int, default=5)
    ap.add_argument("--window", type=int, default=5, help="epochs of logged success averaged to rank them")
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--seed", type=int, default=4242)
    args = ap.parse_args(argv)
    run = Path(args.run)
    rows = read_metrics(run)
    epochs = np.array([int(r["epoch"]) for r in rows])
    success = np.array([float(r["success_rate"]) for r in rows])
    saved = saved_epochs(run)
    if not saved:
        raise SystemExit(f"best_policy: {run}/policies holds no saved policy")
    picks = candidate_epochs(epochs, success, args.window, args.candidates, saved)
    means = centred_means(success, args.window)
    print(f"| epoch | env steps | logged success ({args.window}-epoch mean) | success on {args.episodes} episodes |")
    print("|---|---|---|---|")
    best = None
    for e in picks:
        i = int(np.flatnonzero(epochs == e)[0])
        result = evaluate_run(run, episodes=args.episodes, seed=args.seed, epoch=e)
        print(f"| {e} | {int(rows[i]['env_steps']):,} | {means[i]:.2f} | {result.success_rate:.2f} |", flush=True)
        if best is None or result.success_rate > best[1]:
            best = (e, result.success_rate)
    print(f"best epoch {best[0]} (success {best[1]:.2f} on {args.episodes} episodes, seed {args.seed})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
