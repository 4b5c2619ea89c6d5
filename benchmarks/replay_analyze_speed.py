"""Analysis and replay speed, end to end (MCAP decoding included).

    python benchmarks/replay_analyze_speed.py                  # 1,000 episodes of 100 steps; one replay
    python benchmarks/replay_analyze_speed.py --episodes 200 --keep DIR

- analyze: `teleop.analyze.analyze` over a folder of demo files written with `teleop.mcap_io` (the
  recorder's layout: /step, /final and /joint_targets), summary.json and distribution.png included.
  Targets: 1,000 episodes in under 5 s.
- replay: `teleop.replay.replay` of one real 100-step env episode (with Leap source frames) to a .rrd,
  from reading the file to the finished .rrd. Target: under 2 s.
Writing the set is timed too, but is not part of either target. Prints one JSON object on stdout.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def write_set(folder: Path, n: int, length: int, seed: int = 0) -> float:
    """n synthetic episodes: random start/goal orientations, random success runs (no physics)."""
    from shadowhand_env.rotations import random_uniform
    from teleop.episodes import Episode
    from teleop.mcap_io import write_episode

    rng = np.random.default_rng(seed)
    folder.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    for i in range(n):
        q0, qg = random_uniform(rng, 2)
        ag = np.tile(np.r_[0.008, -0.015, 0.036, q0], (length + 1, 1))
        obs = rng.normal(0.0, 0.1, (length + 1, 61))
        obs[:, -7:] = ag
        start = int(rng.integers(0, length))
        succ = np.zeros(length, bool)
        succ[start : start + int(rng.integers(0, 30))] = True
        ep = Episode(
            observations=obs,
            achieved_goals=ag,
            desired_goals=np.tile(np.r_[0.008, -0.015, 0.036, qg], (length, 1)),
            actions=rng.uniform(-1, 1, (length, 20)),
            rewards=succ - 1.0,
            successes=succ,
            metadata={"env_id": "ShadowHandBlockRotateZ-v0", "seed": i, "created": "2025-01-01T00:00:00Z"},
            joint_targets=rng.uniform(0, 1, (length, 24)),
        )
        write_episode(folder / f"episode_{i:05d}.mcap", ep)
        if (i + 1) % 200 == 0:
            print(f"bench: wrote {i + 1}/{n}", file=sys.stderr)
    return time.perf_counter() - t0


def real_episode(path: Path, length: int = 100) -> None:
    """One env episode at the rest pose with noise, Leap fixture frames attached (for the skeleton)."""
    import gymnasium as gym

    import shadowhand_env  # noqa: F401
    from teleop.episodes import Episode
    from teleop.leap import load_recording
    from teleop.mcap_io import write_episode

    env = gym.make("ShadowHandBlockRotateZ-v0")
    obs, _ = env.reset(seed=1)
    rng = np.random.default_rng(1)
    O, AG, DG, A, R, S = [obs["observation"]], [obs["achieved_goal"]], [], [], [], []
    for _ in range(length):
        a = np.clip(env.unwrapped.rest_action + rng.normal(0, 0.05, 20), -1, 1).astype(np.float64)
        DG.append(obs["desired_goal"])
        obs, r, _, _, info = env.step(a)
        O.append(obs["observation"])
        AG.append(obs["achieved_goal"])
        A.append(a)
        R.append(r)
        S.append(info["is_success"])
    env.close()
    ep = Episode(np.array(O), np.array(AG), np.array(DG), np.array(A), np.array(R), np.array(S, bool),
                 {"env_id": "ShadowHandBlockRotateZ-v0", "seed": 1})  # fmt: skip
    fixture = Path(__file__).resolve().parents[1] / "tests/fixtures/leap/grasp-2.json.lz"
    frames = None
    if fixture.is_file():
        raw = [f.raw for f in load_recording(fixture).frames]
        frames = [{"frame": raw[t % len(raw)], "timestamp_us": 40_000 * t} for t in range(length)]
    write_episode(path, ep, source_frames=frames)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=1000)
    p.add_argument("--length", type=int, default=100)
    p.add_argument("--keep", metavar="DIR", help="write the set here and keep it (default: a temp dir)")
    args = p.parse_args()

    with tempfile.TemporaryDirectory() as tmp:
        root = Path(args.keep) if args.keep else Path(tmp)
        demos = root / "demos"
        write_s = write_set(demos, args.episodes, args.length)

        from teleop.analyze import analyze

        t0 = time.perf_counter()
        summary = analyze([demos], root / "analysis")
        analyze_s = time.perf_counter() - t0
        assert summary["episodes"] == args.episodes, summary["errors"][:3]

        one = root / "replay" / "episode_0000.mcap"
        real_episode(one)
        from teleop.replay import replay

        t0 = time.perf_counter()
        res = replay(one, save=root / "replay" / "episode_0000.rrd")
        replay_s = time.perf_counter() - t0
        rrd_bytes = res.path.stat().st_size

    print(
        json.dumps(
            {
                "episodes": args.episodes,
                "steps_per_episode": args.length,
                "write_s": round(write_s, 3),
                "analyze_s": round(analyze_s, 3),
                "analyze_episodes_per_s": round(args.episodes / analyze_s, 1),
                "analyze_target_s": 5.0,
                "replay_100_steps_to_rrd_s": round(replay_s, 3),
                "replay_target_s": 2.0,
                "rrd_bytes": rrd_bytes,
            }
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
