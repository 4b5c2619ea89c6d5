"""`sagail train`: train one algorithm on one env into a run folder (a thin layer over learner.train)."""

from __future__ import annotations

import argparse


class ListSettings(argparse.Action):
    """`--list-settings`: the TrainConfig table, printed before the required flags are checked."""

    def __init__(self, option_strings, dest, **kwargs):
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None):
        from learner.config import settings_table

        print(settings_table())
        parser.exit(0)


def add_arguments(p: argparse.ArgumentParser) -> None:
    from learner.config import ALGOS, PRESETS
    from shadowhand_env import ENV_IDS

    p.add_argument("--list-settings", action=ListSettings, help="print every training setting (type, default, meaning)")
    p.add_argument("--algo", required=True, choices=ALGOS, help=f"the method: {', '.join(ALGOS)}")
    p.add_argument(
        "--env",
        required=True,
        metavar="ID",
        help=f"gymnasium goal-env id: {', '.join(ENV_IDS)}, or a Gymnasium-Robotics id (Fetch*, HandManipulate*)",
    )
    p.add_argument("--demos", help="folder of MCAP demo episodes (needed by the imitation algorithms)")
    p.add_argument("--out", required=True, help="run folder (config.json, metrics.csv, checkpoint.pt)")
    p.add_argument("--epochs", type=int, metavar="N", help="epochs to train (default: the preset's)")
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
