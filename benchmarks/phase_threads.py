"""The update phases at 1 thread against N, side by side in one process (what `phase_threads=auto` chooses by).

    python benchmarks/phase_threads.py [--threads 2] [--batch 5120] [--disc-batch 1024] [--layers 3] [--repeats 7]

Times one DDPG update (batch 5,120) and one discriminator update on synthetic inputs of FetchPush's sizes,
alternating 1 and --threads threads round by round, so the machine's load hits both alike, and prints the
medians, their ratio, each phase's GFLOP/s (benchmarks/flops.py) and whether both counts gave the same
weights. On a machine that another process keeps busy the N-thread phases can be several times slower
than at one thread (OpenMP barriers wait for the parked thread); on an idle one N threads win.
"""

from __future__ import annotations

import argparse
import statistics

import numpy as np
import torch
from flops import disc_update_gemms, flops, policy_update_gemms
from precision import synthetic_batch, timed


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--batch", type=int, default=5120)
    ap.add_argument("--disc-batch", type=int, default=1024)
    ap.add_argument("--layers", type=int, default=3)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--per-round", type=int, default=3)
    args = ap.parse_args(argv)

    from learner.ddpg import DDPG, DDPGParams
    from learner.discriminator import Discriminator

    rng = np.random.default_rng(0)
    obs, goal, act, hidden = 25, 3, 4, 256
    tr = synthetic_batch(rng, args.batch, obs, goal, act)
    half = synthetic_batch(rng, args.disc_batch // 2, obs, goal, act)
    counts = sorted({1, args.threads})
    agents, discs = {}, {}
    for n in counts:
        torch.manual_seed(0)
        agents[n] = DDPG(obs, goal, act, 1.0, DDPGParams(layers=args.layers))
        agents[n].o_norm.update(tr.o)
        agents[n].g_norm.update(tr.g)
        discs[n] = Discriminator(obs, goal, act, 1.0, hidden, args.layers)
    phases = {
        "policy update": (lambda n: agents[n].update(tr, tr.r),
                          flops(policy_update_gemms(obs, goal, act, hidden, args.layers, args.batch))),
        "disc update": (lambda n: discs[n].update(half, half, agents[n].o_norm, agents[n].g_norm),
                        flops(disc_update_gemms(obs, goal, act, hidden, args.layers, args.disc_batch))),
    }  # fmt: skip
    times = {(p, n): [] for p in phases for n in counts}
    for _ in range(args.repeats):
        for p, (fn, _) in phases.items():
            for n in counts:
                torch.set_num_threads(n)
                times[p, n].append(timed(lambda f=fn, k=n: f(k), args.per_round))
    same = all(
        torch.equal(a, b)
        for x, y in zip(counts, counts[1:], strict=False)
        for a, b in zip(agents[x].critic.state_dict().values(), agents[y].critic.state_dict().values(), strict=True)
    )  # fmt: skip
    print(f"batch {args.batch} / disc {args.disc_batch}, {args.layers} x {hidden}, medians of {args.repeats} rounds")
    for p, (_, fl) in phases.items():
        med = {n: statistics.median(times[p, n]) for n in counts}
        cells = "  ".join(f"{n} thread{'s' if n > 1 else ''} {med[n] * 1e3:8.1f} ms ({fl / med[n] / 1e9:5.1f} GFLOP/s)"
                          for n in counts)  # fmt: skip
        ratio = f"  1 thread / {args.threads}: x{med[1] / med[counts[-1]]:.2f}" if len(counts) > 1 else ""
        print(f"{p:14s} {cells}{ratio}")
    print(f"same weights at every thread count: {same}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
