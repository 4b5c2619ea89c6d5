"""Control steps per second with random actions, resets included (100-step episodes).

Measures this project's env in one process and in two worker processes (aggregate), and — when the
`gymrobotics` extra is installed — Gymnasium-Robotics' MuJoCo HandManipulateBlockRotateZ-v1 in the same
run, printed as ratios. Each figure is the median of --repeats runs.
Usage: python benchmarks/env_throughput.py [--episodes 5] [--repeats 3]
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import statistics
import time

import gymnasium as gym
import numpy as np


def run(env_id: str, episodes: int, seed: int = 0) -> float:
    """Steps/s of the reset + step loop; making the env (URDF or XML load) is not timed."""
    if env_id.startswith("ShadowHand"):
        import shadowhand_env  # noqa: F401
    else:
        import gymnasium_robotics

        gym.register_envs(gymnasium_robotics)
    env = gym.make(env_id).unwrapped
    env.action_space.seed(seed)
    env.reset(seed=seed)
    t = time.perf_counter()
    steps = 0
    for ep in range(episodes):
        env.reset(seed=seed + ep)
        for _ in range(100):
            env.step(env.action_space.sample())
            steps += 1
    rate = steps / (time.perf_counter() - t)
    env.close()
    return rate


def _worker(args) -> tuple[int, float]:
    env_id, episodes, seed = args
    rate = run(env_id, episodes, seed)
    return episodes * 100, episodes * 100 / rate


def run_parallel(env_id: str, episodes: int, workers: int) -> float:
    """Aggregate steps/s of `workers` processes stepping at once: all their steps over the longest worker's
    loop time (the same loop `run` times, so the ratio to one process is like for like)."""
    ctx = mp.get_context("spawn")
    with ctx.Pool(workers) as pool:
        pool.map(_worker, [(env_id, 1, s) for s in range(workers)])  # warm-up: imports
        results = pool.map(_worker, [(env_id, episodes, 100 + s) for s in range(workers)])
    return sum(n for n, _ in results) / max(t for _, t in results)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=5)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    ours = "ShadowHandBlockRotateZ-v0"
    one, two, mj = [], [], []
    try:
        import gymnasium_robotics  # noqa: F401

        have_mujoco = True
    except ImportError:
        have_mujoco = False
    run(ours, 1)  # warm-up
    for r in range(args.repeats):
        one.append(run(ours, args.episodes, seed=r))
        two.append(run_parallel(ours, args.episodes, 2))
        if have_mujoco:
            mj.append(run("HandManipulateBlockRotateZ-v1", args.episodes, seed=r))
        print(f"repeat {r + 1}/{args.repeats}: ours {one[-1]:.0f}/s, 2 workers {two[-1]:.0f}/s"
              + (f", MuJoCo {mj[-1]:.0f}/s" if mj else ""), flush=True)  # fmt: skip
    m1, m2 = statistics.median(one), statistics.median(two)
    print(f"\n{ours}: {m1:.0f} steps/s in one process; {m2:.0f} steps/s with 2 workers ({m2 / m1:.2f}x)")
    if mj:
        mm = statistics.median(mj)
        print(f"MuJoCo HandManipulateBlockRotateZ-v1: {mm:.0f} steps/s; ours / MuJoCo = {m1 / mm:.2f}x")
    else:
        print("MuJoCo comparison skipped: install the extra with  pip install -e '.[gymrobotics]'")
    print("per-run figures:", np.round(one).tolist(), np.round(two).tolist(), np.round(mj).tolist())


if __name__ == "__main__":
    main()
