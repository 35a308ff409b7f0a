"""Plain-numpy reference of the fusion equations, written with full matrices.

The compiled kernels (:mod:`.kernels`) use block forms and scalar loops for speed;
this module states the same equations the textbook way so a test can check one
against the other.  Slow; never used in production.
"""

from __future__ import annotations

import numpy as np

from ..geometry import quaternion as quat
from . import layout as L


def skew(v):
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def att_propagate(s, c, w, dt):
    """q ← q ⊗ exp(ω Δt/2) (normalised); P ← F P Fᵀ + Q, F = [[R_Δᵀ, −Δt I], [0, I]]."""
    s = s.copy()
    q = quat.multiply(s[L.Q : L.Q + 4], quat.exp(0.5 * dt * np.asarray(w)))
    s[L.Q : L.Q + 4] = q / np.linalg.norm(q)
    Rd = quat.to_matrix(quat.exp(0.5 * dt * np.asarray(w)))
    F = np.eye(6)
    F[:3, :3] = Rd.T
    F[:3, 3:] = -dt * np.eye(3)
    Qn = np.diag([c[L.C_GYRO_NOISE] ** 2 * dt] * 3 + [c[L.C_BIAS_WALK] ** 2 * dt] * 3)
    P = s[L.PA : L.PA + 36].reshape(6, 6)
    s[L.PA : L.PA + 36] = (F @ P @ F.T + Qn).ravel()
    return s


def att_update(s, H, y, R, gate, keep_off=None):
    """Kalman update with the Joseph form; returns (new state, NIS).

    ``keep_off``: unit direction u (in T) the attitude correction is kept off,
    K_θ ← (I − u uᵀ) K_θ (the gravity update's decoupled heading).
    """
    s = s.copy()
    P = s[L.PA : L.PA + 36].reshape(6, 6)
    S = H @ P @ H.T + R
    nis = float(y @ np.linalg.solve(S, y))
    if gate > 0 and nis > gate:
        return s, nis
    K = P @ H.T @ np.linalg.inv(S)
    if keep_off is not None:
        u = np.asarray(keep_off, float)
        K[:3] = (np.eye(3) - np.outer(u, u)) @ K[:3]
    dx = K @ y
    A = np.eye(6) - K @ H
    Pn = A @ P @ A.T + K @ R @ K.T
    s[L.PA : L.PA + 36] = (0.5 * (Pn + Pn.T)).ravel()
    q = quat.multiply(s[L.Q : L.Q + 4], quat.exp(0.5 * dx[:3]))
    s[L.Q : L.Q + 4] = q / np.linalg.norm(q)
    s[L.BG : L.BG + 3] += dx[3:]
    return s, nis


def gravity_update(s, c, f):
    """z = f/|f|, h = R_WTᵀ e_z, H = [[h]×, 0], σ² = σ_dir² + (| |f| − g | / g)²; no correction about h."""
    n = np.linalg.norm(f)
    dev = abs(n - c[L.C_G])
    if dev > c[L.C_ACC_REJ]:
        return s.copy(), -1.0
    q = s[L.Q : L.Q + 4]
    h = quat.to_matrix(q).T @ np.array([0.0, 0.0, 1.0])
    H = np.hstack([skew(h), np.zeros((3, 3))])
    R = np.eye(3) * (c[L.C_ACC_DIR] ** 2 + (dev / c[L.C_G]) ** 2)
    return att_update(s, H, np.asarray(f) / n - h, R, c[L.C_CHI2], keep_off=h if c[L.C_DECOUPLE_HEADING] else None)


def tip_propagate(s, c, u, dt):
    """Per axis x = [p, v, β]: x ← F x + [½Δt², Δt, 0] u; P ← F P Fᵀ + Q."""
    s = s.copy()
    F = np.array([[1.0, dt, -0.5 * dt * dt], [0.0, 1.0, -dt], [0.0, 0.0, 1.0]])
    G = np.array([0.5 * dt * dt, dt, 0.0])
    qa = c[L.C_TIP_ACC] ** 2
    Qn = qa * np.array([[dt**3 / 3, dt**2 / 2, 0.0], [dt**2 / 2, dt, 0.0], [0.0, 0.0, 0.0]])
    Qn[2, 2] = c[L.C_TIP_BIAS] ** 2 * dt
    for i in range(3):
        x = np.array([s[L.P + i], s[L.V + i], s[L.BA + i]])
        x = F @ x + G * u[i]
        s[L.P + i], s[L.V + i], s[L.BA + i] = x
        k = L.PP + 9 * i
        P = s[k : k + 9].reshape(3, 3)
        s[k : k + 9] = (F @ P @ F.T + Qn).ravel()
    return s
