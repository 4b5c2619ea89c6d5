"""The self-adaptive expert buffer's selection rule (Goal-SAGAIL), as one pure, vectorised function.

A trajectory's goal pair is gp = [g_init, g_d] (achieved goal at t = 0, desired goal). For candidates i
and the current expert trajectories e, d_comb(i, e) = d(g_init_i, g_init_e) + d(g_d_i, g_d_e) with the
goal family's distance (Euclidean for positions, rotation angle for quaternions). Each successful
candidate is compared with its nearest expert e* = argmin_e d_comb(i, e):
  min d_comb > C_comb                  -> R_E  (NEW_GOAL: a goal pair no expert covers)
  return_i > return_e*                 -> R_E  (BETTER: does better than the expert for that goal)
  otherwise                            -> R_B  (NOT_BETTER)
Failed candidates go to R_B (FAILED). Authors'-code options: success must hold at the last step
(NOT_FINAL otherwise), and candidates with return >= trivial_return (-2) stay out of R_E (TRIVIAL).
All candidates of a batch are judged against the same R_E (the one before the batch is added).
"""

from __future__ import annotations

from enum import IntEnum
from typing import NamedTuple

import numpy as np


class Route(IntEnum):
    NEW_GOAL = 0
    BETTER = 1
    NOT_BETTER = 2
    FAILED = 3
    TRIVIAL = 4
    NOT_FINAL = 5

    @property
    def to_expert(self) -> bool:
        return self in (Route.NEW_GOAL, Route.BETTER)


TO_EXPERT = np.array([r.to_expert for r in Route])


class Selection(NamedTuple):
    route: np.ndarray  # (n,) Route codes
    nearest: np.ndarray  # (n,) index of the nearest expert (-1 if none)
    d_comb: np.ndarray  # (n,) its combined distance (inf if none)

    @property
    def to_expert(self) -> np.ndarray:
        return TO_EXPERT[self.route]


def combined_distance(cand_gp: np.ndarray, expert_gp: np.ndarray, distance) -> np.ndarray:
    """(n, m) d_comb between every candidate and every expert; gp arrays are (k, 2, goal_dim)."""
    c, e = cand_gp[:, None], expert_gp[None, :]
    return distance(c[..., 0, :], e[..., 0, :]) + distance(c[..., 1, :], e[..., 1, :])


def select_for_expert(
    cand_gp: np.ndarray,
    cand_return: np.ndarray,
    cand_success_any: np.ndarray,
    cand_success_final: np.ndarray,
    expert_gp: np.ndarray,
    expert_return: np.ndarray,
    distance,
    c_comb: float,
    require_final_success: bool = False,
    trivial_return: float | None = None,
) -> Selection:
    n = len(cand_return)
    cand_return = np.asarray(cand_return, np.float64)
    if len(expert_return):
        d = combined_distance(np.asarray(cand_gp), np.asarray(expert_gp), distance)
        nearest = np.argmin(d, axis=1)
        d_min = d[np.arange(n), nearest]
        beats = cand_return > np.asarray(expert_return, np.float64)[nearest]
    else:  # nothing to compare with: every success covers a new goal pair
        nearest, d_min, beats = np.full(n, -1), np.full(n, np.inf), np.zeros(n, bool)
    route = np.where(d_min > c_comb, Route.NEW_GOAL, np.where(beats, Route.BETTER, Route.NOT_BETTER))
    if trivial_return is not None:
        route = np.where(cand_return >= trivial_return, Route.TRIVIAL, route)
    success = np.asarray(cand_success_final if require_final_success else cand_success_any, bool)
    route = np.where(success, route, np.where(np.asarray(cand_success_any, bool), Route.NOT_FINAL, Route.FAILED))
    return Selection(route.astype(np.int64), nearest.astype(np.int64), d_min)
