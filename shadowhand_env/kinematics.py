"""The Shadow Hand kinematic table: one row per body, root first.

Values follow the Gymnasium-Robotics hand model (Shadow Robot's published description), the same as
`shared/reference/shadow_hand_kinematics.csv` (a test checks they agree where that file is present).
Frames: `pos` is the body's origin in its parent's frame (m), `rot` the frame's rotation as a (w,x,y,z)
quaternion, the hinge joint sits at the body origin with `axis` in the body frame. Collision primitives
use MuJoCo's sizes: a capsule is (radius, half-length along local z), a box its half-extents.
The MuJoCo mount and the forearm's convex mesh are replaced: the forearm is the fixed base with a box.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shadowhand_env.rotations import from_axis_angle


@dataclass(frozen=True)
class Shape:
    kind: str  # "capsule" or "box"
    size: tuple[float, ...]
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Body:
    name: str
    parent: str | None
    pos: tuple[float, float, float]
    quat: tuple[float, float, float, float]
    joint: str | None
    axis: tuple[float, float, float] | None
    range: tuple[float, float] | None
    damping: float | None
    mass: float
    shapes: tuple[Shape, ...] = ()


_I = (1.0, 0.0, 0.0, 0.0)
_THBASE_QUAT = tuple(float(v) for v in from_axis_angle([0.0, 1.0, 0.0], 0.785))
_PROX = (Shape("capsule", (0.01, 0.0225), (0, 0, 0.0225)),)
_MID = (Shape("capsule", (0.00805, 0.0125), (0, 0, 0.0125)),)
_DIST = (Shape("capsule", (0.00705, 0.012), (0, 0, 0.012)),)


def _finger(p: str, parent: str, knuckle_pos) -> list[Body]:
    return [
        Body(f"{p}knuckle", parent, knuckle_pos, _I, f"{p.upper()}J3", (0, 1, 0), (-0.349, 0.349), None,
             0.008),
        Body(f"{p}proximal", f"{p}knuckle", (0, 0, 0), _I, f"{p.upper()}J2", (1, 0, 0), (0, 1.571), None,
             0.014, _PROX),
        Body(f"{p}middle", f"{p}proximal", (0, 0, 0.045), _I, f"{p.upper()}J1", (1, 0, 0), (0, 1.571), None,
             0.012, _MID),
        Body(f"{p}distal", f"{p}middle", (0, 0, 0.025), _I, f"{p.upper()}J0", (1, 0, 0), (0, 1.571), None,
             0.01, _DIST),
    ]  # fmt: skip


BODIES: tuple[Body, ...] = (
    Body("forearm", None, (0, 0, 0), _I, None, None, None, None, 4.0,
         (Shape("box", (0.035, 0.025, 0.09), (0, 0.01, 0.11)),)),
    Body("wrist", "forearm", (0, 0, 0.256), _I, "WRJ1", (0, 1, 0), (-0.489, 0.14), 0.5, 0.3,
         (Shape("capsule", (0.015, 0.01), (0, 0, 0), (0.707, 0.707, 0, 0)),)),
    Body("palm", "wrist", (0, 0, 0.034), _I, "WRJ0", (1, 0, 0), (-0.698, 0.489), 0.5, 0.3,
         (Shape("box", (0.032, 0.0111, 0.049), (0.011, 0, 0.038)),
          Shape("box", (0.011, 0.0111, 0.025), (-0.032, 0, 0.014)))),
    *_finger("ff", "palm", (0.033, 0, 0.095)),
    *_finger("mf", "palm", (0.011, 0, 0.099)),
    *_finger("rf", "palm", (-0.011, 0, 0.095)),
    Body("lfmetacarpal", "palm", (-0.017, 0, 0.044), _I, "LFJ4", (0.571, 0, 0.821), (0, 0.785), None, 0.075,
         (Shape("box", (0.0095, 0.0111, 0.025), (-0.0165, 0, 0.01)),)),
    *_finger("lf", "lfmetacarpal", (-0.017, 0, 0.044)),
    Body("thbase", "palm", (0.034, -0.009, 0.029), _THBASE_QUAT, "THJ4", (0, 0, -1), (-1.047, 1.047), None,
         0.01),
    Body("thproximal", "thbase", (0, 0, 0), _I, "THJ3", (1, 0, 0), (0, 1.222), None, 0.016,
         (Shape("capsule", (0.013, 0.019), (0, 0, 0.019)),)),
    Body("thhub", "thproximal", (0, 0, 0.038), _I, "THJ2", (1, 0, 0), (-0.209, 0.209), None, 0.002),
    Body("thmiddle", "thhub", (0, 0, 0), _I, "THJ1", (0, 1, 0), (-0.524, 0.524), None, 0.016,
         (Shape("capsule", (0.011, 0.016), (0, 0, 0.016)),)),
    Body("thdistal", "thmiddle", (0, 0, 0.032), _I, "THJ0", (0, 1, 0), (-1.571, 0), None, 0.016,
         (Shape("capsule", (0.00918, 0.013), (0, 0, 0.013)),)),
)  # fmt: skip

# Where the hand is mounted: MuJoCo's mount rotation (intrinsic x 90°, then z 180°) turns the palm up,
# fingers toward world -y. The palm centre then sits near the world origin at a convenient height.
MOUNT_EULER = (1.5708, 0.0, 3.14159)
MOUNT_POSITION = (0.0, 0.33, 0.0)


def body(name: str) -> Body:
    for b in BODIES:
        if b.name == name:
            return b
    raise KeyError(name)


def joint_bodies() -> dict[str, Body]:
    return {b.joint: b for b in BODIES if b.joint}


def quat_array(b: Body) -> np.ndarray:
    return np.asarray(b.quat, dtype=np.float64)
