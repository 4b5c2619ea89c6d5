"""The episode carrier that the demo reader hands to the learner, the replay and the analysis."""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import datetime, timezone

import numpy as np


def utc_now() -> str:
    """The `created` stamp of episodes and session runs: UTC, to the second, `Z`-suffixed (one home, so no
    writer stamps local time)."""
    return datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


@dataclass(frozen=True)
class Episode:
    """One stored episode of length T (control steps).

    observations (T+1, obs_dim) s_0..s_T; achieved_goals (T+1, 7); desired_goals (T, 7);
    actions (T, 20) in [-1, 1]; rewards (T,); successes (T,) bool (info["is_success"] after each step);
    joint_targets (T, 24) radians where the file has them; metadata: the MCAP `episode` record, decoded.
    """

    observations: np.ndarray
    achieved_goals: np.ndarray
    desired_goals: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    successes: np.ndarray
    metadata: dict = field(default_factory=dict)
    joint_targets: np.ndarray | None = None
    path: str | None = None

    def __len__(self) -> int:
        return len(self.actions)
