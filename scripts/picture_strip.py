"""Evenly spaced frames of a video side by side in one PNG: a picture of an episode for a document.

    python scripts/picture_strip.py VIDEO.mp4 --out strip.png [--frames 5] [--first 0] [--last -1]

Pairs with `sagail replay PATH --video` (a demo) and `sagail evaluate RUN --record DIR` then replay (a policy).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np

from shadowhand_env.files import atomic_write


def read_frames(path: Path) -> list[np.ndarray]:
    cap = cv2.VideoCapture(str(path))
    frames = []
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        frames.append(frame)
    cap.release()
    if not frames:
        raise SystemExit(f"picture_strip: {path}: no frames could be read")
    return frames


def strip(frames: list[np.ndarray], n: int, first: int = 0, last: int = -1) -> np.ndarray:
    """`n` frames evenly spaced over [first, last] (inclusive), concatenated left to right with a 4-px gap."""
    last = last % len(frames)
    picks = np.linspace(first, last, n).round().astype(int)
    h = frames[0].shape[0]
    gap = np.full((h, 4, 3), 255, dtype=np.uint8)
    row = []
    for i, k in enumerate(picks):
        row += [frames[k]] + ([gap] if i < n - 1 else [])
    return np.concatenate(row, axis=1)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("video", type=Path)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--frames", type=int, default=5)
    p.add_argument("--first", type=int, default=0)
    p.add_argument("--last", type=int, default=-1)
    args = p.parse_args()
    image = strip(read_frames(args.video), args.frames, args.first, args.last)
    ok, png = cv2.imencode(".png", image)
    if not ok:
        raise SystemExit(f"picture_strip: could not encode {args.out}")
    atomic_write(args.out, png.tobytes())
    print(f"picture_strip: {args.frames} frames -> {args.out}")


if __name__ == "__main__":
    main()
