"""The end-to-end experiment: four methods x several seeds from the shipped demo set, then `sagail compare`.

Runs are resumable: re-running the script continues every unfinished run from its checkpoint (a run that
does not fit one working session goes on in the next). Two runs go side by side, one torch thread each.

    python scripts/experiment.py --epochs 10 --seeds 0 1 2 [--out runs/experiment] [--jobs 2]

The same script runs the Gymnasium-Robotics comparison (docs/results.md, "Gymnasium-Robotics"), e.g.

    python scripts/experiment.py --env FetchPush-v4 --demos recordings/fetchpush-expert-10 --preset paper \
        --set n_cycles=10 --set anneal_epochs=65 --epochs 5 --seeds 0 1 --out runs/gymrobotics/FetchPush-v4
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # the checkout's own learner, as the `sagail train` runs it starts (cwd=ROOT) use

from learner.config import Algo  # noqa: E402

ALGOS = ("goal-sagail", "goal-gail", "ddpgfd-her", "ddpg-her")


def run_one(algo: str, seed: int, args) -> tuple[str, int, float, str]:
    """One `sagail train` run, its output appended to OUT/ALGO-sSEED.log; on failure, the log's last line."""
    run_dir = Path(args.out) / f"{algo}-s{seed}"
    cmd = [sys.executable, "-m", "sagail.cli", "train", "--algo", algo, "--env", args.env, "--preset", args.preset,
           "--epochs", str(args.epochs), "--seed", str(seed), "--out", str(run_dir), "--threads", str(args.threads),
           "--quiet"]  # fmt: skip
    for override in args.set:
        cmd += ["--set", override]
    if Algo(algo).imitation:
        cmd += ["--demos", args.demos]
    if (run_dir / "checkpoint.pt").exists():
        cmd.append("--resume")
    t = time.perf_counter()
    log_path = Path(args.out) / f"{algo}-s{seed}.log"
    with open(log_path, "a") as log:
        start = log.tell()
        rc = subprocess.call(cmd, stdout=log, stderr=subprocess.STDOUT, cwd=ROOT)
    detail = ""
    if rc != 0:
        with open(log_path, "rb") as log:
            log.seek(start)
            lines = log.read().decode(errors="replace").strip().splitlines()
        detail = f": {lines[-1].strip() if lines else 'no output'} (log: {log_path})"
    return f"{algo}-s{seed}", rc, time.perf_counter() - t, detail


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--epochs", type=int, default=10)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--preset", default="cpu")
    ap.add_argument("--env", default="ShadowHandBlockRotateZ-v0")
    ap.add_argument("--demos", default=str(ROOT / "recordings" / "teleop-z-200"))
    ap.add_argument("--out", default=str(ROOT / "runs" / "experiment"))
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--threads", type=int, default=1, help="torch threads per run (jobs x threads <= cores)")
    ap.add_argument("--algos", nargs="+", default=list(ALGOS), choices=ALGOS)
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE", help="passed to sagail train")
    args = ap.parse_args()
    Path(args.out).mkdir(parents=True, exist_ok=True)
    jobs = [(a, s) for s in args.seeds for a in args.algos]
    failed = 0
    with ThreadPoolExecutor(args.jobs) as pool:
        for name, rc, secs, detail in pool.map(lambda j: run_one(*j, args), jobs):
            print(f"{name}: {'ok' if rc == 0 else f'FAILED (exit {rc})'} in {secs:.0f} s{detail}", flush=True)
            failed += rc != 0
    runs = sorted(str(p) for p in Path(args.out).iterdir() if (p / "metrics.csv").exists())
    if not runs:
        print(f"no run in {args.out} has logged an epoch yet: nothing to compare", flush=True)
        return 1
    subprocess.call([sys.executable, "-m", "sagail.cli", "compare", *runs, "--out", str(Path(args.out) / "compare")],
                    cwd=ROOT)  # fmt: skip
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
