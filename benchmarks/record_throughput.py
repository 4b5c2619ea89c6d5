"""Recording throughput: control steps per second (and x real time at 25 Hz), MCAP writes included; and
the demo file format's write and read speed in messages per second.

    python benchmarks/record_throughput.py                      # a joints source, 4 kept episodes of 100
    python benchmarks/record_throughput.py --source leap-replay --input ../data/leap/three-claps.json.lz \
        --episode-length 25
    python benchmarks/record_throughput.py --source synthetic --generator grasp   # through the retargeter
    python benchmarks/record_throughput.py --mcap-only          # just the file format

The recorder's own cost is measured against the bare env loop on the same actions (reset + step), so the
overhead of the source, resampling, retargeting, the hold filter and the MCAP write shows on its own line.
Prints one JSON object on stdout (progress on stderr).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from teleop.frames import JointFrame
from teleop.sources.base import Source, register


@register
class _RestSource(Source):
    """The hand's rest pose with a small wrist wiggle at 25 Hz, in episodes whose goal is the block's
    start orientation (identity): the block rests at its goal, every episode passes the hold filter and
    is written, so the number includes the MCAP writes and not a parser's cost."""

    name = "bench-rest"
    produces = "joints"

    def __init__(self, episodes: int = 4, length: int = 100):
        super().__init__()
        from shadowhand_env.block_env import rest_joint_positions

        self.rest, self.n, self.length, self.i = rest_joint_positions(), episodes, length, 0

    def read(self, observation=None):
        if self.i >= self.n * self.length:
            return None
        k, t = divmod(self.i, self.length)
        q = self.rest.copy()
        q[0] += 0.05 * np.sin(0.3 * t)
        self.i += 1
        return JointFrame(self.i * 40_000, q, episode=k)

    def episodes(self):
        ident = [1.0, 0.0, 0.0, 0.0]
        return [{"episode": k, "initial_quat": ident, "goal_quat": ident} for k in range(self.n)]


def bench_record(args) -> dict:
    from teleop.record import RecordConfig, record

    if args.input:
        kwargs = {"path": args.input}
    elif args.generator:
        kwargs = {
            "generator": args.generator,
            "duration_s": args.episodes * (args.episode_length or 100) * 0.04,
        }
    elif args.source == "bench-rest":
        kwargs = {"episodes": args.episodes, "length": args.episode_length or 100}
    else:
        kwargs = {}
    with tempfile.TemporaryDirectory() as tmp:
        cfg = RecordConfig(
            source=args.source,
            out_dir=Path(tmp) / "rec",
            source_kwargs=kwargs,
            env_id=args.env,
            episodes=args.episodes,
            hold_steps=0 if args.source == "bench-rest" else 5,
            episode_length=args.episode_length,
            progress=True,
        )
        t0 = time.perf_counter()
        res = record(cfg)
        wall = time.perf_counter() - t0
        steps = sum(e["length"] for e in res.session["episodes"])
        files = sorted((Path(tmp) / "rec").glob("*.mcap"))
        size = sum(f.stat().st_size for f in files)
        actions = None
        if files:
            from teleop.mcap_io import read_episode

            actions = [read_episode(f).actions for f in files]
    out = {
        "record_steps": steps,
        "record_kept": res.kept,
        "record_wall_s": round(wall, 3),
        "record_steps_per_s": round(steps / wall, 1),
        "record_x_realtime": round(steps / wall / 25.0, 2),
        "record_loop_steps_per_s": round(res.steps_per_second, 1),
        "mcap_bytes_per_episode": int(size / max(len(files), 1)),
    }
    if actions:
        out.update(bench_bare_env(args.env, actions, args.episode_length))
        out["recorder_overhead_pct"] = round(  # per step, setup (env creation, file parsing) excluded
            100 * (out["bare_env_steps_per_s"] / out["record_loop_steps_per_s"] - 1), 1
        )
    return out


def bench_bare_env(env_id: str, actions: list[np.ndarray], episode_length) -> dict:
    """The same actions through the env alone (reset with a seed, then step): the floor to compare with."""
    import gymnasium as gym

    import shadowhand_env  # noqa: F401

    kw = {"max_episode_steps": episode_length} if episode_length else {}
    env = gym.make(env_id, **kw)
    t0 = time.perf_counter()
    n = 0
    for i, acts in enumerate(actions):
        env.reset(seed=i)
        for a in acts:
            env.step(a)
            n += 1
    wall = time.perf_counter() - t0
    env.close()
    return {"bare_env_steps_per_s": round(n / wall, 1)}


def bench_mcap(n_files: int, T: int = 100) -> dict:
    """Write and read `n_files` episodes of T steps (/step, /joint_targets, /final), realistic values:
    smooth trajectories in float64, as the env gives them."""
    from teleop.episodes import Episode
    from teleop.mcap_io import load_episodes, write_episode

    rng = np.random.default_rng(0)
    t = np.linspace(0, 4, T + 1)[:, None]
    obs = np.sin(t * rng.uniform(0.5, 3, 61) + rng.uniform(0, 6, 61)) * rng.uniform(0.01, 1, 61)
    obs[:, -4:] /= np.linalg.norm(obs[:, -4:], axis=1, keepdims=True)  # the reader checks unit quaternions
    goal = rng.normal(size=7)
    goal[3:] /= np.linalg.norm(goal[3:])
    ep = Episode(
        observations=obs,
        achieved_goals=obs[:, -7:],
        desired_goals=np.tile(goal, (T, 1)),
        actions=np.clip(obs[:-1, :20] * 3, -1, 1),
        rewards=-np.ones(T),
        successes=np.zeros(T, dtype=bool),
        joint_targets=obs[:-1, :24],
    )
    msgs = n_files * (2 * T + 1)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        for i in range(n_files):
            write_episode(Path(tmp) / f"episode_{i:06d}.mcap", ep, {"env_id": "bench", "created": "x"})
        t_write = time.perf_counter() - t0
        size = (Path(tmp) / "episode_000000.mcap").stat().st_size
        t0 = time.perf_counter()
        loaded = load_episodes(tmp)
        t_read = time.perf_counter() - t0
        assert len(loaded) == n_files and not loaded.errors
    return {
        "mcap_files": n_files,
        "mcap_messages": msgs,
        "mcap_write_msg_per_s": round(msgs / t_write),
        "mcap_read_msg_per_s": round(msgs / t_read),
        "mcap_read_episodes_per_s": round(n_files / t_read, 1),
        "mcap_bytes_per_message": round(size / (2 * T + 1), 1),
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--source", default="bench-rest")
    p.add_argument("--input", default=None)
    p.add_argument("--generator", default=None, help="with --source synthetic")
    p.add_argument("--env", default="ShadowHandBlockRotateZ-v0")
    p.add_argument("--episodes", type=int, default=4)
    p.add_argument("--episode-length", type=int, default=None)
    p.add_argument("--mcap-files", type=int, default=100)
    p.add_argument("--mcap-only", action="store_true")
    args = p.parse_args(argv)
    out = bench_mcap(args.mcap_files)
    if not args.mcap_only:
        out.update(bench_record(args))
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
