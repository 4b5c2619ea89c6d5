"""Wall time of one training epoch per method, and where it goes, at a given preset (default: the paper's).

    python benchmarks/epoch_profile.py --env FetchPush-v4 --demos recordings/fetchpush-expert-10 \
        [--preset paper] [--cycles 3] [--threads 2] [--precision fp32|bf16] [--env-workers auto|0|2]
        [--phase-threads auto|fixed] [--device cpu|cuda] [--set layers=3 disc_batch_size=1024]
        [--algos ddpg-her goal-sagail ...]

Each method trains for `--cycles` cycles of its preset (one short epoch, with the preset's evaluation), so
a paper epoch of 50 cycles is extrapolated as 50 x the median cycle plus the measured evaluation. The
phases are the trainer's own clocks (metrics.csv time_*_s); inside them, wrappers time the calls that
could dominate: env.step and the exploring actor's forward in collection, HER sampling, the
discriminator's reward on the policy batch, and the DDPG gradient step in the policy updates.
Runs go one after another in this process, so the figures compare side by side on one noisy machine.

Beside the measured update times it prints their floating-point bound (benchmarks/flops.py): the analytic
GEMM FLOPs of one policy update and one discriminator update at the run's sizes, the GFLOP/s the measured
time makes of them, and the GFLOP/s of torch.mm on exactly those shapes timed in this process, at the run's
threads and at one; and the thread count each phase settled on (`phase_threads`, learner/cores.py).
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
from flops import disc_update_gemms, flops, policy_update_gemms, sgemm_seconds  # this folder's FLOP model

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
    from learner.config import Algo, make_config, parse_override
    from learner.runs import PHASE_COLUMNS
    from learner.trainer import Trainer

    with tempfile.TemporaryDirectory() as tmp:
        overrides = dict(algo=algo, env_id=args.env, out=str(Path(tmp) / algo), seed=0, epochs=1,
                         n_cycles=args.cycles, torch_threads=args.threads, precision=args.precision,
                         env_workers=args.env_workers if args.env_workers == "auto" else int(args.env_workers),
                         phase_threads=args.phase_threads, device=args.device, progress=False)  # fmt: skip
        overrides.update(parse_override(s) for s in args.set)
        if Algo(algo).imitation:
            overrides["demos"] = args.demos
        cfg = make_config(args.preset, **overrides)
        full_cycles = make_config(args.preset).n_cycles
        trainer = Trainer(cfg)
        local = getattr(trainer.envs, "local", None if trainer.env_workers else trainer.envs)  # AdaptiveEnvs: both
        for env in local or ():  # workers' steps are not timed here
            timers.wrap(env, "step", "collect/env.step")  # instance attributes shadow the wrapper chain's step
        timers.reset()
        trainer.run()
        row = trainer.metrics[-1]
        bound = _bound(trainer, args)
    cycle = {c: float(row[c]) / args.cycles for c in PHASE_COLUMNS if c != "time_eval_s"}
    per_epoch = sum(cycle.values()) * full_cycles + float(row["time_eval_s"])
    ev = timers.eval_seconds
    detail = {k: (v - ev.get(k, 0.0)) / args.cycles * full_cycles + ev.get(k, 0.0) for k, v in timers.seconds.items()}
    return {"algo": algo, "cycle": cycle, "eval": float(row["time_eval_s"]), "epoch_s": per_epoch,
            "detail": detail, "full_cycles": full_cycles, "bound": bound, "env_workers": trainer.env_workers,
            "chose": dict(getattr(trainer.envs, "chose", {})),
            "phase_threads": dict(trainer.threads.best),
            "per_call": {k: v / max(1, timers.calls[k]) for k, v in timers.seconds.items()}}  # fmt: skip


def _bound(trainer, args) -> dict:
    """GFLOP of one policy / discriminator update at the run's sizes, and sgemm's seconds for their shapes."""
    cfg, info = trainer.cfg, trainer.info
    sizes = (info.obs_dim, info.goal_dim, info.act_dim, cfg.hidden, cfg.layers)
    q_filter = trainer.agent.p.bc_loss
    out = {"policy": policy_update_gemms(*sizes, cfg.batch_size, q_filter=q_filter, gail=trainer.gail)}
    if trainer.gail:
        out["disc"] = disc_update_gemms(*sizes, cfg.disc_batch_size)
    threads = sorted({args.threads, 1})
    result = {}
    for name, gemms in out.items():
        result[name] = {"gflop": flops(gemms) / 1e9}
        for t in threads:
            torch.set_num_threads(t)
            result[name][f"sgemm_s_{t}"] = sgemm_seconds(gemms, trainer.device)
    torch.set_num_threads(args.threads)
    return result


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="FetchPush-v4")
    ap.add_argument("--demos", default="recordings/fetchpush-expert-10")
    ap.add_argument("--preset", default="paper")
    ap.add_argument("--cycles", type=int, default=3, help="cycles timed per method")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--precision", default="fp32", choices=PRECISIONS, help="the networks' (learner.networks)")
    ap.add_argument("--env-workers", default="auto", help="collect in this many worker processes (auto: learner.cores)")
    ap.add_argument("--phase-threads", default="auto", choices=("auto", "fixed"), help="learner.cores")
    ap.add_argument("--device", default="cpu", choices=("cpu", "cuda", "auto"))
    ap.add_argument("--set", nargs="*", default=[], metavar="FIELD=VALUE", help="any other setting (e.g. layers=3)")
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
    print("\nfloating-point bound of the updates (GEMM FLOPs only; sgemm: torch.mm of the same shapes, this process):")
    print(f"{'method':<12} {'update':<7} {'GFLOP':>6} {'measured':>9} {'GFLOP/s':>8} "
          + "".join(f"{f'sgemm {t}t':>10} {'GFLOP/s':>8}" for t in sorted({args.threads, 1}))
          + "  phase threads  env workers")  # fmt: skip
    for r in results:
        for name, key in (("policy", ("policy/ddpg_step", "policy/gail_reward")), ("disc", ("disc/step",))):
            if name not in r["bound"]:
                continue
            b = r["bound"][name]
            measured = sum(r["per_call"].get(k, 0.0) for k in key)
            sg = "".join(f"{b[f'sgemm_s_{t}'] * 1e3:8.1f}ms {b['gflop'] / b[f'sgemm_s_{t}']:8.1f}"
                         for t in sorted({args.threads, 1}))  # fmt: skip
            print(f"{r['algo']:<12} {name:<7} {b['gflop']:6.2f} {measured * 1e3:7.1f}ms {b['gflop'] / measured:8.1f} "
                  f"{sg}  {r['phase_threads'].get(name, '-')!s:>13}  {r['env_workers']:>11}")  # fmt: skip
    for r in results:
        if r["chose"]:
            print(f"{r['algo']}: episode batches run in process / in the workers (AdaptiveEnvs): "
                  f"{r['chose']['local']} / {r['chose']['pool']}")  # fmt: skip
    med = statistics.median(r["epoch_s"] for r in results)
    print(f"\nmedian epoch over methods: {med:.0f} s = {med / 60:.1f} min")
    return 0


if __name__ == "__main__":
    sys.exit(main())
