"""What restricting the actor's backward to the actor saves in a DDPG update, side by side in one process.

    python benchmarks/ddpg_update.py [--threads 2] [--batch 5120] [--repeats 7] [--layers 4]
        [--against full-backward|relu-copy] [--device cpu|cuda]

`DDPG.update` backpropagates the actor loss with `inputs=` the actor's parameters, so the pass through the
critic computes only the input gradients it needs and skips the critic's weight gradients (which the next
critic step would discard). This times the update as shipped against the same update with a full
backward, alternating round by round on FetchPush's sizes (obs 25, goal 3, action 4, 4 x 256), with and
without DDPGfD's BC term, prints the medians and their ratio, and checks that both give the same weights.
`--against relu-copy` instead times it against the same update with ReLUs that write a new tensor (as the nets
were; learner/networks.py now applies them in place).
"""

from __future__ import annotations

import argparse
import statistics
from contextlib import contextmanager, nullcontext

import numpy as np
import torch
from precision import add_timing_args, synthetic_batch, timed  # this folder's side-by-side harness


@contextmanager
def full_backward():
    """Every backward accumulates into all leaves, as before the restriction."""
    original = torch.Tensor.backward
    torch.Tensor.backward = lambda t, *a, inputs=None, **k: original(t, *a, **k)
    try:
        yield
    finally:
        torch.Tensor.backward = original


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_timing_args(ap, repeats=7)
    ap.add_argument("--device", default="cpu", help="cpu or cuda (each update ends in .item(), which syncs)")
    ap.add_argument("--layers", type=int, default=4)
    ap.add_argument("--against", default="full-backward", choices=("full-backward", "relu-copy"))
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)

    from learner.ddpg import DDPG, DDPGParams

    rng = np.random.default_rng(0)
    n, obs, goal, act = args.batch, 25, 3, 4
    tr, demo = synthetic_batch(rng, n, obs, goal, act), rng.random(n) < 0.5
    print(f"DDPG update, batch {n}, {args.layers} x 256, {args.threads} torch threads, {args.device}, "
          f"medians of {args.repeats} rounds")  # fmt: skip
    for bc in (False, True):
        torch.manual_seed(0)
        params = DDPGParams(bc_loss=bc, layers=args.layers)
        shipped = DDPG(obs, goal, act, 1.0, params, args.device)
        full = DDPG(obs, goal, act, 1.0, params, args.device)
        full.load_state_dict(shipped.state_dict())
        relu_copy = args.against == "relu-copy"
        if relu_copy:
            for net in (full.actor, full.critic, full.actor_target, full.critic_target):
                for m in net.modules():
                    if isinstance(m, torch.nn.ReLU):
                        m.inplace = False
        names = ("ReLU in place", "ReLU copy") if relu_copy else ("actor-only backward", "full backward")
        times = {names[0]: [], names[1]: []}
        for _ in range(args.repeats):
            for name, agent in zip(names, (shipped, full), strict=True):
                with full_backward() if agent is full and not relu_copy else nullcontext():  # the same updates
                    times[name].append(timed(lambda a=agent: a.update(tr, tr.r, demo), args.per_round))
        same = all(
            torch.equal(a, b)
            for net in ("actor", "critic")
            for a, b in zip(
                getattr(shipped, net).state_dict().values(), getattr(full, net).state_dict().values(), strict=True
            )  # fmt: skip
        )
        fast, slow = (statistics.median(v) for v in times.values())
        label = "DDPGfD (BC + Q-filter)" if bc else "DDPG"
        print(f"{label:24s} {names[0]} {fast * 1e3:7.1f} ms  {names[1]} {slow * 1e3:7.1f} ms  "
              f"x{slow / fast:.2f} faster  same weights: {same}")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
