"""How much of a DDPGfD+HER run's Q-filter is decided by bf16 rounding rather than by its critic.

    python benchmarks/qfilter_precision.py RUN_DIR [--batches 5] [--seed 0] [--threads 1]

RUN_DIR is a `sagail train --algo ddpgfd-her` run folder with its checkpoint. From the run's own expert
buffer it draws demo batches as training does (HER relabelling, 5,120 a batch), takes the policy's action
under the run's precision, and makes the filter's comparison Q(s, a_demo) > Q(s, pi(s)) twice with the
same critic weights: under bf16 autocast (what a bf16 run trains with, unless it sets
`q_filter_precision=fp32`) and in fp32. It prints both pass rates, the share of samples on which the two
disagree, and the median |Q(s, a_demo) - Q(s, pi(s))| in fp32: when that gap is below bf16's rounding of the
hidden activations, the bf16 filter is close to a coin flip.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
from pathlib import Path

import numpy as np
import torch

from learner.config import Algo
from learner.ddpg import q_filter_mask
from learner.her import sample_her
from learner.networks import run_in
from learner.runs import read_config
from learner.trainer import Trainer


def filter_decisions(agent, batch, precision: str) -> tuple[torch.Tensor, torch.Tensor]:
    """The Q-filter's pass mask and |Q_demo - Q_pi| with the critic run in `precision` (weights unchanged)."""
    o, g = agent.norm_og(batch.o, batch.g)
    u = torch.as_tensor(batch.u, dtype=torch.float32, device=agent.device)
    with torch.no_grad(), run_in(agent.critic, precision):
        pi = agent.actor(o, g)
        q_demo, q_pi = agent.critic(o, g, u), agent.critic(o, g, pi)
    every_demo = torch.ones_like(q_demo, dtype=torch.bool)
    return q_filter_mask(q_demo, q_pi, every_demo), (q_demo - q_pi).abs()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir", type=Path)
    ap.add_argument("--batches", type=int, default=5)
    ap.add_argument("--batch", type=int, default=5120)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    try:
        cfg = read_config(args.run_dir)
        if cfg.algorithm is not Algo.DDPGFD_HER:
            raise ValueError(f"{args.run_dir}: a {cfg.algo} run; the Q-filter is DDPGfD+HER's")
        cfg = dataclasses.replace(cfg, torch_threads=args.threads)  # the Trainer sets torch's threads from it
        trainer = Trainer(cfg, resume=True)
    except (OSError, ValueError) as e:  # CheckpointError is a ValueError
        raise SystemExit(f"qfilter_precision: {e}") from None
    try:
        rng = np.random.default_rng(args.seed)
        rows = []
        for _ in range(args.batches):
            batch = sample_her(trainer.R_E, args.batch, rng, trainer.family.reward, trainer.p_future)
            bf16, _ = filter_decisions(trainer.agent, batch, "bf16")
            fp32, gap = filter_decisions(trainer.agent, batch, "fp32")
            rows.append((bf16.float().mean().item(), fp32.float().mean().item(),
                         (bf16 != fp32).float().mean().item(), gap.median().item()))  # fmt: skip
    finally:
        trainer.close()
    med = [statistics.median(col) for col in zip(*rows, strict=True)]
    trained = f"{cfg.precision}, its filter in {cfg.q_filter_precision or cfg.precision}"
    print(f"{args.run_dir} (trained in {trained}, {args.batches} demo batches of {args.batch}): "
          f"pass bf16 {med[0]:.3f}, pass fp32 {med[1]:.3f}, disagree {med[2]:.3f}, "
          f"median |Q_demo - Q_pi| in fp32 {med[3]:.2e}")  # fmt: skip


if __name__ == "__main__":
    main()
