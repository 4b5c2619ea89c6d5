"""`sagail train`: train one algorithm on one env into a run folder (a thin layer over learner.train)."""

from __future__ import annotations

import argparse


def add_arguments(p: argparse.ArgumentParser) -> None:
    from learner.config import ALGOS, PRESETS

    p.add_argument("--algo", required=True, choices=ALGOS)
    p.add_argument("--env", required=True, help="gymnasium goal-env id, e.g. ShadowHandBlockRotateZ-v0")
    p.add_argument("--demos", help="folder of MCAP demo episodes (needed by the imitation algorithms)")
    p.add_argument("--out", required=True, help="run folder (config.json, metrics.csv, checkpoint.pt)")
    p.add_argument("--epochs", type=int)
    p.add_argument("--seed", type=int, help="default 0 (a resumed run keeps its own)")
    p.add_argument("--preset", default="paper", choices=list(PRESETS), help="run size (default: paper)")
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue the run in --out from checkpoint.pt with its saved settings (--epochs may extend it; "
        "a --seed or --set that differs from them is refused)",
    )
    p.add_argument("--authors-options", action="store_true",
                   help="use the authors' code's choices where the paper is silent or differs")  # fmt: skip
    p.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                   help="override any config field (repeatable), e.g. --set gail_mix=add")  # fmt: skip
    p.add_argument("--threads", type=int, help="torch CPU threads")
    p.add_argument("--quiet", action="store_true", help="no progress output")


def run(args) -> int:
    from learner.runs import train_config
    from learner.trainer import train

    cfg, explicit = train_config(
        args.algo, args.env, args.out, preset=args.preset, seed=args.seed, demos=args.demos, epochs=args.epochs,
        sets=args.set, authors_options=args.authors_options, threads=args.threads, quiet=args.quiet,
        resume=args.resume,
    )  # fmt: skip
    result = train(cfg, resume=args.resume, explicit=explicit)
    if result.metrics:
        last = result.metrics[-1]
        print(f"{result.run_dir}: epoch {last['epoch']} env_steps {last['env_steps']} "
              f"success_rate {last['success_rate']:.3f}")  # fmt: skip
    return 0
