"""Generate the Shadow Hand URDF from the kinematic table (`kinematics.BODIES`).

The output is deterministic text (fixed float formatting), committed as `assets/shadow_hand.urdf`; a test
regenerates it and compares bytes. Regenerate with `python -m shadowhand_env.urdf`.
Inertias come from each link's collision primitives (solid box / capsule of the link's mass), since the
table gives masses only; links without shapes get a 1 cm sphere so the solver sees no zero inertia.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from shadowhand_env.files import atomic_write
from shadowhand_env.kinematics import BODIES, Body, Shape
from shadowhand_env.rotations import to_matrix

URDF_PATH = Path(__file__).parent / "assets" / "shadow_hand.urdf"
FINGER_DAMPING = 0.1  # N·m·s/rad where the table gives none (MuJoCo's default class for the fingers)
EFFORT = {"WRJ1": 4.785, "WRJ0": 2.175}  # N·m; fingers below
FINGER_EFFORT, J1_EFFORT = 0.9, 0.7245
# MuJoCo's hand model gives every joint an armature (rotor inertia) of 1e-3 kg·m²; PyBullet has none, and
# without it the ~10 g finger links make the motor constraints stiff enough to flail at 2 ms steps. We add
# it to each moving link's rotational inertia instead.
ARMATURE = 1e-3
COLORS = {"forearm": "0.25 0.25 0.28 1", "default": "0.55 0.55 0.6 1", "distal": "0.8 0.8 0.82 1"}


def _f(x: float) -> str:
    v = float(x)
    if abs(v) < 5e-10:
        v = 0.0
    return f"{v:.9g}"


def _vec(v) -> str:
    return " ".join(_f(x) for x in v)


def quat_to_rpy(q) -> tuple[float, float, float]:
    """(w,x,y,z) -> URDF roll-pitch-yaw (fixed axes x, y, z: R = Rz(yaw) Ry(pitch) Rx(roll))."""
    m = to_matrix(np.asarray(q, dtype=np.float64))
    pitch = float(np.arcsin(-np.clip(m[2, 0], -1.0, 1.0)))
    roll = float(np.arctan2(m[2, 1], m[2, 2]))
    yaw = float(np.arctan2(m[1, 0], m[0, 0]))
    return roll, pitch, yaw


def _geometry(s: Shape) -> str:
    if s.kind == "box":
        return f'<box size="{_vec(2 * np.asarray(s.size))}"/>'
    if s.kind == "capsule":
        r, half = s.size
        return f'<capsule radius="{_f(r)}" length="{_f(2 * half)}"/>'
    raise ValueError(f"unsupported shape {s.kind!r}")


def _shape_inertia(s: Shape, m: float) -> np.ndarray:
    if s.kind == "box":
        a, b, c = 2 * np.asarray(s.size)
        d = np.array([b * b + c * c, a * a + c * c, a * a + b * b]) * m / 12.0
    else:  # capsule along local z, treated as a cylinder of the full length
        r, half = s.size
        h = 2 * half + 2 * r
        ixx = m * (3 * r * r + h * h) / 12.0
        d = np.array([ixx, ixx, 0.5 * m * r * r])
    rot = to_matrix(np.asarray(s.quat))
    return rot @ np.diag(d) @ rot.T


def _inertial(b: Body) -> str:
    if b.shapes:
        vols = np.array([np.prod(s.size) if s.kind == "box" else s.size[0] ** 2 * s.size[1] for s in b.shapes])
        w = vols / vols.sum()
        com = sum(wi * np.asarray(s.pos, dtype=np.float64) for wi, s in zip(w, b.shapes, strict=True))
        inertia = np.zeros((3, 3))
        for wi, s in zip(w, b.shapes, strict=True):
            off = np.asarray(s.pos, dtype=np.float64) - com
            mi = wi * b.mass
            inertia += _shape_inertia(s, mi) + mi * (off @ off * np.eye(3) - np.outer(off, off))
    else:
        com = np.zeros(3)
        inertia = np.eye(3) * 0.4 * b.mass * 0.01**2
    i = inertia + (ARMATURE * np.eye(3) if b.joint else 0.0)
    return (
        f'    <inertial>\n      <origin xyz="{_vec(com)}" rpy="0 0 0"/>\n      <mass value="{_f(b.mass)}"/>\n'
        f'      <inertia ixx="{_f(i[0, 0])}" ixy="{_f(i[0, 1])}" ixz="{_f(i[0, 2])}" iyy="{_f(i[1, 1])}" '
        f'iyz="{_f(i[1, 2])}" izz="{_f(i[2, 2])}"/>\n    </inertial>\n'
    )


def _link(b: Body) -> str:
    out = [f'  <link name="{b.name}">\n', _inertial(b)]
    color = COLORS.get(b.name, COLORS["distal"] if b.name.endswith("distal") else COLORS["default"])
    for s in b.shapes:
        origin = f'<origin xyz="{_vec(s.pos)}" rpy="{_vec(quat_to_rpy(s.quat))}"/>'
        geom = _geometry(s)
        out.append(
            f"    <visual>\n      {origin}\n      <geometry>{geom}</geometry>\n"
            f'      <material name="{b.name}_mat"><color rgba="{color}"/></material>\n    </visual>\n'
        )
        out.append(f"    <collision>\n      {origin}\n      <geometry>{geom}</geometry>\n    </collision>\n")
    out.append("  </link>\n")
    return "".join(out)


def _joint(b: Body) -> str:
    name = b.joint
    lo, hi = b.range
    effort = EFFORT.get(name, J1_EFFORT if name.endswith("J1") and not name.startswith("TH") else FINGER_EFFORT)
    damping = b.damping if b.damping is not None else FINGER_DAMPING
    return (
        f'  <joint name="{name}" type="revolute">\n'
        f'    <parent link="{b.parent}"/>\n    <child link="{b.name}"/>\n'
        f'    <origin xyz="{_vec(b.pos)}" rpy="{_vec(quat_to_rpy(b.quat))}"/>\n'
        f'    <axis xyz="{_vec(np.asarray(b.axis) / np.linalg.norm(b.axis))}"/>\n'
        f'    <limit lower="{_f(lo)}" upper="{_f(hi)}" effort="{_f(effort)}" velocity="4"/>\n'
        f'    <dynamics damping="{_f(damping)}" friction="0"/>\n'
        f"  </joint>\n"
    )


def generate_urdf() -> str:
    parts = ['<?xml version="1.0"?>\n',
             "<!-- Generated by shadowhand_env/urdf.py from the kinematic table; do not edit. -->\n",
             '<robot name="shadow_hand">\n']  # fmt: skip
    for b in BODIES:
        parts.append(_link(b))
        if b.parent is not None:
            parts.append(_joint(b))
    parts.append("</robot>\n")
    return "".join(parts)


def write_urdf(path: Path = URDF_PATH) -> Path:
    return atomic_write(path, generate_urdf())


if __name__ == "__main__":
    print(write_urdf())
