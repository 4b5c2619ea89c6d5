"""What Ray adds to a sweep: 4 smoke runs by `sagail sweep` against the same 4 by `sagail train`, one after another.

Three ways to make the same four run folders (2 algos x 2 seeds, one torch thread a run): `sagail train`
four times in a row; `sagail sweep --max-concurrent 1` (one run at a time on Ray: Ray's own cost, from
starting it to the last result); `sagail sweep` with as many at once as the cores hold. Each row gives the
wall time and the peak memory of the whole process tree (the command, and for the sweep Ray's GCS, raylet,
agents and workers), summed RSS sampled every 0.2 s: shared pages count once a process, so it is an upper
bound on what the tree takes.
Usage: python benchmarks/sweep_overhead.py [--env ShadowHandBlockRotateZ-v0] [--demos recordings/teleop-z-200]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import psutil

ROOT = Path(__file__).resolve().parents[1]
ALGOS = ("ddpg-her", "goal-sagail")
SEEDS = (0, 1)


def measure(argv_list: list[list[str]]) -> tuple[float, float]:
    """(wall seconds, peak summed RSS in MiB) of running the commands one after another."""
    env = {**os.environ, "PYTHONPATH": str(ROOT), "RAY_USAGE_STATS_ENABLED": "0"}
    peak, t0 = 0, time.perf_counter()
    for argv in argv_list:
        proc = subprocess.Popen(argv, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        root = psutil.Process(proc.pid)
        done = threading.Event()

        def sample(root=root, done=done):
            nonlocal peak
            while not done.is_set():
                try:
                    procs = [root, *root.children(recursive=True)]
                except psutil.NoSuchProcess:
                    return
                total = 0
                for p in procs:
                    try:
                        total += p.memory_info().rss
                    except psutil.Error:
                        pass
                peak = max(peak, total)
                time.sleep(0.2)

        sampler = threading.Thread(target=sample, daemon=True)
        sampler.start()
        rc = proc.wait()
        done.set()
        sampler.join()
        if rc != 0:
            raise SystemExit(f"{' '.join(argv)} failed (exit {rc})")
    return time.perf_counter() - t0, peak / 2**20


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="ShadowHandBlockRotateZ-v0")
    ap.add_argument("--demos", default=str(ROOT / "recordings" / "teleop-z-200"))
    args = ap.parse_args()
    sagail = [sys.executable, "-m", "sagail.cli"]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        train = [
            [*sagail, "train", "--algo", a, "--env", args.env, "--preset", "smoke", "--seed", str(s), "--threads", "1",
             "--quiet", "--out", f"{tmp}/train/{a}-s{s}", *(["--demos", args.demos] if a != "ddpg-her" else [])]
            for s in SEEDS for a in ALGOS
        ]  # fmt: skip
        sweep = [*sagail, "sweep", "--algos", *ALGOS, "--seeds", *map(str, SEEDS), "--env", args.env,
                 "--demos", args.demos, "--preset", "smoke", "--cpus-per-run", "1"]  # fmt: skip
        cases = [
            ("sagail train x 4, one after another", train),
            ("sagail sweep --max-concurrent 1", [[*sweep, "--max-concurrent", "1", "--out", f"{tmp}/sweep1"]]),
            (f"sagail sweep ({os.cpu_count()} cores, 1 a run)", [[*sweep, "--out", f"{tmp}/sweep"]]),
        ]
        for name, argv_list in cases:
            wall, rss = measure(argv_list)
            rows.append((name, wall, rss))
            print(f"  {name}: {wall:.1f} s, {rss:.0f} MiB", file=sys.stderr, flush=True)
    base_wall, base_rss = rows[0][1], rows[0][2]
    print(f"4 smoke runs ({', '.join(ALGOS)} x seeds {', '.join(map(str, SEEDS))}) on {args.env}, "
          f"{os.cpu_count()} cores")  # fmt: skip
    print(f"{'how':<40} {'wall s':>7} {'vs train':>9} {'peak RSS MiB':>13} {'vs train':>9}")
    for name, wall, rss in rows:
        print(f"{name:<40} {wall:>7.1f} {wall - base_wall:>+9.1f} {rss:>13.0f} {rss - base_rss:>+9.0f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
