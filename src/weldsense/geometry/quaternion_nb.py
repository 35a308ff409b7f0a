"""Numba versions of the quaternion formulas of :mod:`weldsense.geometry.quaternion`.

Two flavours, both ``@njit(cache=True)`` and callable from plain Python too:

* array functions on single quaternions (shape (4,)) and vectors (shape (3,)):
  ``multiply``, ``conjugate``, ``normalize``, ``exp``, ``log``, ``rotate``,
  ``rotate_inverse``, ``to_matrix``, ``from_rotvec``, ``integrate_step``;
  batch helpers ``integrate_rotvecs`` and ``integrate_gyro``;
* scalar functions (suffix ``_s``) that take and return tuples of floats, for
  inner loops where allocating small arrays would dominate the cost:
  ``mul_s``, ``exp_s``, ``rotate_s``, ``normalize_s``.

Same conventions: Hamilton product, [w, x, y, z], q_AB rotates B into A.
Unlike the numpy ``normalize``, ``normalize_s``/``normalize`` here keep the sign
(a filter state must not jump hemispheres between samples).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# --- scalar core --------------------------------------------------------------------


@njit(cache=True, inline="always")
def mul_s(aw, ax, ay, az, bw, bx, by, bz):
    """Hamilton product a ⊗ b on scalars -> (w, x, y, z)."""
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


@njit(cache=True, inline="always")
def exp_s(vx, vy, vz):
    """exp([0, v]) = [cos|v|, v sin|v|/|v|].

    Below |v| = 0.02 (a gyro step of up to ~1°) the Taylor series to a⁶ is used,
    cos a = 1 − a²/2 + a⁴/24 − a⁶/720 and sin a / a = 1 − a²/6 + a⁴/120 − a⁶/5040;
    the first omitted terms are below 1e-17, and it spares the sin/cos calls.
    """
    a2 = vx * vx + vy * vy + vz * vz
    if a2 < 4e-4:
        c = 1.0 - a2 * (0.5 - a2 * (1.0 / 24.0 - a2 * (1.0 / 720.0)))
        s = 1.0 - a2 * (1.0 / 6.0 - a2 * (1.0 / 120.0 - a2 * (1.0 / 5040.0)))
    else:
        a = math.sqrt(a2)
        c = math.cos(a)
        s = math.sin(a) / a
    return c, vx * s, vy * s, vz * s


@njit(cache=True, inline="always")
def rotate_s(w, x, y, z, vx, vy, vz):
    """q ⊗ v ⊗ q* as v + w t + u × t with t = 2 u × v (u = [x, y, z])."""
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    return (
        vx + w * tx + (y * tz - z * ty),
        vy + w * ty + (z * tx - x * tz),
        vz + w * tz + (x * ty - y * tx),
    )


@njit(cache=True, inline="always")
def normalize_s(w, x, y, z):
    """q / |q| (sign kept)."""
    r = 1.0 / math.sqrt(w * w + x * x + y * y + z * z)
    return w * r, x * r, y * r, z * r


@njit(cache=True, inline="always")
def matrix_s(w, x, y, z):
    """R(q) of a unit quaternion, its entries row-major (r00, r01, r02, r10, ..., r22)."""
    return (
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
    )


# --- array functions ----------------------------------------------------------------


@njit(cache=True)
def multiply(p, q):
    """p ⊗ q for (4,) arrays."""
    w, x, y, z = mul_s(p[0], p[1], p[2], p[3], q[0], q[1], q[2], q[3])
    return np.array([w, x, y, z])


@njit(cache=True)
def conjugate(q):
    return np.array([q[0], -q[1], -q[2], -q[3]])


@njit(cache=True)
def normalize(q):
    w, x, y, z = normalize_s(q[0], q[1], q[2], q[3])
    return np.array([w, x, y, z])


@njit(cache=True)
def exp(v):
    w, x, y, z = exp_s(v[0], v[1], v[2])
    return np.array([w, x, y, z])


@njit(cache=True)
def log(q):
    """3-vector v with exp(v) = q (unit q); |v| <= π/2 when w >= 0."""
    w = min(1.0, max(-1.0, q[0]))
    s = math.sqrt(q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    f = 1.0 if s < 1e-12 else math.atan2(s, w) / s
    return np.array([q[1] * f, q[2] * f, q[3] * f])


@njit(cache=True)
def from_rotvec(r):
    """Rotation vector (rad) -> exp(r / 2)."""
    return exp(0.5 * r)


@njit(cache=True)
def rotate(q, v):
    x, y, z = rotate_s(q[0], q[1], q[2], q[3], v[0], v[1], v[2])
    return np.array([x, y, z])


@njit(cache=True)
def rotate_inverse(q, v):
    x, y, z = rotate_s(q[0], -q[1], -q[2], -q[3], v[0], v[1], v[2])
    return np.array([x, y, z])


@njit(cache=True)
def to_matrix_into(w, x, y, z, R):
    """Unit quaternion -> rotation matrix written into the preallocated (3, 3) ``R``."""
    r = matrix_s(w, x, y, z)
    for i in range(3):
        for j in range(3):
            R[i, j] = r[3 * i + j]


@njit(cache=True)
def to_matrix(q):
    R = np.empty((3, 3))
    to_matrix_into(q[0], q[1], q[2], q[3], R)
    return R


@njit(cache=True)
def integrate_step(q, gyr, dt):
    """One step of I1: q ⊗ exp(dt/2 · ω), renormalised."""
    e = exp_s(0.5 * dt * gyr[0], 0.5 * dt * gyr[1], 0.5 * dt * gyr[2])
    w, x, y, z = mul_s(q[0], q[1], q[2], q[3], e[0], e[1], e[2], e[3])
    w, x, y, z = normalize_s(w, x, y, z)
    return np.array([w, x, y, z])


@njit(cache=True)
def integrate_rotvecs(q0, phi):
    """q_{k+1} = q_k ⊗ exp(φ_k / 2) for (N, 3) rotation vectors; returns (N+1, 4)."""
    n = phi.shape[0]
    out = np.empty((n + 1, 4))
    w, x, y, z = q0[0], q0[1], q0[2], q0[3]
    out[0, 0], out[0, 1], out[0, 2], out[0, 3] = w, x, y, z
    for k in range(n):
        e = exp_s(0.5 * phi[k, 0], 0.5 * phi[k, 1], 0.5 * phi[k, 2])
        w, x, y, z = mul_s(w, x, y, z, e[0], e[1], e[2], e[3])
        # renormalise: round-off would otherwise grow |q|
        w, x, y, z = normalize_s(w, x, y, z)
        out[k + 1, 0], out[k + 1, 1], out[k + 1, 2], out[k + 1, 3] = w, x, y, z
    return out


@njit(cache=True)
def integrate_gyro(q0, gyr, dt):
    """I1 with a constant step: q_{k+1} = q_k ⊗ exp(dt/2 · ω_k); returns (N+1, 4)."""
    return integrate_rotvecs(q0, gyr * dt)
