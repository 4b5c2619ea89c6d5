"""Env steps per second of a `cpu`-preset DDPG+HER run on the hand, default physics against the earlier one.

The hand experiment's cost follows this figure: a `cpu` epoch is 40 episodes of collection, 400 policy
updates of batch 256 and 10 test episodes. Each physics trains for `--epochs` epochs from scratch in this
process (alternating, `--repeats` times), and the table gives the median env steps per wall second and
where an epoch's time goes (the trainer's own phase clocks). The earlier physics is the one the project
shipped before the servo matched MuJoCo's (10 x 4 ms substeps, servo 25/s).
Usage: python benchmarks/train_throughput.py [--epochs 3] [--repeats 2] [--threads 2]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
from pathlib import Path

import gymnasium as gym
from learnability_probe import EARLIER_PHYSICS  # beside this script

from learner.config import make_config
from learner.runs import read_metrics
from learner.trainer import train
from shadowhand_env.physics import PhysicsConfig

PHYSICS = {
    "default (4 x 10 ms, servo 10/s)": PhysicsConfig(),
    "earlier (10 x 4 ms, servo 25/s)": EARLIER_PHYSICS,
}
PHASES = ("time_collect_s", "time_policy_s", "time_eval_s")


def env_id_for(i: int, physics: PhysicsConfig) -> str:
    env_id = f"ShadowHandBlockRotateZBench{i}-v0"
    if env_id not in gym.registry:
        gym.register(env_id, entry_point="shadowhand_env.block_env:ShadowHandBlockEnv", max_episode_steps=100,
                     kwargs={"rotation_mode": "z", "physics": physics})  # fmt: skip
    return env_id


def one_run(env_id: str, epochs: int, threads: int) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        cfg = make_config("cpu", algo="ddpg-her", env_id=env_id, epochs=epochs, seed=0, out=str(Path(tmp) / "run"),
                          torch_threads=threads, progress=False)  # fmt: skip
        train(cfg)
        rows = read_metrics(cfg.out)
    wall = float(rows[-1]["wall_time_s"])
    out = {"steps_per_s": float(rows[-1]["env_steps"]) / wall}
    for phase in PHASES:
        out[phase] = sum(float(r[phase]) for r in rows) / len(rows)
    out["epoch_s"] = wall / len(rows)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--epochs", type=int, default=3)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    results: dict[str, list[dict]] = {name: [] for name in PHYSICS}
    for r in range(args.repeats):
        for i, (name, physics) in enumerate(PHYSICS.items()):
            results[name].append(one_run(env_id_for(i, physics), args.epochs, args.threads))
            print(f"repeat {r + 1}/{args.repeats} {name}: {results[name][-1]['steps_per_s']:.0f} env steps/s",
                  flush=True)  # fmt: skip
    print(f"\n{'physics':34s} {'env steps/s':>11s} {'epoch s':>8s} {'collect':>8s} {'updates':>8s} {'eval':>6s}")
    med = {n: {k: statistics.median(x[k] for x in rs) for k in rs[0]} for n, rs in results.items()}
    for name, m in med.items():
        print(f"{name:34s} {m['steps_per_s']:11.0f} {m['epoch_s']:8.1f} {m['time_collect_s']:8.1f} "
              f"{m['time_policy_s']:8.1f} {m['time_eval_s']:6.1f}")  # fmt: skip
    a, b = (med[n]["steps_per_s"] for n in PHYSICS)
    print(f"default / earlier: {a / b:.2f}x")


if __name__ == "__main__":
    main()
