"""`sagail sweep`: a method x seed x setting grid on Ray, on this machine or a cluster (a thin layer over
learner.sweep). Each run folder is the one `sagail train` writes; re-running the command continues it."""

from __future__ import annotations

import argparse
import sys

from sagail.errors import UserError


def add_arguments(p: argparse.ArgumentParser) -> None:
    from learner.config import ALGOS, PRESETS

    p.add_argument("--algos", nargs="+", required=True, choices=ALGOS, metavar="ALGO", help=", ".join(ALGOS))
    p.add_argument("--seeds", nargs="+", type=int, required=True, metavar="SEED",
                   help="one run per algorithm (and grid point) per seed")  # fmt: skip
    p.add_argument("--out", required=True, metavar="DIR",
                   help="sweep folder: DIR/<algo>[-<field><value>...]-s<seed>/, DIR/compare/")  # fmt: skip
    p.add_argument("--env", default="ShadowHandBlockRotateZ-v0", help="goal-env id (default: %(default)s)")
    p.add_argument("--demos", metavar="DIR", help="folder of MCAP demo episodes (for the imitation algorithms)")
    p.add_argument("--preset", default="paper", choices=list(PRESETS), help="run size (default: paper)")
    p.add_argument("--epochs", type=int, help="as `sagail train --epochs` (default: the preset's)")
    p.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                   help="a config field for every run (repeatable), as `sagail train --set`")  # fmt: skip
    p.add_argument("--grid", action="append", default=[], metavar="FIELD=V1,V2",
                   help="a config field to sweep over (repeatable; the runs are the cross product)")  # fmt: skip
    p.add_argument("--authors-options", action="store_true", help="as `sagail train --authors-options`")
    p.add_argument("--address", metavar="ADDR",
                   help="join this Ray cluster (HEAD_IP:6379); default: a local Ray on this machine")  # fmt: skip
    p.add_argument("--cpus-per-run", type=int, default=1, help="Ray CPUs and torch threads a run (default 1)")
    p.add_argument("--gpus-per-run", type=float, default=0.0,
                   help="Ray GPUs a run holds (a run uses them with --set device=cuda or auto)")  # fmt: skip
    p.add_argument("--max-concurrent", type=int, help="at most this many runs at once (default: what fits)")
    p.add_argument("--max-retries", type=int, default=2, help="restarts of a run whose worker died (default 2)")
    p.add_argument("--print-commands", action="store_true",
                   help="print the equivalent `sagail train` lines of the unfinished runs instead")  # fmt: skip


def spec_from_args(args):
    from learner.sweep import SweepSpec, parse_grid

    return SweepSpec(
        algos=tuple(args.algos), seeds=tuple(args.seeds), out=args.out, env_id=args.env, demos=args.demos,
        preset=args.preset, epochs=args.epochs, sets=tuple(args.set), grid=parse_grid(args.grid),
        authors_options=args.authors_options, address=args.address, cpus_per_run=args.cpus_per_run,
        gpus_per_run=args.gpus_per_run, max_concurrent=args.max_concurrent, max_retries=args.max_retries,
    ).validate()  # fmt: skip


def run(args) -> int:
    from learner.sweep import run_sweep, train_commands

    spec = spec_from_args(args)
    if args.print_commands:
        lines, finished = train_commands(spec)
        print("\n".join(lines))
        if finished:
            print(f"# {len(finished)} finished run(s) left out: {', '.join(t.name for t in finished)}", file=sys.stderr)
        return 0
    result = run_sweep(spec)
    if result.compare_table:
        from learner.compare import format_table

        print(format_table(result.compare_table))
        print(f"compare: {result.out / 'compare'}")
    if result.failed:
        first = result.trials[result.failed[0]].error
        raise UserError(f"{len(result.failed)} of {len(result.trials)} runs failed; {first} "
                        f"(all: {result.out / 'sweep.json'})")  # fmt: skip
    return 0
