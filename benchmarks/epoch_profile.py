"""Wall time of one training epoch per method, and where it goes, at a given preset (default: the paper's).

    python benchmarks/epoch_profile.py --env FetchPush-v4 --demos recordings/fetchpush-expert-10 \
        [--preset paper] [--cycles 3] [--threads 2] [--precision fp32|bf16] [--env-workers 0|2]
        [--algos ddpg-her goal-sagail ...]

Each method trains for `--cycles` cycles of its preset (one short epoch, with the preset's evaluation), so
a paper epoch of 50 cycles is extrapolated as 50 x the median cycle plus the measured evaluation. The
phases are the trainer's own clocks (metrics.csv time_*_s); inside them, wrappers time the calls that
could dominate: env.step and the exploring actor's forward in collection, HER sampling, the
discriminator's reward on the policy batch, and the DDPG gradient step in the policy updates.
Runs go one after another in this process, so the figures compare side by side on one noisy machine.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import torch

from learner.config import ALGOS, PRECISIONS


class _Timers:
    """Wraps attributes of modules/classes to accumulate their wall time by name."""

    def __init__(self):
        self.seconds: dict[str, float] = defaultdict(float)
        self.calls: dict[str, int] = defaultdict(int)
        self.eval_seconds: dict[str, float] = defaultdict(float)  # the part spent inside the evaluation
        self._undo = []

    def wrap(self, owner, attr: str, name: str) -> None:
        original = getattr(owner, attr)

        def timed(*args, **kwargs):
            t0 = time.perf_counter()
            try:
                return original(*args, **kwargs)
            finally:
                self.seconds[name] += time.perf_counter() - t0
                self.calls[name] += 1

        setattr(owner, attr, timed)
        self._undo.append((owner, attr, original))

    def wrap_eval(self, owner, attr: str) -> None:
        """The evaluation runs once an epoch, not once a cycle: keep its share apart for extrapolating."""
        original = getattr(owner, attr)

        def timed(*args, **kwargs):
            before = dict(self.seconds)
            try:
                return original(*args, **kwargs)
            finally:
                for k, v in self.seconds.items():
                    self.eval_seconds[k] += v - before.get(k, 0.0)

        setattr(owner, attr, timed)
        self._undo.append((owner, attr, original))

    def reset(self) -> None:
        self.seconds.clear()
        self.calls.clear()
        self.eval_seconds.clear()

    def restore(self) -> None:
        for owner, attr, original in reversed(self._undo):
            setattr(owner, attr, original)


def profile_algo(algo: str, args, timers: _Timers) -> dict:
    from learner.config import Algo, make_config
    from learner.runs import PHASE_COLUMNS
    from learner.trainer import Trainer

    with tempfile.TemporaryDirectory() as tmp:
        overrides = dict(algo=algo, env_id=args.env, out=str(Path(tmp) / algo), seed=0, epochs=1,
                         n_cycles=args.cycles, torch_threads=args.threads, precision=args.precision,
                         env_workers=args.env_workers, progress=False)  # fmt: skip
        if Algo(algo).imitation:
            overrides["demos"] = args.demos
        cfg = make_config(args.preset, **overrides)
        full_cycles = make_config(args.preset).n_cycles
        trainer = Trainer(cfg)
        for env in trainer.envs if not args.env_workers else ():  # workers' steps are not timed here
            timers.wrap(env, "step", "collect/env.step")  # instance attributes shadow the wrapper chain's step
        timers.reset()
        trainer.run()
        row = trainer.metrics[-1]
    cycle = {c: float(row[c]) / args.cycles for c in PHASE_COLUMNS if c != "time_eval_s"}
    per_epoch = sum(cycle.values()) * full_cycles + float(row["time_eval_s"])
    ev = timers.eval_seconds
    detail = {k: (v - ev.get(k, 0.0)) / args.cycles * full_cycles + ev.get(k, 0.0) for k, v in timers.seconds.items()}
    return {"algo": algo, "cycle": cycle, "eval": float(row["time_eval_s"]), "epoch_s": per_epoch,
            "detail": detail, "full_cycles": full_cycles}  # fmt: skip


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="FetchPush-v4")
    ap.add_argument("--demos", default="recordings/fetchpush-expert-10")
    ap.add_argument("--preset", default="paper")
    ap.add_argument("--cycles", type=int, default=3, help="cycles timed per method")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--precision", default="fp32", choices=PRECISIONS, help="the networks' (learner.networks)")
    ap.add_argument("--env-workers", type=int, default=0, help="collect in this many worker processes")
    ap.add_argument("--algos", nargs="+", default=list(ALGOS), choices=ALGOS)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)

    from learner import ddpg, discriminator, rollout, trainer

    timers = _Timers()
    # wrapped where they are looked up: trainer.py imported sample_her into its namespace
    timers.wrap(trainer, "sample_her", "policy+disc/her_sample")
    timers.wrap(rollout, "rollout_episodes", "collect/total")
    timers.wrap(ddpg.DDPG, "act", "collect/actor")
    timers.wrap(ddpg.DDPG, "update", "policy/ddpg_step")
    timers.wrap(discriminator.Discriminator, "prob_expert", "policy/gail_reward")
    timers.wrap(discriminator.Discriminator, "update", "disc/step")
    timers.wrap_eval(trainer.Trainer, "evaluate")
    results = []
    try:
        for algo in args.algos:
            print(f"profiling {algo} ({args.cycles} cycles of {args.preset}) ...", file=sys.stderr, flush=True)
            results.append(profile_algo(algo, args, timers))
    finally:
        timers.restore()

    n = results[0]["full_cycles"]
    print(f"\n{args.env}, preset {args.preset} ({n} cycles an epoch), {args.threads} torch threads, {args.precision}; "
          f"seconds per epoch, extrapolated from {args.cycles} cycles")  # fmt: skip
    cols = ("time_collect_s", "time_store_s", "time_disc_s", "time_policy_s")
    print(f"{'method':<12} {'epoch':>8} {'collect':>8} {'store':>7} {'disc':>7} {'policy':>8} {'eval':>6}")
    for r in results:
        parts = [r["cycle"][c] * n for c in cols]
        cells = " ".join(f"{p:{w}.1f}" for p, w in zip(parts, (8, 7, 7, 8), strict=True))
        print(f"{r['algo']:<12} {r['epoch_s']:8.0f} {cells} {r['eval']:6.1f}")
    print("\ninside the phases (seconds per epoch; collect/* includes the evaluation):")
    names = sorted({k for r in results for k in r["detail"]})
    print(f"{'':<24}" + "".join(f"{r['algo']:>13}" for r in results))
    for name in names:
        print(f"{name:<24}" + "".join(f"{r['detail'].get(name, 0.0):13.1f}" for r in results))
    med = statistics.median(r["epoch_s"] for r in results)
    print(f"\nmedian epoch over methods: {med:.0f} s = {med / 60:.1f} min")
    return 0


if __name__ == "__main__":
    sys.exit(main())
