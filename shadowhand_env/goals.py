"""Goal distance and reward, shared by the env, the hold filter, HER relabelling and the expert selector.

Goals are 7-vectors: position (3, metres) + quaternion (4, w,x,y,z). The block-rotation tasks ignore
position, as Gymnasium-Robotics' HandManipulateBlockRotate* do.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shadowhand_env.rotations import angle_between

ROTATION_THRESHOLD = 0.1  # rad
POSITION_THRESHOLD = 0.01  # m


def rotation_distance(ag, g) -> np.ndarray:
    ag, g = np.asarray(ag), np.asarray(g)
    return angle_between(ag[..., 3:7], g[..., 3:7])


def position_distance(ag, g) -> np.ndarray:
    ag, g = np.asarray(ag), np.asarray(g)
    return np.linalg.norm(ag[..., :3] - g[..., :3], axis=-1)


@dataclass(frozen=True)
class GoalSpec:
    """How a goal family measures distance and success; `kind` is 'rotation' or 'position'."""

    kind: str
    threshold: float
    ignore_position: bool = True
    # Rotation tasks ignore position, except that a block which has left the palm never counts as success:
    # the achieved position must stay within this many metres of the goal's (the palm's rest position).
    position_tolerance: float | None = None

    def distance(self, ag, g) -> np.ndarray:
        if self.kind == "rotation":
            return rotation_distance(ag, g)
        if self.kind == "position":
            return position_distance(ag, g)
        raise ValueError(f"unknown goal kind {self.kind!r}")

    def success(self, ag, g) -> np.ndarray:
        ok = self.distance(ag, g) < self.threshold
        if self.kind == "rotation" and not self.ignore_position:
            ok &= position_distance(ag, g) < POSITION_THRESHOLD
        if self.position_tolerance is not None:
            ok &= position_distance(ag, g) < self.position_tolerance
        return ok

    def reward(self, ag, g) -> np.ndarray:
        """Sparse reward: 0 at the goal, -1 elsewhere (batched)."""
        return self.success(ag, g).astype(np.float64) - 1.0


ON_PALM_TOLERANCE = 0.04  # m
BLOCK_ROTATION = GoalSpec(kind="rotation", threshold=ROTATION_THRESHOLD, position_tolerance=ON_PALM_TOLERANCE)
