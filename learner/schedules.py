"""Annealing schedules for the GAIL weight delta and the expert share of the policy batch.

`linear`: start -> end over `epochs` epochs, then held (the paper: "delta = 0.5 at the start, annealed").
`success`: start * (1 - success rate of the last evaluation) (the authors' code: delta = 0.5 (1 - s)).
`constant`: start. Values are computed once per epoch and logged (gail_weight, expert_batch_fraction).
"""

from __future__ import annotations

from dataclasses import dataclass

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
