"""Learner throughput: policy and discriminator updates/s, HER sampling cost, collection steps/s.

    python benchmarks/learner_throughput.py [--threads 2] [--env PointReach-v0] [--repeats 5]

Every figure is the median of `--repeats` timed blocks. The number to watch is the ratio of HER
sampling + relabelling + normalising a 5120 batch to one 5120 policy update: data handling should stay
under 10% of the network time, or the learner is bound by numpy, not by the networks.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch


def _median_time(fn, n_inner: int, repeats: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(n_inner):
            fn()
        times.append((time.perf_counter() - t0) / n_inner)
    return statistics.median(times)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=2, help="torch CPU threads (default 2)")
    ap.add_argument("--env", default="PointReach-v0")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--hidden", type=int, default=256)
    ap.add_argument("--layers", type=int, default=4, help="4 (paper) or 3 (authors' code)")
    ap.add_argument("--collect-episodes", type=int, default=4, help="episodes per collection block")
    ap.add_argument("--num-envs", type=int, default=4)
    ap.add_argument("--device", default="cpu")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)

    from learner.buffer import EpisodeBuffer
    from learner.ddpg import DDPG, DDPGParams
    from learner.discriminator import Discriminator
    from learner.envs import env_info, make_env
    from learner.her import sample_her
    from learner.rollout import rollout_episodes

    envs = [make_env(args.env) for _ in range(args.num_envs)]
    info = env_info(envs[0], args.env)
    rng = np.random.default_rng(0)
    dims = (info.obs_dim, info.goal_dim, info.act_dim)
    agent = DDPG(*dims, info.max_u, DDPGParams(hidden=args.hidden, layers=args.layers), args.device)

    def explore(o, ag, g):
        return agent.act(o, g, rng, 0.2, 0.3)

    # collection: one batched forward per step over num_envs instances
    def collect():
        left = args.collect_episodes
        while left > 0:
            n = min(left, len(envs))
            rollout_episodes(envs[:n], info.horizon, explore, rng.integers(0, 2**31, n), info.family.success)
            left -= n

    t_collect = _median_time(collect, 1, args.repeats)
    steps_per_s = args.collect_episodes * info.horizon / t_collect

    # a buffer of real episodes (a few collected, tiled to 200)
    real = rollout_episodes(envs, info.horizon, explore, rng.integers(0, 2**31, len(envs)), info.family.success)
    buf = EpisodeBuffer(200, info.horizon, *dims)
    reps = int(np.ceil(200 / real.n))
    tile = lambda x: np.concatenate([x] * reps)[:200]  # noqa: E731
    buf.add(tile(real.obs), tile(real.ag), tile(real.g), tile(real.u), tile(real.returns))
    agent.o_norm.update(buf.obs[:200].reshape(-1, info.obs_dim))
    agent.g_norm.update(buf.ag[:200].reshape(-1, info.goal_dim))
    for env in envs:
        env.close()

    def sample_and_normalise(b):
        tr = sample_her(buf, b, rng, info.family.reward)
        agent.o_norm.normalize(tr.o), agent.o_norm.normalize(tr.o2), agent.g_norm.normalize(tr.g)
        return tr

    results = {}
    for b in (256, 5120):
        batch = sample_her(buf, b, rng, info.family.reward)
        t_upd = _median_time(lambda batch=batch: agent.update(batch, batch.r), 3 if b > 1000 else 20, args.repeats)
        t_smp = _median_time(lambda b=b: sample_and_normalise(b), 5 if b > 1000 else 20, args.repeats)
        results[b] = (t_upd, t_smp)

    disc = Discriminator(*dims, info.max_u, args.hidden, args.layers, device=args.device)
    e, a = sample_her(buf, 256, rng, info.family.reward), sample_her(buf, 256, rng, info.family.reward)
    t_disc = _median_time(lambda: disc.update(e, a, agent.o_norm, agent.g_norm), 20, args.repeats)

    sizes = f"obs {info.obs_dim}, goal {info.goal_dim}, act {info.act_dim}, T {info.horizon}"
    print(f"env {args.env} ({sizes}); nets {args.layers} x {args.hidden}; threads {args.threads}; {args.device}")
    for b, (t_upd, _) in results.items():
        print(f"policy update  batch {b:>5}: {1 / t_upd:8.1f} updates/s  ({t_upd * 1e3:7.2f} ms)")
    print(f"discriminator  batch   512: {1 / t_disc:8.1f} updates/s  ({t_disc * 1e3:7.2f} ms)")
    for b, (t_upd, t_smp) in results.items():
        share = 100 * t_smp / t_upd
        print(f"HER sample+relabel+normalise {b:>5}: {t_smp * 1e3:7.2f} ms  = {share:5.1f}% of an update")
    print(f"collection ({args.num_envs} envs, batched policy): {steps_per_s:8.0f} env steps/s")
    ratio = results[5120][1] / results[5120][0]
    print(f"sampling/update ratio at 5120: {ratio:.3f} ({'OK' if ratio < 0.1 else 'ABOVE'} the 10% goal)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
