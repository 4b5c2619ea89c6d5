"""Evaluating a trained run, and recording its rollouts as MCAP demo files.

The policy runs without exploration noise on `episodes` fresh episodes (seeded, so two evaluations with
the same seed see the same start states and goals). Success is judged at the last step, as during
training. `record` writes each rollout with the recorder's writer `teleop.mcap_io.write_episode`,
imported only when asked for, so evaluation works without the MCAP side.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from learner.envs import make_env
from learner.rollout import rollout_episodes
from learner.trainer import build_policy


@dataclass
class EvalResult:
    episodes: int
    success_rate: float
    mean_return: float
    recorded: list[Path]


def _writer():
    try:
        from teleop.mcap_io import write_episode
    except ImportError as exc:
        raise ValueError(f"--record needs teleop.mcap_io.write_episode, which is unavailable ({exc})") from exc
    return write_episode


def evaluate_run(run_dir, episodes: int = 100, record: str | Path | None = None, seed: int = 12345,
                 only_successful: bool = False, num_envs: int | None = None) -> EvalResult:  # fmt: skip
    cfg, info, agent = build_policy(run_dir)
    write_episode = _writer() if record is not None else None
    n_envs = max(1, min(episodes, num_envs or cfg.num_envs))
    envs = [make_env(cfg.env_id) for _ in range(n_envs)]
    rng = np.random.default_rng(seed)
    successes, returns, recorded = [], [], []
    out = Path(record) if record is not None else None
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
    try:
        left, k = episodes, 0
        while left > 0:
            batch_envs = envs[: min(left, n_envs)]
            seeds = rng.integers(0, 2**31 - 1, len(batch_envs))
            batch = rollout_episodes(batch_envs, info.horizon, lambda o, ag, g: agent.act(o, g), seeds,
                                     info.family.success)  # fmt: skip
            successes.append(batch.successes[:, -1])
            returns.append(batch.returns)
            for i in range(batch.n):
                if write_episode is not None and (batch.successes[i, -1] or not only_successful):
                    ep = batch.to_episode(i, cfg.env_id, int(seeds[i]), f"policy:{cfg.algo}", f"{k:06d}")
                    path = out / f"episode_{k:06d}.mcap"
                    write_episode(path, ep)
                    recorded.append(path)
                k += 1
            left -= len(batch_envs)
    finally:
        for env in envs:
            env.close()
    return EvalResult(episodes, float(np.mean(np.concatenate(successes))),
                      float(np.mean(np.concatenate(returns))), recorded)  # fmt: skip
