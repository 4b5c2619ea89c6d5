"""Hindsight Experience Replay, "future" strategy, vectorised over the batch.

With k = 4 replayed goals per real one, a sampled transition is relabelled with probability
future_p = 1 - 1/(1 + k) = 0.8: its goal becomes the achieved goal of a uniformly chosen later step of
the same episode, ag_{t'} with t' in [t+1, T], and the sparse reward is recomputed with the env's own
batched `compute_reward(ag_{t+1}, g')`. Index choice and gathering are separate functions so the indices
can be checked exactly.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple, Protocol

import numpy as np


class EpisodeArrays(Protocol):
    """What HER reads, indexed [episode, step]: a replay buffer or a batch of fresh episodes."""

    obs: np.ndarray  # (n, T+1, obs)
    ag: np.ndarray  # (n, T+1, goal): achieved goals, s_0 .. s_T
    g: np.ndarray  # (n, T, goal): desired goals
    u: np.ndarray  # (n, T, act)


class StoredEpisodes(EpisodeArrays, Protocol):
    """Episodes of varying length in fixed slots (`buffer.EpisodeBuffer`)."""

    lengths: np.ndarray  # (capacity,): steps in each slot; the first len() slots are filled

    def __len__(self) -> int: ...


RewardFn = Callable[[np.ndarray, np.ndarray], np.ndarray]  # batched (ag', g) -> reward


def future_p(replay_k: int) -> float:
    return 1.0 - 1.0 / (1.0 + replay_k)


class HerIndices(NamedTuple):
    episode: np.ndarray  # (B,) buffer slot
    t: np.ndarray  # (B,) step in [0, T_ep)
    future_t: np.ndarray  # (B,) step in [t+1, T_ep] whose achieved goal replaces g where relabel
    relabel: np.ndarray  # (B,) bool


def her_indices(rng: np.random.Generator, lengths: np.ndarray, batch_size: int, p_future: float) -> HerIndices:
    """Uniform episode, uniform step inside it, and a future step t' = t + 1 + floor(U * (T - t))."""
    n = len(lengths)
    episode = rng.integers(0, n, batch_size)
    length = lengths[episode]
    t = np.minimum((rng.random(batch_size) * length).astype(np.int64), length - 1)
    relabel = rng.random(batch_size) < p_future
    offset = (rng.random(batch_size) * (length - t)).astype(np.int64)
    future_t = np.minimum(t + 1 + offset, length)
    return HerIndices(episode, t, future_t, relabel)


class Transitions(NamedTuple):
    o: np.ndarray
    ag: np.ndarray
    g: np.ndarray
    u: np.ndarray
    o2: np.ndarray
    ag2: np.ndarray
    r: np.ndarray  # env reward of (s, a) under the (possibly relabelled) goal


def gather(buffer: EpisodeArrays, idx: HerIndices, reward_fn: RewardFn) -> Transitions:
    ep, t = idx.episode, idx.t
    g = buffer.g[ep, t].copy()
    g[idx.relabel] = buffer.ag[ep[idx.relabel], idx.future_t[idx.relabel]]
    ag2 = buffer.ag[ep, t + 1]
    r = np.asarray(reward_fn(ag2, g), dtype=np.float32).reshape(-1)
    return Transitions(o=buffer.obs[ep, t], ag=buffer.ag[ep, t], g=g, u=buffer.u[ep, t],
                       o2=buffer.obs[ep, t + 1], ag2=ag2, r=r)  # fmt: skip


def sample_her(buffer: StoredEpisodes, batch_size: int, rng: np.random.Generator, reward_fn: RewardFn,
               p_future: float = 0.8) -> Transitions:  # fmt: skip
    if len(buffer) == 0:
        raise ValueError("cannot sample from an empty buffer")
    return gather(buffer, her_indices(rng, buffer.lengths[: len(buffer)], batch_size, p_future), reward_fn)


def concat(parts: list[Transitions]) -> Transitions:
    parts = [p for p in parts if len(p.r)]
    return Transitions(*(np.concatenate(xs, axis=0) for xs in zip(*parts, strict=True)))
