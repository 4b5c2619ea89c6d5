"""An episode as it runs: the rows the recorder collects step by step, and what a run ends with (a
`Rollout`, or `StreamEnded` when the source ran out inside it). One builder for the plain recording loop
and the operator-steered one (`teleop.live`), so both store the very same arrays."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from teleop.episodes import Episode


@dataclass(frozen=True)
class Rollout:
    """An episode as it ran: its arrays (with the joint targets), the raw source frame behind each step
    ({"frame", "timestamp_us"}, or None), and the desired goal that goes with the final observation."""

    episode: Episode
    source_frames: list[dict | None]
    final_desired_goal: np.ndarray


@dataclass(frozen=True)
class StreamEnded:
    """The stream ended inside an episode after `steps` steps: the episode is incomplete and dropped."""

    steps: int


class RolloutBuilder:
    """Collects s_0, then (a_t, r_t, success_t, s_t+1) per step."""

    def __init__(self, obs) -> None:
        self.rows: dict[str, list] = {k: [] for k in ("observations", "achieved_goals", "desired_goals", "actions")}
        self.rows.update({"rewards": [], "successes": [], "joint_targets": []})
        self.frames: list[dict | None] = []
        self.rows["observations"].append(obs["observation"])
        self.rows["achieved_goals"].append(obs["achieved_goal"])

    @property
    def steps(self) -> int:
        return len(self.rows["actions"])

    def step(self, env, obs, frame, q, action):
        """Step `env` with `action` from `obs` -> (obs, terminated or truncated, info)."""
        rows = self.rows
        rows["desired_goals"].append(obs["desired_goal"])
        obs, reward, terminated, truncated, info = env.step(action)
        rows["actions"].append(action)
        rows["joint_targets"].append(q)
        rows["rewards"].append(float(reward))
        rows["successes"].append(bool(info.get("is_success", False)))
        raw = getattr(frame, "raw", None)
        self.frames.append({"frame": raw, "timestamp_us": int(frame.timestamp_us)} if raw is not None else None)
        rows["observations"].append(obs["observation"])
        rows["achieved_goals"].append(obs["achieved_goal"])
        return obs, bool(terminated or truncated), info

    def rollout(self, obs) -> Rollout:
        arrays = {k: np.asarray(v, dtype=np.float64) for k, v in self.rows.items() if k != "successes"}
        episode = Episode(**arrays, successes=np.asarray(self.rows["successes"], dtype=bool))
        return Rollout(episode, self.frames, np.asarray(obs["desired_goal"], dtype=np.float64))
