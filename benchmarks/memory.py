"""Memory of the recorder: peak RSS reading a long joint-stream file for a few episodes, and RSS over a long
synthetic recording (its slope per episode, by a linear fit, should be ~0: nothing grows with the episodes
but session.json's list of attempts).

    python benchmarks/memory.py                       # a 200 MB joint-stream CSV for 2 episodes; 100 episodes
    python benchmarks/memory.py --episodes 1000       # a long synthetic recording (RSS slope per episode)
    python benchmarks/memory.py --file-mb 50 --skip-synthetic

The file part runs `sagail record` in a subprocess and reads its peak RSS (`resource.getrusage` of the
children); the synthetic part records in this process and samples RSS after every episode.
Prints one JSON object on stdout (progress on stderr).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ENV = "ShadowHandBlockRotateZ-v0"


def write_big_stream(path: Path, megabytes: float) -> int:
    """A joint-stream CSV of about `megabytes` MB (24 joints, 25 Hz, no episodes); returns its rows."""
    from shadowhand_env.block_env import rest_joint_positions
    from shadowhand_env.joints import JOINT_NAMES

    rest = rest_joint_positions()
    rng = np.random.default_rng(0)
    block = rest + rng.normal(0.0, 0.01, (1000, len(JOINT_NAMES)))
    lines = [",".join(repr(float(v)) for v in row) for row in block]  # 1,000 distinct rows, repeated
    target, rows, size = megabytes * 1e6, 0, 0
    with open(path, "w") as f:
        header = "timestamp_us," + ",".join(JOINT_NAMES) + "\n"
        f.write(header)
        size += len(header)
        while size < target:
            line = f"{rows * 40_000},{lines[rows % len(lines)]}\n"
            f.write(line)
            size += len(line)
            rows += 1
    return rows


def file_peak(megabytes: float, episodes: int, tmp: Path) -> dict:
    path = tmp / "big.csv"
    t0 = time.perf_counter()
    rows = write_big_stream(path, megabytes)
    print(f"memory: wrote {path.stat().st_size / 1e6:.0f} MB ({rows} rows) in {time.perf_counter() - t0:.0f} s",
          file=sys.stderr)  # fmt: skip
    cmd = [sys.executable, "-m", "sagail.cli", "record", "--source", "joints", "--input", str(path),
           "--out", str(tmp / "rec"), "--episodes", str(episodes), "--env", ENV]  # fmt: skip
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"memory: record failed: {proc.stderr.strip().splitlines()[-1:]}")
    peak_kb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss  # KiB on Linux
    base = subprocess.run([sys.executable, "-c", "import resource, teleop.record, shadowhand_env.block_env; "
                           "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)"],
                          capture_output=True, text=True, check=True)  # fmt: skip
    return {"file_mb": round(path.stat().st_size / 1e6, 1), "rows": rows, "episodes": episodes,
            "peak_rss_mb": round(peak_kb / 1024, 1), "imports_only_rss_mb": round(int(base.stdout) / 1024, 1),
            "wall_s": round(wall, 1)}  # fmt: skip


def rss_mb() -> float:
    """This process's resident memory now (psutil where installed, else /proc on Linux)."""
    try:
        import psutil
    except ImportError:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    return psutil.Process().memory_info().rss / 2**20


def synthetic_slope(episodes: int, generator: str, length: int, tmp: Path) -> dict:
    import teleop.record as rec_mod
    from teleop.record import RecordConfig, record

    samples: list[float] = []
    progress = rec_mod._progress

    def sample(o, session, total, steps, elapsed):
        samples.append(rss_mb())
        if len(samples) % 50 == 0:
            progress(o, session, total, steps, elapsed)

    rec_mod._progress = sample
    try:
        t0 = time.perf_counter()
        record(RecordConfig(source="synthetic", out_dir=tmp / "synth", env_id=ENV, episodes=episodes,
                            source_kwargs={"generator": generator, "seed": 0,
                                           "duration_s": episodes * length * 0.04},
                            episode_length=length, created="2025-01-01T00:00:00Z"))  # fmt: skip
        wall = time.perf_counter() - t0
    finally:
        rec_mod._progress = progress
    y = np.asarray(samples)
    x = np.arange(len(y))
    half = len(y) // 2  # the fit over the second half: past the allocator's warm-up
    slope_all = float(np.polyfit(x, y, 1)[0]) if len(y) > 1 else 0.0
    slope_late = float(np.polyfit(x[half:], y[half:], 1)[0]) if len(y) - half > 1 else 0.0
    return {"episodes": episodes, "generator": generator, "episode_length": length,
            "rss_first_mb": round(float(y[0]), 1), "rss_last_mb": round(float(y[-1]), 1),
            "rss_max_mb": round(float(y.max()), 1), "slope_kb_per_episode": round(slope_all * 1024, 2),
            "slope_second_half_kb_per_episode": round(slope_late * 1024, 2), "wall_s": round(wall, 1)}  # fmt: skip


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--file-mb", type=float, default=200.0, help="size of the generated joint-stream file")
    p.add_argument("--file-episodes", type=int, default=2, help="episodes recorded from it")
    p.add_argument("--episodes", type=int, default=100, help="episodes of the synthetic recording")
    p.add_argument("--generator", default="grasp", help="synthetic generator")
    p.add_argument("--episode-length", type=int, default=100)
    p.add_argument("--skip-file", action="store_true")
    p.add_argument("--skip-synthetic", action="store_true")
    args = p.parse_args()
    out: dict = {}
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        if not args.skip_file:
            out["file"] = file_peak(args.file_mb, args.file_episodes, tmp)
            print(f"memory: file {out['file']}", file=sys.stderr)
            (tmp / "big.csv").unlink()
        if not args.skip_synthetic:
            out["synthetic"] = synthetic_slope(args.episodes, args.generator, args.episode_length, tmp)
    out["cpu_count"] = os.cpu_count()
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
