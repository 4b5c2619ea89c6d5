"""Joint and actuator conventions of the Shadow Hand, stated once.

Joint order (observation, joint-stream files, MCAP, rerun) is the order of the kinematic table:
WRJ1, WRJ0, FFJ3..FFJ0, MFJ3..MFJ0, RFJ3..RFJ0, LFJ4..LFJ0, THJ4..THJ0 (J0 the distal joint).
Angles are radians. The distal joint J0 of the four fingers is coupled to J1: the J1 actuator commands
both (J0 = J1), as on the real hand's shared tendon.
Actuator order is Gymnasium-Robotics' action order; an action in [-1, 1] maps to an absolute target
center + a * half_range of the actuator's control range.
"""

from __future__ import annotations

import numpy as np

JOINT_NAMES: tuple[str, ...] = (
    "WRJ1", "WRJ0",
    "FFJ3", "FFJ2", "FFJ1", "FFJ0",
    "MFJ3", "MFJ2", "MFJ1", "MFJ0",
    "RFJ3", "RFJ2", "RFJ1", "RFJ0",
    "LFJ4", "LFJ3", "LFJ2", "LFJ1", "LFJ0",
    "THJ4", "THJ3", "THJ2", "THJ1", "THJ0",
)  # fmt: skip

JOINT_LIMITS: dict[str, tuple[float, float]] = {
    "WRJ1": (-0.489, 0.14), "WRJ0": (-0.698, 0.489),
    "FFJ3": (-0.349, 0.349), "FFJ2": (0.0, 1.571), "FFJ1": (0.0, 1.571), "FFJ0": (0.0, 1.571),
    "MFJ3": (-0.349, 0.349), "MFJ2": (0.0, 1.571), "MFJ1": (0.0, 1.571), "MFJ0": (0.0, 1.571),
    "RFJ3": (-0.349, 0.349), "RFJ2": (0.0, 1.571), "RFJ1": (0.0, 1.571), "RFJ0": (0.0, 1.571),
    "LFJ4": (0.0, 0.785), "LFJ3": (-0.349, 0.349), "LFJ2": (0.0, 1.571), "LFJ1": (0.0, 1.571),
    "LFJ0": (0.0, 1.571),
    "THJ4": (-1.047, 1.047), "THJ3": (0.0, 1.222), "THJ2": (-0.209, 0.209), "THJ1": (-0.524, 0.524),
    "THJ0": (-1.571, 0.0),
}  # fmt: skip

ACTUATOR_NAMES: tuple[str, ...] = (
    "WRJ1", "WRJ0",
    "FFJ3", "FFJ2", "FFJ1",
    "MFJ3", "MFJ2", "MFJ1",
    "RFJ3", "RFJ2", "RFJ1",
    "LFJ4", "LFJ3", "LFJ2", "LFJ1",
    "THJ4", "THJ3", "THJ2", "THJ1", "THJ0",
)  # fmt: skip

# Coupled distal joints: follower -> leader (the actuated joint that drives it).
COUPLED: dict[str, str] = {"FFJ0": "FFJ1", "MFJ0": "MFJ1", "RFJ0": "RFJ1", "LFJ0": "LFJ1"}

N_JOINTS = len(JOINT_NAMES)  # 24
N_ACTUATORS = len(ACTUATOR_NAMES)  # 20
JOINT_INDEX: dict[str, int] = {n: i for i, n in enumerate(JOINT_NAMES)}
ACTUATOR_INDEX: dict[str, int] = {n: i for i, n in enumerate(ACTUATOR_NAMES)}

JOINT_LOW = np.array([JOINT_LIMITS[n][0] for n in JOINT_NAMES])
JOINT_HIGH = np.array([JOINT_LIMITS[n][1] for n in JOINT_NAMES])
ACTUATOR_LOW = np.array([JOINT_LIMITS[n][0] for n in ACTUATOR_NAMES])
ACTUATOR_HIGH = np.array([JOINT_LIMITS[n][1] for n in ACTUATOR_NAMES])
ACTUATOR_CENTER = 0.5 * (ACTUATOR_LOW + ACTUATOR_HIGH)
ACTUATOR_HALF_RANGE = 0.5 * (ACTUATOR_HIGH - ACTUATOR_LOW)

# For every joint, the actuator that drives it (J0 followers share their J1's actuator).
JOINT_ACTUATOR = np.array([ACTUATOR_INDEX[COUPLED.get(n, n)] for n in JOINT_NAMES])
# For every actuator, the joint index it reads from (the leader joint).
ACTUATOR_JOINT = np.array([JOINT_INDEX[n] for n in ACTUATOR_NAMES])


def action_to_targets(action: np.ndarray) -> np.ndarray:
    """Map actions in [-1, 1] (..., 20) to absolute actuator targets in radians (..., 20)."""
    return ACTUATOR_CENTER + np.clip(action, -1.0, 1.0) * ACTUATOR_HALF_RANGE


def targets_to_action(targets: np.ndarray) -> np.ndarray:
    """Inverse of `action_to_targets`, clipped to [-1, 1]."""
    return np.clip((np.asarray(targets) - ACTUATOR_CENTER) / ACTUATOR_HALF_RANGE, -1.0, 1.0)


def joints_to_actuators(joints: np.ndarray) -> np.ndarray:
    """Select the actuated (leader) joints (..., 24) -> (..., 20)."""
    return np.asarray(joints)[..., ACTUATOR_JOINT]


def actuators_to_joints(targets: np.ndarray) -> np.ndarray:
    """Expand actuator targets (..., 20) to all 24 joints, followers copying their leader."""
    return np.asarray(targets)[..., JOINT_ACTUATOR]


def joints_to_action(joints: np.ndarray) -> np.ndarray:
    """24 joint targets (radians) -> env action in [-1, 1]."""
    return targets_to_action(joints_to_actuators(joints))


def clip_joints(joints: np.ndarray) -> np.ndarray:
    return np.clip(joints, JOINT_LOW, JOINT_HIGH)
