"""`sagail export DIR --format minari --out NAME`: a demo folder as a dataset other tools load (thin over
`teleop.minari_export`)."""

from __future__ import annotations

import argparse
import sys

from sagail.errors import UserError

FORMATS = ("minari", "lerobot")
# Checked against lerobot 0.4.4's own requirements (its wheel's metadata), not installed.
LEROBOT_WHY = (
    "--format lerobot is not offered: LeRobot 0.4 pins its own stack (rerun-sdk<0.27 where this project "
    "needs >=0.41, torch<2.11, datasets, diffusers, wandb, torchcodec), far heavier than this project; "
    "export --format minari (minari.load_dataset) or read the MCAP files with teleop.mcap_io.load_episodes"
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("dir", metavar="DIR", help="a demo folder (episode_*.mcap) or one demo file")
    p.add_argument("--format", choices=FORMATS, default="minari", help="dataset format (default minari)")
    p.add_argument(
        "--out",
        required=True,
        metavar="NAME",
        help="dataset id, [namespace/]name[-vN] (-v0 added when no version is given)",
    )
    p.add_argument(
        "--datasets-dir",
        metavar="ROOT",
        default=None,
        help="Minari's datasets root to write under (default $MINARI_DATASETS_PATH, else ./minari_datasets; "
        "load with MINARI_DATASETS_PATH=ROOT)",
    )
    p.add_argument("--no-check", action="store_true", help="skip reading the dataset back against the files")


def run(args: argparse.Namespace) -> int:
    if args.format == "lerobot":
        raise UserError(LEROBOT_WHY)
    from teleop.minari_export import export_minari

    result = export_minari(args.dir, args.out, datasets_dir=args.datasets_dir, check=not args.no_check)
    for path, why in result.skipped:
        print(f"export: skipped {path}: {why}", file=sys.stderr)
    print(
        f"export: {result.episodes} episodes ({result.steps} steps) -> {result.path} in {result.seconds:.1f} s; "
        f"load with MINARI_DATASETS_PATH={result.datasets_dir} and minari.load_dataset({result.dataset_id!r})",
        file=sys.stderr,
    )
    return 0
