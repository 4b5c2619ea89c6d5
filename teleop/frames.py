"""Small typed carriers that cross the seams of the teleoperation pipeline.

Leap conventions are kept as the device reports them: millimetres, right-handed axes with y up and +z
toward the user, timestamps in microseconds. Conversion to the simulator happens in the retargeter only.
Joint-target frames hold the 24 Shadow joints in `shadowhand_env.joints.JOINT_NAMES` order, radians.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

DIGIT_NAMES = ("thumb", "index", "middle", "ring", "pinky")
# Joint positions along a digit: carp (metacarpal base), mcp, pip, dip, tip.
DIGIT_JOINTS = ("carp", "mcp", "pip", "dip", "tip")


@dataclass(frozen=True)
class Digit:
    type: int  # 0 thumb .. 4 pinky
    joints: np.ndarray  # (5, 3) mm: carp, mcp, pip, dip, tip; carp NaN where the file lacks it
    bases: np.ndarray | None = None  # (4, 3, 3) bone bases (rows x, y, z) where the file has them


@dataclass(frozen=True)
class Hand:
    side: str  # "right" or "left"
    palm_position: np.ndarray  # (3,) mm
    palm_normal: np.ndarray  # (3,) unit
    direction: np.ndarray  # (3,) unit, palm toward fingers
    digits: tuple[Digit, ...]  # five, ordered thumb .. pinky
    wrist: np.ndarray | None = None  # (3,) mm
    elbow: np.ndarray | None = None  # (3,) mm
    arm_basis: np.ndarray | None = None  # (3, 3)
    confidence: float = 1.0
    hand_id: int = 0


@dataclass(frozen=True)
class HandFrame:
    """One frame as the Leap sees it."""

    timestamp_us: int
    hands: tuple[Hand, ...]
    frame_id: int = 0
    raw: dict | None = field(default=None, compare=False, repr=False)
    tracked: bool = field(default=True, compare=False, repr=False)  # False: the hand is a held earlier pose

    def hand(self, side: str) -> Hand | None:
        for h in self.hands:
            if h.side == side:
                return h
        return None


@dataclass(frozen=True)
class JointFrame:
    """Shadow Hand joint targets (24, radians, JOINT_NAMES order) at a source time."""

    timestamp_us: int
    positions: np.ndarray
    episode: int | None = None  # episode index, where the stream carries its own boundaries
