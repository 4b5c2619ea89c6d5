"""Would the authors' "trivially solved" rule have acted on a Goal-SAGAIL run? Read from its stored episodes.

    python scripts/trivial_check.py RUN_DIR [RUN_DIR ...] [--threshold -4]

With `trivial_return=T` a successful training episode whose return is T or more stays out of R_E; nothing
else changes. So a run trained without the rule is, epoch for epoch, the run with it for as long as no
successful training episode (one with a return above minus its length) had a return of T or more. The run's
checkpoint holds its training episodes: R_B the ones not promoted (the newest `buffer_size / horizon` of
them; older ones are overwritten) and R_E every promoted one after the demos. This prints, per run, how many
of the run's training episodes are still stored, their best return, and how many the rule would route out.
"0" with "all N" stored means the two lines are the same run up to the checkpoint's epoch; where R_B has
overwritten episodes, an earlier check of the same run covers them.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from learner.runs import read_checkpoint, read_config


def agent_returns(state: dict, n_demos: int) -> tuple[np.ndarray, np.ndarray, int, int, int]:
    """(returns and lengths of the stored training episodes, episodes trained on, R_B's oldest stored
    insertion, R_B's insertions)."""
    rb, re = state["R_B"], state.get("R_E")
    n = int(rb["size"])
    returns = [np.asarray(rb["returns"][:n], np.float64)]
    lengths = [np.asarray(rb["lengths"][:n], np.int64)]
    order = np.asarray(rb["order"][:n])
    trained = int(rb["total_added"])
    if re is not None:
        m = int(re["size"])
        promoted = np.asarray(re["order"][:m]) >= n_demos  # the demos go in first
        returns.append(np.asarray(re["returns"][:m], np.float64)[promoted])
        lengths.append(np.asarray(re["lengths"][:m], np.int64)[promoted])
        trained += int(re["total_added"]) - n_demos
    oldest = int(order.min()) if n else 0
    return np.concatenate(returns), np.concatenate(lengths), trained, oldest, int(rb["total_added"])


def rule_hits(returns: np.ndarray, lengths: np.ndarray, threshold: float) -> np.ndarray:
    """The episodes the rule routes out: successful (a return above -length: some step was at the goal)
    with a return of `threshold` or more."""
    return (returns >= threshold) & (returns > -lengths)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+")
    ap.add_argument("--threshold", type=float, default=-4.0, help="the rule's T (default -4: 100-step episodes)")
    args = ap.parse_args(argv)
    print(f"| run | epoch | env steps | training episodes | stored | best return | return >= {args.threshold:g} |")
    print("|---|---|---|---|---|---|---|")
    for run in args.runs:
        cfg = read_config(run)
        if cfg.algo != "goal-sagail":
            raise SystemExit(f"trivial_check: {run} is a {cfg.algo} run; the rule belongs to Goal-SAGAIL")
        state = read_checkpoint(Path(run))
        returns, lengths, trained, oldest, rb_added = agent_returns(state, int(cfg.extra.get("n_demos", 0)))
        hits = int(rule_hits(returns, lengths, args.threshold).sum())
        stored = f"all {trained:,}" if oldest == 0 else f"{len(returns):,} (R_B from #{oldest:,} of {rb_added:,})"
        best = f"{returns.max():.0f}" if len(returns) else "-"
        print(f"| {run} | {state['epoch']} | {int(state['env_steps']):,} | {trained:,} | {stored} | {best} | {hits} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
