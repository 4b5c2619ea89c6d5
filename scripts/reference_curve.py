"""DDPG+HER against the published single-process curve (the authors' earlier HER plots): our run's test
success per paper epoch beside the published points, as a figure and a table.

    python scripts/reference_curve.py runs/gymrobotics/FetchPush-v4/ddpg-her-s0 \
        --out docs/results/fetchpush-ddpg-her-reference.png [--floor-episodes 200]

It also measures the task's floor: the success of a policy that never moves (zero actions) over
`--floor-episodes` seeded episodes. On FetchPush some goals start within the threshold of the object, so
a learner at that level has learned nothing yet.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

# (epoch, success) read off the authors' earlier published single-process curves, 50 x 40 episodes an epoch
PUBLISHED = {
    "FetchPush-v4": [(10, 0.71), (12.5, 0.92)],
    "FetchPickAndPlace-v4": [(32, 0.9)],
    "HandManipulateBlockRotateXYZ-v1": [(20, 0.27), (30, 0.62), (40, 0.78)],
    "HandManipulateEggRotate-v1": [(21, 0.9)],
}


def zero_action_success(env_id: str, episodes: int) -> float:
    import numpy as np

    from learner.envs import make_env

    env, hits = make_env(env_id), []
    try:
        for seed in range(episodes):
            env.reset(seed=seed)
            zero = np.zeros(env.action_space.shape)
            for _ in range(env.spec.max_episode_steps):
                *_, info = env.step(zero)
            hits.append(bool(info["is_success"]))
    finally:
        env.close()
    return float(np.mean(hits))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir")
    ap.add_argument("--out", required=True, help="PNG path")
    ap.add_argument("--floor-episodes", type=int, default=200, help="episodes for the zero-action floor (0: skip)")
    args = ap.parse_args(argv)

    from learner.plots import save_figure
    from learner.runs import read_config, read_metrics

    cfg, rows = read_config(args.run_dir), read_metrics(args.run_dir)
    steps_per_paper_epoch = 50 * 40 * (int(rows[0]["env_steps"]) // (cfg.n_cycles * cfg.episodes_per_cycle))
    epochs = [int(r["env_steps"]) / steps_per_paper_epoch for r in rows]
    success = [float(r["success_rate"]) for r in rows]
    published = PUBLISHED.get(cfg.env_id, [])
    floor = zero_action_success(cfg.env_id, args.floor_episodes) if args.floor_episodes else None

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 3.4), dpi=110)
    label = f"this learner, seed {cfg.seed} ({cfg.preset} preset, {cfg.precision})"
    ax.plot(epochs, success, marker="o", ms=3, label=label)
    if published:
        ax.plot(*zip(*published, strict=True), "s", color="k", label="published single-process DDPG+HER")
    if floor is not None:
        ax.axhline(floor, ls="--", color="gray", lw=1, label=f"zero actions ({floor:.3f})")
    ax.set(xlabel="paper epoch (50 cycles x 40 episodes)", ylabel="test success rate", ylim=(-0.02, 1.02),
           title=f"DDPG+HER on {cfg.env_id}")  # fmt: skip
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    save_figure(fig, out)

    print(f"{'paper epoch':>11} {'env steps':>10} {'success':>8} {'wall s':>8}")
    for e, r in zip(epochs, rows, strict=True):
        print(f"{e:11.1f} {int(r['env_steps']):10d} {float(r['success_rate']):8.2f} {float(r['epoch_time_s']):8.0f}")
    for e, s in published:
        print(f"published: {s:.2f} at epoch {e}")
    if floor is not None:
        print(f"zero-action success over {args.floor_episodes} seeded episodes: {floor:.3f}")
    print(f"figure: {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
