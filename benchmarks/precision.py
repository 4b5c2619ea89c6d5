"""fp32 against bf16 mixed precision for the learner's updates, side by side in one process.

    python benchmarks/precision.py [--threads 2] [--batch 5120] [--layers 4] [--repeats 5]

Times one DDPG update (critic + actor step) and one discriminator update on synthetic normalised inputs
of FetchPush's sizes (obs 25, goal 3, action 4; `--obs/--goal/--act` for others), alternating the two
precisions round by round so machine noise hits both alike; prints the medians and their ratio. It also
reports how far bf16's Q values are from fp32's for the same weights (the price of the speed), and what
DDPGfD's update in bf16 pays for making its Q-filter's comparison in fp32 (`q_filter_precision`). Whether a
run learns as well in bf16 is a training question: compare a run with `--set precision=bf16` against its
fp32 twin (docs/results.md).
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch


def timed(fn, n: int) -> float:
    """Seconds a call, over n calls after one warm-up call."""
    fn()  # warm-up (oneDNN picks its kernels on the first call)
    t = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t) / n


def add_timing_args(ap: argparse.ArgumentParser, repeats: int) -> None:
    """The flags of the side-by-side update benchmarks (this one and ddpg_update.py)."""
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--batch", type=int, default=5120)
    ap.add_argument("--repeats", type=int, default=repeats, help="alternating rounds; medians over them")
    ap.add_argument("--per-round", type=int, default=5, help="updates timed in a round")


def synthetic_batch(rng: np.random.Generator, size: int, obs: int, goal: int, act: int):
    """Random transitions of a task's sizes: an update's time does not depend on the values."""
    from learner.her import Transitions

    o, o2 = rng.standard_normal((size, obs)), rng.standard_normal((size, obs))
    g, ag = rng.standard_normal((size, goal)), rng.standard_normal((size, goal))
    u, r = rng.uniform(-1, 1, (size, act)), -(rng.random(size) < 0.8).astype(np.float64)
    return Transitions(o=o, o2=o2, ag=ag, ag2=ag, g=g, u=u, r=r)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_timing_args(ap, repeats=5)
    ap.add_argument("--disc-batch", type=int, default=512)
    ap.add_argument("--hidden", type=int, default=256)
    ap.add_argument("--layers", type=int, default=4)
    ap.add_argument("--obs", type=int, default=25)
    ap.add_argument("--goal", type=int, default=3)
    ap.add_argument("--act", type=int, default=4)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)

    from learner.ddpg import DDPG, DDPGParams
    from learner.discriminator import Discriminator

    rng = np.random.default_rng(0)
    n, d = args.batch, (args.obs, args.goal, args.act)
    tr, de, da = (synthetic_batch(rng, size, *d) for size in (n, args.disc_batch // 2, args.disc_batch // 2))
    agents, discs = {}, {}
    for prec in ("fp32", "bf16"):
        torch.manual_seed(0)
        agents[prec] = DDPG(*d, 1.0, DDPGParams(hidden=args.hidden, layers=args.layers, precision=prec))
        discs[prec] = Discriminator(*d, 1.0, args.hidden, args.layers, precision=prec)

    # DDPGfD in bf16, its Q-filter's comparison in bf16 (as trained) or recomputed in fp32 (q_filter_precision)
    demo = rng.random(n) < 0.5
    fd = {}
    for filt in ("bf16", "fp32"):
        torch.manual_seed(0)
        fd[filt] = DDPG(*d, 1.0, DDPGParams(hidden=args.hidden, layers=args.layers, precision="bf16", bc_loss=True,
                                            q_filter_precision=filt))  # fmt: skip

    times: dict[tuple[str, str], list[float]] = {}
    for _ in range(args.repeats):
        for filt, a in fd.items():
            times.setdefault(("ddpgfd", filt), []).append(timed(lambda a=a: a.update(tr, tr.r, demo), args.per_round))
        for prec in ("fp32", "bf16"):
            a, disc = agents[prec], discs[prec]
            times.setdefault(("ddpg", prec), []).append(timed(lambda a=a: a.update(tr, tr.r), args.per_round))
            times.setdefault(("disc", prec), []).append(
                timed(lambda a=a, disc=disc: disc.update(de, da, a.o_norm, a.g_norm), args.per_round)
            )
            times.setdefault(("reward", prec), []).append(
                timed(lambda a=a, disc=disc: disc.prob_expert(tr, a.o_norm, a.g_norm), args.per_round)
            )

    print(f"nets {args.layers} x {args.hidden}; obs {args.obs} goal {args.goal} act {args.act}; "
          f"threads {args.threads}; {args.repeats} rounds of {args.per_round}")  # fmt: skip
    labels = {"ddpg": f"DDPG update, batch {n}", "disc": f"D update, batch {args.disc_batch}",
              "reward": f"D reward, batch {n}"}  # fmt: skip
    for key, label in labels.items():
        f32, b16 = (statistics.median(times[(key, p)]) for p in ("fp32", "bf16"))
        print(f"{label:<28} fp32 {f32 * 1e3:8.2f} ms   bf16 {b16 * 1e3:8.2f} ms   x{f32 / b16:5.2f}")
    b16, f32 = (statistics.median(times[("ddpgfd", p)]) for p in ("bf16", "fp32"))
    print(f"{'DDPGfD update, bf16 nets':<28} Q-filter bf16 {b16 * 1e3:8.2f} ms   Q-filter fp32 {f32 * 1e3:8.2f} ms   "
          f"x{f32 / b16:5.2f} slower")  # fmt: skip

    # the same weights in both precisions: how far apart are the Q values?
    fp32, bf16 = agents["fp32"].critic, DDPG(*d, 1.0, DDPGParams(hidden=args.hidden, layers=args.layers,
                                                               precision="bf16")).critic  # fmt: skip
    bf16.load_state_dict(fp32.state_dict())
    x = [torch.as_tensor(v, dtype=torch.float32) for v in (tr.o, tr.g, tr.u)]
    with torch.no_grad():
        q32, q16 = fp32(*x), bf16(*x)
    rel = (q16 - q32).abs().median() / q32.abs().median()
    print(f"Q(s, g, a), same weights: median |bf16 - fp32| / median |fp32| = {float(rel):.4f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
