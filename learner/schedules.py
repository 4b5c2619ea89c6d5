"""Annealing schedules for the GAIL weight delta and the expert share of the policy batch.

`linear`: start -> end over `epochs` epochs, then held (the paper: "delta = 0.5 at the start, annealed").
`success`: start * (1 - success rate of the last evaluation) (the authors' code: delta = 0.5 (1 - s)).
`constant`: start. Values are computed once per epoch and logged (gail_weight, expert_batch_fraction).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

KINDS = ("linear", "success", "constant")


@dataclass(frozen=True)
class Schedule:
    kind: str = "linear"
    start: float = 0.5
    end: float = 0.0
    epochs: int = 1

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"unknown schedule {self.kind!r}; available: {', '.join(KINDS)}")

    def value(self, epoch: int, last_success: float) -> float:
        """Value for epoch `epoch` (0-based), given the success rate of the previous evaluation."""
        if self.kind == "constant":
            return self.start
        if self.kind == "success":
            return self.start * (1.0 - last_success)
        frac = min(1.0, epoch / max(1, self.epochs))
        return self.start + (self.end - self.start) * frac


def expert_fraction(scheduled: float, start: float, floor: str, n_expert: int, n_agent: int) -> float:
    """Share of a policy batch drawn from R_E, given the schedule's value (0.5 at first, annealed).

    "blend" (default): the batch starts at the schedule's 0.5 (the paper) and anneals toward uniform
    sampling of R_B u R_E, not toward 0, so that the successful episodes Goal-SAGAIL routes into R_E
    keep being sampled: f = s + (1 - s / start) * u, with u = R_E's share of all stored transitions.
    "union": max(s, u). "none": s itself (annealing to 0 ignores R_E at the end).
    """
    if n_expert == 0:
        return 0.0
    u = n_expert / max(1, n_expert + n_agent)
    if floor == "blend":
        w = 1.0 - scheduled / start if start > 0 else 1.0
        return float(np.clip(scheduled + w * u, 0.0, 1.0))
    if floor == "union":
        return float(max(scheduled, u))
    return float(scheduled)
