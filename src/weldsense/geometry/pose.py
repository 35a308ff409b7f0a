"""4x4 homogeneous poses T_AB (B coordinates -> A coordinates), DESIGN.md §2."""

from __future__ import annotations

import numpy as np

from . import quaternion as quat


def make(R=None, t=None):
    """T = [[R, t], [0, 1]]."""
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    if t is not None:
        T[:3, 3] = t
    return T


def from_quat(q, t=None):
    return make(quat.to_matrix(q), t)


def inverse(T):
    """T⁻¹ = [[Rᵀ, -Rᵀ t], [0, 1]]."""
    T = np.asarray(T, dtype=float)
    R = T[:3, :3]
    return make(R.T, -R.T @ T[:3, 3])


def apply(T, p):
    """p_A = R p_B + t for points of shape (..., 3)."""
    T = np.asarray(T, dtype=float)
    return np.asarray(p, dtype=float) @ T[:3, :3].T + T[:3, 3]
