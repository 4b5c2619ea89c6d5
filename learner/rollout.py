"""Synchronous collection over N env instances with one batched policy call a step.

All goal-env episodes here have the same fixed length T (truncation only), so a plain loop over the
instances is simpler and more exact than a vector env's autoreset: every episode starts with
`reset(seed=s)` where s comes from the run's RNG, which makes runs (and resumed runs) repeatable without
having to save simulator state. The instances live in this process or in worker processes
(`learner.envpool`); the loop is the same and so are the episodes.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, fields

import gymnasium as gym
import numpy as np

from learner.envpool import EnvGroup, LocalEnvs
from teleop.episodes import Episode, utc_now


@contextmanager
def single_torch_thread():
    """Run tiny batched forwards on one thread: with 2+ threads on a busy 2-core machine a 4-row MLP
    forward measured 10 ms instead of 0.07 ms (the threads wait for each other). Restored afterwards."""
    import torch

    n = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(n)


@dataclass
class EpisodeBatch:
    obs: np.ndarray  # (n, T+1, obs)
    ag: np.ndarray  # (n, T+1, goal)
    g: np.ndarray  # (n, T, goal)
    u: np.ndarray  # (n, T, act)
    rewards: np.ndarray  # (n, T)
    successes: np.ndarray  # (n, T) bool, info["is_success"] after each step

    @property
    def n(self) -> int:
        return self.u.shape[0]

    @property
    def returns(self) -> np.ndarray:
        return self.rewards.sum(axis=1)

    def to_episode(self, i: int, env_id: str, seed: int | None = None, source: str = "policy",
                   episode_id: str = "", created: str | None = None) -> Episode:  # fmt: skip
        """Episode i with the metadata the demo-file contract asks for (quaternions for 7-dim goals).
        `created` stamps the file (default now, UTC); fix it for byte-equal files from equal runs."""
        meta = {
            "episode_id": episode_id, "env_id": env_id, "seed": seed, "length": int(self.u.shape[1]),
            "return": float(self.returns[i]), "success_steps": int(self.successes[i].sum()),
            "max_hold_steps": longest_run(self.successes[i]), "source": source, "source_file": "",
            "created": created or utc_now(),
        }  # fmt: skip
        if self.ag.shape[-1] == 7:
            meta["initial_quat"] = self.ag[i, 0, 3:7].tolist()
            meta["goal_quat"] = self.g[i, 0, 3:7].tolist()
        return Episode(observations=self.obs[i].copy(), achieved_goals=self.ag[i].copy(),
                       desired_goals=self.g[i].copy(), actions=self.u[i].copy(),
                       rewards=self.rewards[i].copy(), successes=self.successes[i].copy(),
                       metadata=meta)  # fmt: skip


def longest_run(flags: np.ndarray) -> int:
    """Length of the longest run of consecutive True values."""
    best = cur = 0
    for f in np.asarray(flags, bool):
        cur = cur + 1 if f else 0
        best = max(best, cur)
    return best


Policy = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]  # (obs, ag, g) -> actions, batched
SuccessFn = Callable[[np.ndarray, np.ndarray], bool]  # (ag, g) -> at the goal, for envs without is_success
Envs = EnvGroup | Sequence[gym.Env]


def rollout_episodes(envs: Envs, horizon: int, policy: Policy, seeds, success_fn: SuccessFn | None = None
                     ) -> EpisodeBatch:  # fmt: skip
    """Run one episode in each of `envs` (a list of envs or an env group, learner.envpool; reset with
    `seeds`), `policy(obs, ag, g)` batched."""
    envs = envs if hasattr(envs, "step_batch") else LocalEnvs(envs)
    n = len(envs)
    first = envs.reset_batch(seeds)
    o = np.stack([f["observation"] for f in first]).astype(np.float64)
    ag = np.stack([f["achieved_goal"] for f in first]).astype(np.float64)
    g = np.stack([f["desired_goal"] for f in first]).astype(np.float64)
    obs_b = np.zeros((n, horizon + 1, o.shape[1]))
    ag_b = np.zeros((n, horizon + 1, ag.shape[1]))
    g_b = np.zeros((n, horizon, g.shape[1]))
    u_b = None
    r_b = np.zeros((n, horizon))
    s_b = np.zeros((n, horizon), bool)
    obs_b[:, 0], ag_b[:, 0] = o, ag
    with single_torch_thread():
        for t in range(horizon):
            u = np.asarray(policy(o, ag, g), dtype=np.float64)
            if u_b is None:
                u_b = np.zeros((n, horizon, u.shape[1]))
            g_b[:, t], u_b[:, t] = g, u
            for i, (ob, r, success) in enumerate(envs.step_batch(u)):
                o[i], ag[i], g[i] = ob["observation"], ob["achieved_goal"], ob["desired_goal"]
                r_b[i, t] = r
                if success is not None:
                    s_b[i, t] = success
                elif success_fn is not None:
                    s_b[i, t] = bool(success_fn(ag[i], g[i]))
            obs_b[:, t + 1], ag_b[:, t + 1] = o, ag
    return EpisodeBatch(obs_b, ag_b, g_b, u_b, r_b, s_b)


def seeded_batches(envs: Envs, horizon: int, policy: Policy, rng: np.random.Generator, max_episodes: int,
                   success_fn: SuccessFn | None = None) -> Iterator[tuple[EpisodeBatch, np.ndarray]]:  # fmt: skip
    """Yield (batch, seeds) for `max_episodes` episodes, run len(envs) at a time, each batch's seeds drawn from
    `rng` just before it runs: training collection, evaluation and demo generation all draw this way, so a
    run's seed stream does not depend on which of them consumed it."""
    left = max_episodes
    while left > 0:
        batch_envs = envs[: min(left, len(envs))]
        seeds = rng.integers(0, 2**31 - 1, len(batch_envs))
        yield rollout_episodes(batch_envs, horizon, policy, seeds, success_fn), seeds
        left -= len(batch_envs)


def seeded_episodes(envs: Envs, horizon: int, policy: Policy, rng: np.random.Generator, max_episodes: int,
                    success_fn: SuccessFn | None = None) -> Iterator[tuple[EpisodeBatch, int, int]]:  # fmt: skip
    """Yield (batch, i, seed) episode by episode; the consumer may stop early (evaluation, demo generation
    until N are kept), and no seeds are drawn for batches it never asks for."""
    for batch, seeds in seeded_batches(envs, horizon, policy, rng, max_episodes, success_fn):
        for i in range(batch.n):
            yield batch, i, int(seeds[i])


def concat_batches(parts: list[EpisodeBatch]) -> EpisodeBatch:
    """One batch from several, episodes in order."""
    return EpisodeBatch(*(np.concatenate([getattr(p, f.name) for p in parts]) for f in fields(EpisodeBatch)))
