"""Batched rotation maths. Quaternions are (w, x, y, z) everywhere in this project; angles in radians.

PyBullet speaks (x, y, z, w): `to_pybullet` / `from_pybullet` are the only conversions and only
`shadowhand_env` calls them. Every function takes arrays of shape (..., 4) or (..., 3).
"""

from __future__ import annotations

import numpy as np


def _as(q) -> np.ndarray:
    q = np.asarray(q, dtype=np.float64)
    assert q.shape[-1] == 4, f"quaternion must end in 4 components, got shape {q.shape}"
    return q


def to_pybullet(q_wxyz) -> np.ndarray:
    q = _as(q_wxyz)
    return np.concatenate([q[..., 1:], q[..., :1]], axis=-1)


def from_pybullet(q_xyzw) -> np.ndarray:
    q = _as(q_xyzw)
    return np.concatenate([q[..., 3:], q[..., :3]], axis=-1)


def normalize(q) -> np.ndarray:
    q = _as(q)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def canonical(q) -> np.ndarray:
    """Unit quaternion with w >= 0 (q and -q are the same rotation)."""
    q = normalize(q)
    return np.where(q[..., :1] < 0, -q, q)


def conjugate(q) -> np.ndarray:
    q = _as(q)
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def multiply(a, b) -> np.ndarray:
    """Hamilton product a ⊗ b (apply b, then a)."""
    a, b = _as(a), _as(b)
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def from_axis_angle(axis, angle) -> np.ndarray:
    axis = np.asarray(axis, dtype=np.float64)
    axis = axis / np.linalg.norm(axis, axis=-1, keepdims=True)
    half = 0.5 * np.asarray(angle, dtype=np.float64)[..., None]
    return np.concatenate([np.cos(half), np.sin(half) * axis], axis=-1)


def angle_between(a, b) -> np.ndarray:
    """Rotation angle (radians, in [0, pi]) of a ⊗ conj(b): 2 acos(|w|).

    For unit quaternions the w of a ⊗ conj(b) is the dot product a·b, so no full product is formed
    (this runs in every env step and on every HER-relabelled batch)."""
    a, b = _as(a), _as(b)
    w = np.sum(a * b, axis=-1) / (np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1))
    return 2.0 * np.arccos(np.clip(np.abs(w), 0.0, 1.0))


def rotate(q, v) -> np.ndarray:
    """Rotate vectors v (..., 3) by unit quaternions q (..., 4)."""
    q = _as(q)
    v = np.asarray(v, dtype=np.float64)
    u, w = q[..., 1:], q[..., :1]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def to_matrix(q) -> np.ndarray:
    q = normalize(q)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=-2,
    )


def from_matrix(m) -> np.ndarray:
    """Rotation matrices (..., 3, 3) -> unit quaternions (w >= 0)."""
    m = np.asarray(m, dtype=np.float64)
    tr = m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2]
    cands = np.stack(
        [
            np.stack([1 + tr, m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0],
                      m[..., 1, 0] - m[..., 0, 1]], -1),
            np.stack([m[..., 2, 1] - m[..., 1, 2], 1 + 2 * m[..., 0, 0] - tr,
                      m[..., 0, 1] + m[..., 1, 0], m[..., 0, 2] + m[..., 2, 0]], -1),
            np.stack([m[..., 0, 2] - m[..., 2, 0], m[..., 0, 1] + m[..., 1, 0],
                      1 + 2 * m[..., 1, 1] - tr, m[..., 1, 2] + m[..., 2, 1]], -1),
            np.stack([m[..., 1, 0] - m[..., 0, 1], m[..., 0, 2] + m[..., 2, 0],
                      m[..., 1, 2] + m[..., 2, 1], 1 + 2 * m[..., 2, 2] - tr], -1),
        ],
        axis=-2,
    )  # fmt: skip
    best = np.argmax(np.linalg.norm(cands, axis=-1), axis=-1)
    q = np.take_along_axis(cands, best[..., None, None], axis=-2)[..., 0, :]
    return canonical(q)


def from_euler(euler) -> np.ndarray:
    """Intrinsic x-y-z Euler angles (MuJoCo's default) -> quaternion."""
    e = np.asarray(euler, dtype=np.float64)
    qx = from_axis_angle(np.broadcast_to([1.0, 0, 0], e.shape), e[..., 0])
    qy = from_axis_angle(np.broadcast_to([0, 1.0, 0], e.shape), e[..., 1])
    qz = from_axis_angle(np.broadcast_to([0, 0, 1.0], e.shape), e[..., 2])
    return multiply(multiply(qx, qy), qz)


def yaw(q) -> np.ndarray:
    """Heading angle about world z of the rotated x axis."""
    x = rotate(q, np.broadcast_to([1.0, 0.0, 0.0], np.shape(q)[:-1] + (3,)))
    return np.arctan2(x[..., 1], x[..., 0])


def random_uniform(rng: np.random.Generator, size=None) -> np.ndarray:
    """Uniformly distributed unit quaternions (Shoemake)."""
    shape = () if size is None else (size,) if np.isscalar(size) else tuple(size)
    u1, u2, u3 = rng.random((3,) + shape)
    a, b = np.sqrt(1 - u1), np.sqrt(u1)
    q = np.stack([a * np.sin(2 * np.pi * u2), a * np.cos(2 * np.pi * u2),
                  b * np.sin(2 * np.pi * u3), b * np.cos(2 * np.pi * u3)], axis=-1)  # fmt: skip
    return canonical(q[..., [3, 0, 1, 2]])
