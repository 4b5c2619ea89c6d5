"""The floating-point bound of the learner's updates: analytic GEMM FLOPs, and sgemm of the same shapes.

    python benchmarks/flops.py [--batch 5120] [--disc-batch 512] [--layers 3] [--threads 2] [--device cpu]

An update's work is its matrix products (bias adds, ReLUs and Adam are a few % of the FLOPs and are not
counted): a Linear layer of n_in x n_out at B rows costs 2 B n_in n_out for the forward, the same for the
weight gradient and the same for the input gradient, which autograd skips for the first layer of a net
whose input needs no gradient. A DDPG update (learner/ddpg.py) is
    target:  actor' and critic' forwards
    critic:  forward, weight and input gradients (no first-layer input gradient)
    actor:   actor forward, critic forward, the critic's input gradients down to the action, the actor's
             weight and input gradients (the actor-only backward skips the critic's weight gradients)
    + DDPGfD: the Q-filter's critic forward on the demo actions; + GAIL: the discriminator's reward forward.
A discriminator update is a forward and a backward of its net over both halves of its batch.
`sgemm_seconds` times torch.mm of exactly these shapes, as many of each as an update has, in this process:
the time an update would take if it were nothing but its GEMMs at the library's rate.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass

import torch


@dataclass(frozen=True)
class Net:
    n_in: int
    n_out: int
    hidden: int
    layers: int

    @property
    def shapes(self) -> list[tuple[int, int]]:
        dims = [self.n_in, *[self.hidden] * self.layers, self.n_out]
        return list(zip(dims[:-1], dims[1:], strict=True))

    def gemms(self, rows: int, forward=1, weight_grad=0, input_grad=0, first_input_grad=False) -> list[tuple]:
        """(m, k, n) products: forward (B, in) @ (in, out), weight gradient (out, B) @ (B, in), input gradient
        (B, out) @ (out, in)."""
        out = []
        for i, (a, b) in enumerate(self.shapes):
            out += [(rows, a, b)] * forward + [(b, rows, a)] * weight_grad
            if i or first_input_grad:
                out += [(rows, b, a)] * input_grad
        return out


def nets(obs: int, goal: int, act: int, hidden: int, layers: int) -> tuple[Net, Net]:
    """The actor (o, g) -> u and the critic / discriminator (o, g, u) -> 1 of learner/networks.py."""
    return Net(obs + goal, act, hidden, layers), Net(obs + goal + act, 1, hidden, layers)


def policy_update_gemms(obs, goal, act, hidden, layers, batch, q_filter=False, gail=False) -> list[tuple]:
    actor, critic = nets(obs, goal, act, hidden, layers)
    g = actor.gemms(batch) + critic.gemms(batch)  # target nets
    g += critic.gemms(batch, weight_grad=1, input_grad=1)  # critic step
    g += actor.gemms(batch, weight_grad=1, input_grad=1)  # actor forward + its backward
    g += critic.gemms(batch, input_grad=1, first_input_grad=True)  # Q(o, g, pi) and dQ/du
    if q_filter:
        g += critic.gemms(batch)
    if gail:
        g += critic.gemms(batch)  # D(s, g, a) on the policy batch: the critic's shape
    return g


def disc_update_gemms(obs, goal, act, hidden, layers, disc_batch) -> list[tuple]:
    _, disc = nets(obs, goal, act, hidden, layers)
    half = max(1, disc_batch // 2)
    return 2 * disc.gemms(half, weight_grad=1, input_grad=1)  # expert and agent halves, one net each


def flops(gemms: list[tuple]) -> float:
    return float(sum(2 * m * k * n for m, k, n in gemms))


def sgemm_seconds(gemms: list[tuple], device: str = "cpu", repeats: int = 5) -> float:
    """Median over `repeats` of the time torch.mm takes for all of `gemms` (preallocated operands)."""
    operands = {}
    for m, k, n in set(gemms):
        operands[(m, k, n)] = (torch.randn(m, k, device=device), torch.randn(k, n, device=device),
                               torch.empty(m, n, device=device))  # fmt: skip
    sync = torch.cuda.synchronize if device.startswith("cuda") else (lambda: None)

    def once() -> float:
        sync()
        t0 = time.perf_counter()
        for shape in gemms:
            a, b, c = operands[shape]
            torch.mm(a, b, out=c)
        sync()
        return time.perf_counter() - t0

    once()  # warm-up
    times = sorted(once() for _ in range(repeats))
    return times[len(times) // 2]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=5120)
    ap.add_argument("--disc-batch", type=int, default=512)
    ap.add_argument("--hidden", type=int, default=256)
    ap.add_argument("--layers", type=int, default=3)
    ap.add_argument("--obs", type=int, default=25)
    ap.add_argument("--goal", type=int, default=3)
    ap.add_argument("--act", type=int, default=4)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--device", default="cpu")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    sizes = (args.obs, args.goal, args.act, args.hidden, args.layers)
    rows = [("DDPG update", policy_update_gemms(*sizes, args.batch)),
            ("Goal-(SA)GAIL update", policy_update_gemms(*sizes, args.batch, gail=True)),
            ("discriminator update", disc_update_gemms(*sizes, args.disc_batch))]  # fmt: skip
    print(f"{args.hidden} x {args.layers}, batch {args.batch} / {args.disc_batch}, {args.threads} threads, "
          f"{args.device}")  # fmt: skip
    for name, g in rows:
        s = sgemm_seconds(g, args.device)
        print(f"{name:22s} {flops(g) / 1e9:6.2f} GFLOP  sgemm of its shapes {s * 1e3:7.1f} ms = "
              f"{flops(g) / s / 1e9:6.1f} GFLOP/s")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
