"""Hamilton quaternions stored as ``[w, x, y, z]`` (METHODS.md I1, DESIGN.md §2).

All functions accept a single quaternion of shape (4,) or a stack of shape (..., 4)
and broadcast like numpy.  ``q_AB`` rotates B coordinates into A:
``v_A = q_AB ⊗ [0, v_B] ⊗ q_AB*``.
"""

from __future__ import annotations

import numpy as np

IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])


def _split(q):
    q = np.asarray(q, dtype=float)
    return q[..., 0], q[..., 1], q[..., 2], q[..., 3]


def multiply(p, q):
    """Hamilton product p ⊗ q.

    (w1w2 - x1x2 - y1y2 - z1z2)
    + (w1x2 + x1w2 + y1z2 - z1y2) i
    + (w1y2 - x1z2 + y1w2 + z1x2) j
    + (w1z2 + x1y2 - y1x2 + z1w2) k
    """
    w1, x1, y1, z1 = _split(p)
    w2, x2, y2, z2 = _split(q)
    return np.stack(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ],
        axis=-1,
    )


def conjugate(q):
    """q* = w - xi - yj - zk (the inverse of a unit quaternion)."""
    q = np.asarray(q, dtype=float)
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def norm(q):
    """|q| = sqrt(w² + x² + y² + z²)."""
    return np.linalg.norm(np.asarray(q, dtype=float), axis=-1)


def normalize(q):
    """q / |q|, with the sign chosen so that w >= 0 (one canonical hemisphere)."""
    q = np.asarray(q, dtype=float)
    q = q / norm(q)[..., None]
    return np.where(q[..., :1] < 0.0, -q, q)


def exp(v):
    """exp([0, v]) = [cos|v|, v/|v| sin|v|]   (v is a pure-quaternion 3-vector).

    Near |v| = 0 the Taylor form sin|v|/|v| ≈ 1 - |v|²/6 avoids 0/0.
    """
    v = np.asarray(v, dtype=float)
    a = np.linalg.norm(v, axis=-1)
    small = a < 1e-8
    s = np.where(small, 1.0 - a * a / 6.0, np.sin(a) / np.where(small, 1.0, a))
    return np.concatenate([np.cos(a)[..., None], v * s[..., None]], axis=-1)


def log(q):
    """log(q) of a unit quaternion: the 3-vector v with exp(v) = q, |v| <= π/2 for w >= 0."""
    q = np.asarray(q, dtype=float)
    w = np.clip(q[..., 0], -1.0, 1.0)
    xyz = q[..., 1:]
    s = np.linalg.norm(xyz, axis=-1)
    a = np.arctan2(s, w)
    small = s < 1e-12
    f = np.where(small, 1.0, a / np.where(small, 1.0, s))
    return xyz * f[..., None]


def from_rotvec(r):
    """Rotation vector r (axis·angle, rad) -> quaternion exp(r/2)."""
    return exp(0.5 * np.asarray(r, dtype=float))


def to_rotvec(q):
    """Quaternion -> rotation vector with angle in [0, π] (takes the w >= 0 hemisphere)."""
    return 2.0 * log(normalize(q))


def rotate(q, v):
    """v' = q ⊗ [0, v] ⊗ q*, computed as v + 2w(u×v) + 2u×(u×v) (u = xyz part)."""
    q = np.asarray(q, dtype=float)
    v = np.asarray(v, dtype=float)
    w = q[..., :1]
    u = q[..., 1:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def to_matrix(q):
    """Unit quaternion -> 3x3 rotation matrix R with R v = q ⊗ v ⊗ q*."""
    w, x, y, z = _split(q)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=-2,
    )


def from_matrix(R):
    """3x3 rotation matrix -> unit quaternion (w >= 0), via scipy's robust Shepperd method."""
    from scipy.spatial.transform import Rotation

    R = np.asarray(R, dtype=float)
    xyzw = Rotation.from_matrix(R.reshape(-1, 3, 3)).as_quat()
    q = xyzw[:, [3, 0, 1, 2]]
    return normalize(q.reshape(R.shape[:-2] + (4,)))


def integrate_gyro(q0, gyr, dt):
    """Gyro integration (I1): q_{k+1} = q_k ⊗ exp(Ts/2 · ω_k).

    gyr: (N, 3) body rates (rad/s); dt: scalar or (N,) step (s).
    Returns (N+1, 4): q0 followed by the orientation after each step.
    """
    gyr = np.asarray(gyr, dtype=float)
    dt = np.broadcast_to(np.asarray(dt, dtype=float), gyr.shape[:1])
    dq = exp(0.5 * gyr * dt[:, None])
    out = np.empty((len(gyr) + 1, 4))
    out[0] = q0
    q = np.asarray(q0, dtype=float)
    for k in range(len(gyr)):
        q = multiply(q, dq[k])
        q = q / np.linalg.norm(q)  # renormalise: round-off would otherwise grow |q|
        out[k + 1] = q
    return out


def angle_between(p, q):
    """Rotation angle (rad) of p* ⊗ q, in [0, π]."""
    d = np.abs(np.sum(np.asarray(p, float) * np.asarray(q, float), axis=-1))
    return 2.0 * np.arccos(np.clip(d, 0.0, 1.0))
