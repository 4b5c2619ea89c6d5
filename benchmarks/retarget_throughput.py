"""Retargeting speed: the batch path in frames/s and the live path in ms/frame (medians of repeats).

    python benchmarks/retarget_throughput.py [--frames 20000] [--repeats 5] [--file REC.json.lz]

Input: a real recording tiled to --frames frames when ../shared/data/leap/ is there (or --file), else
frames of the synthetic grasp generator. Targets: batch >= 20,000 frames/s, live < 1 ms/frame.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np

from teleop.leap import HandArrays, load_recording, pack_hands
from teleop.retarget import Retargeter, retarget_batch
from teleop.sources import make_source

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data" / "leap" / "grab.json.lz"


def _frames(path: Path | None):
    if path is not None and path.exists():
        return load_recording(path, keep_raw=False).frames, path.name
    with make_source("synthetic", generator="grasp", seed=0, frames=400) as src:
        return [f for f in iter(src.read, None)], "synthetic grasp"


def _tile(a: HandArrays, n: int) -> HandArrays:
    reps = -(-n // a.n_frames)
    out = [np.concatenate([x] * reps)[:n] if isinstance(x, np.ndarray) else x for x in a]
    span = int(a.timestamp_us[-1] - a.timestamp_us[0]) + 9000
    out[1] = (a.timestamp_us[None] + span * np.arange(reps)[:, None]).ravel()[:n]
    return HandArrays(*out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=20_000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--file", type=Path, default=SHARED)
    args = ap.parse_args()
    frames, label = _frames(args.file)
    arrays = _tile(pack_hands(frames, "right"), args.frames)

    batch = []
    for _ in range(args.repeats):
        t = time.perf_counter()
        retarget_batch(arrays)
        batch.append(args.frames / (time.perf_counter() - t))
    packed = []
    for _ in range(args.repeats):
        t = time.perf_counter()
        retarget_batch(frames)
        packed.append(len(frames) / (time.perf_counter() - t))
    live = []
    for _ in range(args.repeats):
        r = Retargeter()
        t = time.perf_counter()
        for f in frames:
            r(f)
        live.append((time.perf_counter() - t) * 1e3 / len(frames))
    print(f"input: {label}, {len(frames)} frames; batch over {args.frames} tiled frames, {args.repeats} repeats")
    print(f"batch (arrays)       : {statistics.median(batch):10.0f} frames/s")
    print(f"batch (HandFrames)   : {statistics.median(packed):10.0f} frames/s  (packing included)")
    print(f"live (per frame)     : {statistics.median(live):10.3f} ms/frame")


if __name__ == "__main__":
    main()
