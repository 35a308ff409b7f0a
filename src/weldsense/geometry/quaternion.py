"""Hamilton quaternions stored as ``[w, x, y, z]`` (METHODS.md I1, DESIGN.md §2).

All functions accept a single quaternion of shape (4,) or a stack of shape (..., 4)
and broadcast like numpy.  ``q_AB`` rotates B coordinates into A:
``v_A = q_AB ⊗ [0, v_B] ⊗ q_AB*``.  Compiled per-sample versions of the same
formulas live in :mod:`weldsense.geometry.quaternion_nb`.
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


def rotate_inverse(q, v):
    """v' = q* ⊗ [0, v] ⊗ q (B coordinates of an A vector for q = q_AB)."""
    return rotate(conjugate(q), v)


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


def from_two_vectors(u, v):
    """The shortest rotation q with q ⊗ u ⊗ q* ∥ v (unit or not; antiparallel -> 180° about a ⟂ axis).

    q = normalise([1 + û·v̂, û × v̂]).
    """
    u = np.asarray(u, dtype=float)
    v = np.asarray(v, dtype=float)
    u = u / np.linalg.norm(u, axis=-1, keepdims=True)
    v = v / np.linalg.norm(v, axis=-1, keepdims=True)
    u, v = np.broadcast_arrays(u, v)
    c = np.sum(u * v, axis=-1)
    q = np.concatenate([(1.0 + c)[..., None], np.cross(u, v)], axis=-1)
    anti = 1.0 + c < 1e-12
    if np.any(anti):
        # any axis perpendicular to u: u × e_x, or u × e_y if u ∥ e_x
        ua = u[anti]
        ax = np.cross(ua, np.array([1.0, 0.0, 0.0]))
        bad = np.linalg.norm(ax, axis=-1) < 1e-6
        ax[bad] = np.cross(ua[bad], np.array([0.0, 1.0, 0.0]))
        q[anti] = np.concatenate([np.zeros((len(ua), 1)), ax], axis=-1)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def slerp(p, q, t):
    """Spherical linear interpolation p ⊗ (p* ⊗ q)^t along the shorter arc; t in [0, 1].

    p, q (..., 4) and t broadcast; t = 0 gives p, t = 1 gives q (up to sign).
    Uses exp/log of the relative rotation so nearly equal inputs stay exact.
    """
    p = np.asarray(p, dtype=float)
    q = np.asarray(q, dtype=float)
    t = np.asarray(t, dtype=float)
    d = multiply(conjugate(p), q)
    d = np.where(d[..., :1] < 0.0, -d, d)  # shorter arc
    return multiply(p, exp(t[..., None] * log(d)))


def _coning_rotvecs(gyr, dt):
    """Per-step rotation vectors with the two-sample coning correction.

    With ω(t) linear between samples ω_k and ω_{k+1} over a step Ts, the Bortz
    equation φ' = ω + ½ φ × ω + … integrates to
        φ_k = Ts (ω_k + ω_{k+1}) / 2 + Ts²/12 · ω_k × ω_{k+1}
    (third order in Ts; the last step, which has no ω_{k+1}, holds ω_k).
    """
    w0 = gyr
    w1 = np.concatenate([gyr[1:], gyr[-1:]], axis=0)
    ts = dt[:, None]
    return 0.5 * ts * (w0 + w1) + (ts * ts / 12.0) * np.cross(w0, w1)


def _magnus4_rotvecs(gyr, dt):
    """Per-step rotation vectors of the fourth-order Magnus expansion.

    ω is interpolated by the cubic through ω_{k-1}, ω_k, ω_{k+1}, ω_{k+2} and read
    at the two Gauss points s = ½ ∓ √3/6 of the step, giving ω₁, ω₂; then
        φ_k = Ts (ω₁ + ω₂) / 2 + √3 Ts² / 12 · ω₁ × ω₂
    (fourth order in Ts for a constant step; beyond the two ends the neighbours
    are extrapolated by the same cubic).
    """
    n = len(gyr)
    if n >= 4:
        # cubic extrapolation for the neighbours beyond the ends keeps fourth order there
        before = 4 * gyr[0] - 6 * gyr[1] + 4 * gyr[2] - gyr[3]
        after1 = 4 * gyr[-1] - 6 * gyr[-2] + 4 * gyr[-3] - gyr[-4]
        after2 = 4 * after1 - 6 * gyr[-1] + 4 * gyr[-2] - gyr[-3]
        ext = np.vstack([before, gyr, after1, after2])
    else:
        ext = np.vstack([gyr[:1], gyr, gyr[-1:], gyr[-1:]])
    wm, w0, w1, w2 = ext[:n], ext[1 : n + 1], ext[2 : n + 2], ext[3 : n + 3]
    out = []
    for s in (0.5 - np.sqrt(3.0) / 6.0, 0.5 + np.sqrt(3.0) / 6.0):
        # Lagrange weights of nodes -1, 0, 1, 2 at s
        lm = -s * (s - 1) * (s - 2) / 6.0
        l0 = (s + 1) * (s - 1) * (s - 2) / 2.0
        l1 = -(s + 1) * s * (s - 2) / 2.0
        l2 = (s + 1) * s * (s - 1) / 6.0
        out.append(lm * wm + l0 * w0 + l1 * w1 + l2 * w2)
    g1, g2 = out
    ts = dt[:, None]
    return 0.5 * ts * (g1 + g2) + (np.sqrt(3.0) / 12.0) * ts * ts * np.cross(g1, g2)


def integrate_gyro(q0, gyr, dt, method="exp"):
    """Gyro integration (I1): q_{k+1} = q_k ⊗ exp(Ts/2 · ω_k).

    gyr: (N, 3) body rates (rad/s); dt: scalar or (N,) step (s).
    ``method="exp"`` holds ω_k over the step (the thesis's equation, causal).
    ``method="coning"`` treats ω as linear between samples and adds the two-sample
    coning term: q_{k+1} = q_k ⊗ exp(φ_k / 2) with φ_k from :func:`_coning_rotvecs`
    (uses ω_{k+1}, so it is for offline use or one sample of delay).
    ``method="magnus4"`` is fourth order (:func:`_magnus4_rotvecs`, needs ω_{k+2}).
    Returns (N+1, 4): q0 followed by the orientation after each step.
    """
    from . import quaternion_nb as qnb

    gyr = np.ascontiguousarray(gyr, dtype=float).reshape(-1, 3)
    dt = np.ascontiguousarray(np.broadcast_to(np.asarray(dt, dtype=float), gyr.shape[:1]))
    if method == "exp":
        phi = gyr * dt[:, None]
    elif method == "coning":
        phi = _coning_rotvecs(gyr, dt) if len(gyr) else gyr.copy()
    elif method == "magnus4":
        phi = _magnus4_rotvecs(gyr, dt) if len(gyr) else gyr.copy()
    else:
        raise ValueError(
            f"integrate_gyro: method must be 'exp', 'coning' or 'magnus4', got {method!r}"
        )
    return qnb.integrate_rotvecs(np.asarray(q0, dtype=float).copy(), np.ascontiguousarray(phi))


def angle_between(p, q):
    """Rotation angle (rad) of p* ⊗ q, in [0, π].

    2·atan2(|vec(d)|, |w(d)|) with d = p* ⊗ q: accurate for tiny angles too, where
    2·acos|p·q| loses half the digits.
    """
    d = multiply(conjugate(p), q)
    return 2.0 * np.arctan2(np.linalg.norm(d[..., 1:], axis=-1), np.abs(d[..., 0]))
