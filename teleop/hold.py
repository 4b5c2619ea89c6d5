"""The hold filter: keep a demo only when its goal was reached and then held.

The rule (the paper's, stricter than the 2020 recorder, which stopped at the first success): an
episode is kept when the desired goal is reached at some step and held continuously for MORE than
`hold_steps` control steps (default 5, so at least 6 consecutive successes). A lucky pass through the goal
region is not a demonstration of reaching it.

The success sequence is the env's `info["is_success"]` after each step, or, for stored episodes,
`successes_from_goals` over the achieved/desired goals with the shared goal functions, so the filter,
the env, HER and the expert selector all agree on what "at the goal" means.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shadowhand_env.goals import BLOCK_ROTATION, GoalSpec

DEFAULT_HOLD_STEPS = 5


@dataclass(frozen=True)
class HoldStats:
    """What the filter measured on one success sequence."""

    length: int  # control steps in the episode
    success_steps: int  # steps with is_success true, held or not
    max_hold_steps: int  # longest run of consecutive successes
    first_success_step: int | None  # index of the first success, None if never
    hold_start_step: int | None  # index where the longest run starts (the first such run)

    def kept(self, hold_steps: int = DEFAULT_HOLD_STEPS) -> bool:
        return self.max_hold_steps > hold_steps

    def reason(self, hold_steps: int = DEFAULT_HOLD_STEPS) -> str | None:
        """Why the episode is rejected (None when kept): a short, stable phrase for session.json."""
        if self.kept(hold_steps):
            return None
        if self.success_steps == 0:
            return "goal never reached"
        return f"goal held {self.max_hold_steps} steps, need more than {hold_steps}"


def hold_stats(successes) -> HoldStats:
    """Longest continuous hold, first success and success count of a (T,) success sequence."""
    s = np.asarray(successes, dtype=bool).reshape(-1)
    n = int(s.size)
    if n == 0 or not s.any():
        return HoldStats(n, 0, 0, None, None)
    # Runs of True: starts where s rises, ends where it falls (padding makes edges rises/falls).
    padded = np.concatenate(([False], s, [False])).astype(np.int8)
    edges = np.diff(padded)
    starts = np.flatnonzero(edges == 1)
    ends = np.flatnonzero(edges == -1)
    runs = ends - starts
    best = int(np.argmax(runs))  # argmax returns the first of equal runs
    return HoldStats(
        length=n,
        success_steps=int(s.sum()),
        max_hold_steps=int(runs[best]),
        first_success_step=int(starts[0]),
        hold_start_step=int(starts[best]),
    )


def keep(successes, hold_steps: int = DEFAULT_HOLD_STEPS) -> bool:
    """True when the goal is held for more than `hold_steps` consecutive control steps."""
    if hold_steps < 0:
        raise ValueError(f"hold_steps must be >= 0, got {hold_steps}")
    return hold_stats(successes).kept(hold_steps)


def successes_from_goals(achieved_goals, desired_goals, spec: GoalSpec = BLOCK_ROTATION) -> np.ndarray:
    """The success sequence of stored goals (T, 7) with the shared goal function (batched)."""
    return np.asarray(spec.success(achieved_goals, desired_goals), dtype=bool)
