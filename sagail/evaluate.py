"""`sagail evaluate`: success rate and mean return of a trained run; optionally record its rollouts."""

from __future__ import annotations

import argparse


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("run_dir", metavar="RUN_DIR", help="a run folder written by `sagail train`")
    p.add_argument("--episodes", type=int, default=100, metavar="N", help="episodes to run (default 100)")
    p.add_argument("--record", metavar="DIR", help="write the rollouts as MCAP demo files into DIR")
    p.add_argument("--only-successful", action="store_true", help="with --record: keep successful ones")
    p.add_argument("--seed", type=int, default=12345, help="evaluation seed (default 12345)")
    p.add_argument("--epoch", type=int, help="the policy saved after this epoch (default: the latest)")
    p.add_argument("--env", metavar="ID", help="run the policy on this env instead (same obs/goal/action sizes)")
    p.add_argument(
        "--keep",
        type=int,
        metavar="N",
        help="with --record: stop once N episodes are recorded (--episodes is then the most tried)",
    )


def run(args) -> int:
    from learner.evaluate import evaluate_run

    if args.episodes < 1:
        raise ValueError("--episodes must be at least 1")
    if args.keep is not None and not args.record:
        raise ValueError("--keep needs --record DIR")
    res = evaluate_run(args.run_dir, args.episodes, args.record, args.seed, args.only_successful,
                       epoch=args.epoch, keep=args.keep, env_id=args.env)  # fmt: skip
    print(f"episodes {res.episodes} success_rate {res.success_rate:.3f} mean_return {res.mean_return:.2f}")
    if args.record:
        print(f"recorded {len(res.recorded)} episodes into {args.record}")
    return 0
