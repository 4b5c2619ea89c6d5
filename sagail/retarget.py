"""`sagail retarget FILE --out JOINTS.csv`: a Leap hand recording to a joint-stream file."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from sagail.errors import UserError
from teleop.retarget import DEFAULT_ALPHA, retarget_file


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", help="Leap recording: leapjs-playback .json.lz / .json, or a leap-live capture")
    parser.add_argument("--out", required=True, help="joint-stream file to write (.csv or .jsonl)")
    parser.add_argument("--hand", choices=("right", "left"), default="right", help="the hand that drives")
    parser.add_argument("--alpha", type=float, default=DEFAULT_ALPHA, help="low-pass factor at 100 Hz (1: off)")
    parser.add_argument(
        "--calibrate-frames", type=int, default=0, help="take the first N frames as the neutral (flat) pose"
    )
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")


def run(args: argparse.Namespace) -> int:
    if not 0.0 < args.alpha <= 1.0:
        raise UserError(f"--alpha must be in (0, 1], not {args.alpha}")
    if Path(args.out).exists():  # a joint-stream file may be someone's only copy of a session
        raise UserError(f"--out {args.out} already exists; pick a new file")
    summary = retarget_file(
        args.file,
        args.out,
        hand=args.hand,
        alpha=args.alpha,
        calibrate_frames=args.calibrate_frames,
        progress=None if args.json else (lambda msg: print(msg, file=sys.stderr)),
    )
    if args.json:
        print(json.dumps(summary))
    return 0
