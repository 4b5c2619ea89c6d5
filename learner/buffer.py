"""Episode replay buffer: preallocated numpy arrays, FIFO by whole episode.

Episodes are the unit because HER relabels with goals achieved later in the same episode and the
self-adaptive expert buffer compares whole trajectories (goal pair, return). Each slot holds
s_0..s_T (T+1), ag_0..ag_T (T+1), g_0..g_{T-1} (T), a_0..a_{T-1} (T), the goal pair gp = [ag_0, g_0]
and the episode return. Episodes may be shorter than the slot (human demos): `lengths` says how long.
When full, the oldest episode is overwritten (the paper's FIFO R_E, demos included).
"""

from __future__ import annotations

import numpy as np

_FIELDS = ("obs", "ag", "g", "u", "goal_pair", "returns", "lengths", "order")


class EpisodeBuffer:
    def __init__(self, capacity: int, horizon: int, obs_dim: int, goal_dim: int, act_dim: int):
        if capacity < 1:
            raise ValueError("buffer capacity must be at least one episode")
        self.capacity, self.horizon = int(capacity), int(horizon)
        self.obs = np.zeros((capacity, horizon + 1, obs_dim), np.float32)
        self.ag = np.zeros((capacity, horizon + 1, goal_dim), np.float32)
        self.g = np.zeros((capacity, horizon, goal_dim), np.float32)
        self.u = np.zeros((capacity, horizon, act_dim), np.float32)
        self.goal_pair = np.zeros((capacity, 2, goal_dim), np.float64)
        self.returns = np.zeros(capacity, np.float64)
        self.lengths = np.zeros(capacity, np.int64)
        self.order = np.zeros(capacity, np.int64)  # insertion number: smaller = older
        self.size = 0
        self.next = 0  # slot the next episode goes into
        self.total_added = 0

    def __len__(self) -> int:
        return self.size

    @property
    def n_transitions(self) -> int:
        return int(self.lengths[: self.size].sum())

    def add(self, obs, ag, g, u, returns, lengths=None) -> np.ndarray:
        """Store a batch of episodes (n, T+1, .) / (n, T, .); returns the slots used."""
        obs, ag, g, u = (np.asarray(x) for x in (obs, ag, g, u))
        n, t = u.shape[0], u.shape[1]
        if t > self.horizon:
            raise ValueError(f"episode of {t} steps does not fit a buffer of {self.horizon}-step slots")
        lengths = np.full(n, t, np.int64) if lengths is None else np.asarray(lengths, np.int64)
        slots = (self.next + np.arange(n)) % self.capacity
        if n > self.capacity:  # only the newest `capacity` survive, as if added one by one
            keep = np.arange(n - self.capacity, n)
            slots, obs, ag, g, u = slots[keep], obs[keep], ag[keep], g[keep], u[keep]
            returns, lengths = np.asarray(returns)[keep], lengths[keep]
            n_order = np.arange(self.total_added + n - self.capacity, self.total_added + n)
        else:
            n_order = np.arange(self.total_added, self.total_added + n)
        self.obs[slots, : t + 1] = obs
        self.ag[slots, : t + 1] = ag
        self.g[slots, :t] = g
        self.u[slots, :t] = u
        # pad beyond the episode's end with its last values, so nothing stale is ever read
        if t < self.horizon:
            self.obs[slots, t + 1 :] = obs[:, -1:]
            self.ag[slots, t + 1 :] = ag[:, -1:]
            self.g[slots, t:] = g[:, -1:]
            self.u[slots, t:] = 0.0
        self.goal_pair[slots, 0] = ag[:, 0]
        self.goal_pair[slots, 1] = g[:, 0]
        self.returns[slots] = returns
        self.lengths[slots] = lengths
        self.order[slots] = n_order
        added = u.shape[0]
        self.total_added += n
        self.next = int((self.next + n) % self.capacity)
        self.size = min(self.capacity, self.size + added)
        return slots

    def add_episode_list(self, episodes) -> np.ndarray:
        """Store `teleop.episodes.Episode`s (lengths may differ) in the given order."""
        slots = []
        for ep in episodes:
            slots.append(
                self.add(
                    ep.observations[None],
                    ep.achieved_goals[None],
                    ep.desired_goals[None],
                    ep.actions[None],
                    [float(np.sum(ep.rewards))],
                )  # fmt: skip
            )
        return np.concatenate(slots) if slots else np.zeros(0, np.int64)

    def state_dict(self) -> dict:
        n = self.size
        state = {k: getattr(self, k)[:n].copy() for k in _FIELDS}
        state.update(size=n, next=self.next, total_added=self.total_added, capacity=self.capacity,
                     horizon=self.horizon)  # fmt: skip
        return state

    def load_state_dict(self, state: dict) -> None:
        if int(state["capacity"]) != self.capacity or int(state["horizon"]) != self.horizon:
            raise ValueError("buffer shape in the checkpoint differs from the config")
        n = int(state["size"])
        for k in _FIELDS:
            getattr(self, k)[:n] = np.asarray(state[k])
        self.size, self.next, self.total_added = n, int(state["next"]), int(state["total_added"])
