"""`sagail demo`: the whole pipeline once, on embedded defaults, in a few minutes on 2 cores.

1. record demos from the synthetic teleoperator (Leap frames -> retargeter -> env -> hold filter -> MCAP);
2. record again from the shipped Leap-format session file (the same episodes come back);
3. replay a kept demo to a rerun .rrd and re-simulate it (zero deviation expected);
4. analyse the shipped demo set (goal-distance density, time at the goal);
5. train a short Goal-SAGAIL run from the shipped set, and print where every output is.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from sagail.errors import UserError

ROOT = Path(__file__).resolve().parents[1]
SHIPPED_SET = ROOT / "recordings" / "teleop-z-200"
LEAP_SESSION = ROOT / "recordings" / "leap" / "teleop-session.json.lz"
LEAP_SEED, LEAP_EPISODES = 8, 4  # the seed and length the session file was made with
ENV_ID = "ShadowHandBlockRotateZ-v0"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default="sagail-demo", metavar="DIR", help="where everything goes (default ./sagail-demo)")
    p.add_argument("--episodes", type=int, default=6, metavar="N", help="teleoperator attempts to record (default 6)")
    p.add_argument("--epochs", type=int, default=3, metavar="N", help="training epochs of the cpu preset (default 3)")
    p.add_argument("--seed", type=int, default=0, help="seed of the recording and the training (default 0)")
    p.add_argument("--demos", default=str(SHIPPED_SET), metavar="DIR", help="demo set to analyse and train from")


def _step(i: int, n: int, text: str) -> float:
    print(f"\n[{i}/{n}] {text}", file=sys.stderr, flush=True)
    return time.perf_counter()


def run(args: argparse.Namespace) -> int:
    from teleop.analyze import analyze
    from teleop.mcap_io import load_episodes
    from teleop.record import RecordConfig, record
    from teleop.replay import replay, resimulate
    from teleop.session import SESSION_FILE

    out = Path(args.out)
    demos = Path(args.demos)
    if not demos.is_dir():
        raise UserError(f"demo set {demos} not found (the shipped set lives in recordings/)")
    out.mkdir(parents=True, exist_ok=True)
    t_all = time.perf_counter()
    n, outputs = 5, {}

    t = _step(1, n, f"recording {args.episodes} attempts from the synthetic teleoperator (Leap frames)")
    teleop_dir = out / "teleop"
    res = record(RecordConfig(
        source="synthetic", out_dir=teleop_dir, env_id=ENV_ID, episodes=args.episodes, seed=args.seed,
        source_kwargs={"generator": "teleoperator", "seed": args.seed, "duration_s": args.episodes * 4.0,
                       "options": {"env_id": ENV_ID}},
        resume=(teleop_dir / SESSION_FILE).exists(),
    ))  # fmt: skip
    print(f"      kept {res.kept} of {res.attempted} ({time.perf_counter() - t:.0f} s)", file=sys.stderr)
    outputs["teleoperator demos"] = teleop_dir

    t = _step(2, n, f"recording from the shipped Leap session {LEAP_SESSION.name}")
    leap_dir = out / "leap"
    res_leap = record(RecordConfig(
        source="leap-replay", out_dir=leap_dir, env_id=ENV_ID, episodes=LEAP_EPISODES, seed=LEAP_SEED,
        source_kwargs={"path": str(LEAP_SESSION)}, resume=(leap_dir / SESSION_FILE).exists(),
    ))  # fmt: skip
    print(f"      kept {res_leap.kept} of {res_leap.attempted} ({time.perf_counter() - t:.0f} s)", file=sys.stderr)
    outputs["Leap-session demos"] = leap_dir

    t = _step(3, n, "replaying a demo to rerun and re-simulating it")
    kept = sorted(leap_dir.glob("*.mcap")) + sorted(teleop_dir.glob("*.mcap")) or sorted(demos.glob("*.mcap"))
    rrd = out / "replay.rrd"
    replay(kept[0], save=rrd)
    dev = resimulate(load_episodes([kept[0]]).episodes[0]).max_deviation
    print(f"      {kept[0].name} -> {rrd}; re-simulation deviation {dev:g} ({time.perf_counter() - t:.1f} s)",
          file=sys.stderr)  # fmt: skip
    outputs["rerun recording (open with `rerun`)"] = rrd

    t = _step(4, n, f"analysing the demo set {demos}")
    summary = analyze([demos], out / "analysis")
    print(f"      {summary['episodes']} episodes, time at goal {summary['mean_time_at_goal_fraction']:.0%} "
          f"({time.perf_counter() - t:.1f} s)", file=sys.stderr)  # fmt: skip
    outputs["analysis (summary.json, distribution.png)"] = out / "analysis"

    t = _step(5, n, f"training Goal-SAGAIL from {demos.name} ({args.epochs} epochs of the cpu preset)")
    from learner.config import make_config
    from learner.trainer import train

    run_dir = out / "run-goal-sagail"
    cfg = make_config("cpu", algo="goal-sagail", env_id=ENV_ID, demos=str(demos), out=str(run_dir),
                      epochs=args.epochs, seed=args.seed)  # fmt: skip
    result = train(cfg, resume=(run_dir / "checkpoint.pt").exists())
    last = result.metrics[-1] if result.metrics else {}
    print(f"      final success {float(last.get('success_rate', 0)):.2f} ({time.perf_counter() - t:.0f} s)",
          file=sys.stderr)  # fmt: skip
    outputs["training run (metrics.csv, learning_curve.png, checkpoint.pt)"] = run_dir

    print(f"\nsagail demo: done in {time.perf_counter() - t_all:.0f} s. Outputs:", file=sys.stderr)
    for what, where in outputs.items():
        print(f"  {what}: {where}")
    return 0
