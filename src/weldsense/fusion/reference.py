"""Plain-numpy reference of the fusion equations, written with full matrices.

The compiled kernels (:mod:`.kernels`) use block forms and scalar loops for speed;
this module states the same equations the textbook way so a test can check one
against the other.  Slow; never used in production.

The attitude filter's error state is [δθ, δb, δḃ] (``layout.NE`` = 9).  The
``*_6state`` functions are the earlier [δθ, δb] filter (no bias rate), kept so a test
can check that ``gyro_bias_rate_walk = 0`` reproduces it.
"""

from __future__ import annotations

import numpy as np

from ..geometry import quaternion as quat
from . import layout as L

NE = L.NE


def skew(v):
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def transition(c, w, dt):
    """F = [[R_Δᵀ, −Δt I, 0], [0, I, Δt I], [0, 0, I]] and

    Q = [[σ_g² Δt I, 0, 0], [0, (σ_bw² Δt + σ_bd² Δt³/3) I, σ_bd² Δt²/2 I], [0, σ_bd² Δt²/2 I, σ_bd² Δt I]].
    """
    Rd = quat.to_matrix(quat.exp(0.5 * dt * np.asarray(w)))
    I3 = np.eye(3)
    F = np.eye(NE)
    F[:3, :3] = Rd.T
    F[:3, 3:6] = -dt * I3
    F[3:6, 6:9] = dt * I3
    sg, sbw, sbd = c[L.C_GYRO_NOISE], c[L.C_BIAS_WALK], c[L.C_BIAS_RATE_WALK]
    Qn = np.zeros((NE, NE))
    Qn[:3, :3] = sg**2 * dt * I3
    Qn[3:6, 3:6] = (sbw**2 * dt + sbd**2 * dt**3 / 3.0) * I3
    Qn[3:6, 6:9] = Qn[6:9, 3:6] = sbd**2 * dt**2 / 2.0 * I3
    Qn[6:9, 6:9] = sbd**2 * dt * I3
    return F, Qn


def att_propagate(s, c, w, dt):
    """q ← q ⊗ exp(ω Δt/2) (normalised), b ← b + ḃ Δt; P ← F P Fᵀ + Q (see :func:`transition`)."""
    s = s.copy()
    q = quat.multiply(s[L.Q : L.Q + 4], quat.exp(0.5 * dt * np.asarray(w)))
    s[L.Q : L.Q + 4] = q / np.linalg.norm(q)
    s[L.BG : L.BG + 3] += dt * s[L.BD : L.BD + 3]
    F, Qn = transition(c, w, dt)
    P = s[L.PA : L.PA + NE * NE].reshape(NE, NE)
    s[L.PA : L.PA + NE * NE] = (F @ P @ F.T + Qn).ravel()
    return s


def att_update(s, H, y, R, gate, keep_off=None):
    """Kalman update with the Joseph form; returns (new state, NIS).

    ``keep_off``: unit direction u (in T) the attitude correction is kept off,
    K_θ ← (I − u uᵀ) K_θ (the gravity update's decoupled heading).
    """
    s = s.copy()
    P = s[L.PA : L.PA + NE * NE].reshape(NE, NE)
    S = H @ P @ H.T + R
    nis = float(y @ np.linalg.solve(S, y))
    if gate > 0 and nis > gate:
        return s, nis
    K = P @ H.T @ np.linalg.inv(S)
    if keep_off is not None:
        u = np.asarray(keep_off, float)
        K[:3] = (np.eye(3) - np.outer(u, u)) @ K[:3]
    dx = K @ y
    A = np.eye(NE) - K @ H
    Pn = A @ P @ A.T + K @ R @ K.T
    s[L.PA : L.PA + NE * NE] = (0.5 * (Pn + Pn.T)).ravel()
    q = quat.multiply(s[L.Q : L.Q + 4], quat.exp(0.5 * dx[:3]))
    s[L.Q : L.Q + 4] = q / np.linalg.norm(q)
    s[L.BG : L.BG + 3] += dx[3:6]
    s[L.BD : L.BD + 3] += dx[6:9]
    return s, nis


def rot_innovation(q_pred, q_meas):
    """y = 2 log(q̂* ⊗ q_meas), the shorter way round."""
    d = quat.multiply(quat.conjugate(np.asarray(q_pred, float)), np.asarray(q_meas, float))
    return 2.0 * quat.log(-d if d[0] < 0 else d)


def marker_branch(s, H, ya, Ra, yb, Rb, gate):
    """An ambiguous marker frame's candidates a, b: NIS_k = y_kᵀ (H P Hᵀ + R_k)⁻¹ y_k; the one
    that alone passes the gate (0: a, 1: b), else −1.  Returns (pick, NIS_a, NIS_b)."""
    P = s[L.PA : L.PA + NE * NE].reshape(NE, NE)
    na = float(ya @ np.linalg.solve(H @ P @ H.T + Ra, ya))
    nb = float(yb @ np.linalg.solve(H @ P @ H.T + Rb, yb))
    pick = 0 if na <= gate < nb else (1 if nb <= gate < na else -1)
    return pick, na, nb


def gravity_H(h):
    """H = [[h]×, 0, 0] of the gravity direction h (world up in T)."""
    return np.hstack([skew(h), np.zeros((3, NE - 3))])


def lever_acceleration(c, w0, w1, T, cent):
    """ᾱ × r + c̄ with ᾱ = (ω(t₁) − ω(t₀)) / T, r = t_TS (the IMU's lever from the tip, in T)."""
    r = c[L.C_T_TS : L.C_T_TS + 3]
    return np.cross((np.asarray(w1) - np.asarray(w0)) / T, r) + np.asarray(cent)


def gravity_update(s, c, f):
    """z = f/|f|, h = R_WTᵀ e_z, H = [[h]×, 0, 0], σ² = σ_dir² + (| |f| − g | / g)²; no correction about h."""
    n = np.linalg.norm(f)
    dev = abs(n - c[L.C_G])
    if dev > c[L.C_ACC_REJ]:
        return s.copy(), -1.0
    q = s[L.Q : L.Q + 4]
    h = quat.to_matrix(q).T @ np.array([0.0, 0.0, 1.0])
    R = np.eye(3) * (c[L.C_ACC_DIR] ** 2 + (dev / c[L.C_G]) ** 2)
    return att_update(s, gravity_H(h), np.asarray(f) / n - h, R, c[L.C_CHI2], keep_off=h if c[L.C_DECOUPLE_HEADING] else None)


# ---- the 6-state [δθ, δb] filter (no bias rate) ---------------------------------------------


def att_propagate_6state(q, b, P, c, w, dt):
    """q ← q ⊗ exp(ω Δt/2); P ← F P Fᵀ + Q, F = [[R_Δᵀ, −Δt I], [0, I]], Q = diag(σ_g² Δt I, σ_bw² Δt I)."""
    qn = quat.multiply(q, quat.exp(0.5 * dt * np.asarray(w)))
    Rd = quat.to_matrix(quat.exp(0.5 * dt * np.asarray(w)))
    F = np.eye(6)
    F[:3, :3] = Rd.T
    F[:3, 3:] = -dt * np.eye(3)
    Qn = np.diag([c[L.C_GYRO_NOISE] ** 2 * dt] * 3 + [c[L.C_BIAS_WALK] ** 2 * dt] * 3)
    return qn / np.linalg.norm(qn), np.array(b, float), F @ P @ F.T + Qn


def att_update_6state(q, b, P, H, y, R, gate, keep_off=None):
    """The Joseph-form update of the 6-state filter; returns (q, b, P, NIS)."""
    S = H @ P @ H.T + R
    nis = float(y @ np.linalg.solve(S, y))
    if gate > 0 and nis > gate:
        return q, b, P, nis
    K = P @ H.T @ np.linalg.inv(S)
    if keep_off is not None:
        u = np.asarray(keep_off, float)
        K[:3] = (np.eye(3) - np.outer(u, u)) @ K[:3]
    dx = K @ y
    A = np.eye(6) - K @ H
    Pn = A @ P @ A.T + K @ R @ K.T
    qn = quat.multiply(q, quat.exp(0.5 * dx[:3]))
    return qn / np.linalg.norm(qn), b + dx[3:], 0.5 * (Pn + Pn.T), nis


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


def tip_noise_xz(r2, s_al, s_ac, a):
    """x and z variances of a silhouette tip: the diagonal of the side-plane covariance
    Σ = r² I + s_al² d dᵀ + s_ac² n nᵀ built as matrices (d the torch axis on the plane,
    n its normal; an end-on torch takes s_al both ways)."""
    d = np.array([a[0], a[2]], float)
    if np.linalg.norm(d) <= 0.1:
        return r2 + s_al**2, r2 + s_al**2
    d /= np.linalg.norm(d)
    n = np.array([-d[1], d[0]])
    S = r2 * np.eye(2) + s_al**2 * np.outer(d, d) + s_ac**2 * np.outer(n, n)
    return S[0, 0], S[1, 1]


def marker_tip(q, p_M, s_M, t_TM, P_att):
    """The tip from a marker's origin p_M (std s_M per W axis) and the attitude q (error
    covariance P_att in T): z = p_M − R(q) t_TM, var = s_M² + diag(M P Mᵀ), M = R [t]×,
    the derivative of z by a right-multiplied rotation δθ computed by finite differences."""
    R = quat.to_matrix(q)
    z = np.asarray(p_M, float) - R @ np.asarray(t_TM, float)
    M = np.empty((3, 3))
    eps = 1e-7
    for j in range(3):
        d = np.zeros(3)
        d[j] = eps
        Rj = quat.to_matrix(quat.multiply(q, quat.exp(0.5 * d)))
        M[:, j] = ((np.asarray(p_M, float) - Rj @ t_TM) - z) / eps
    return z, np.asarray(s_M, float) ** 2 + np.diag(M @ P_att @ M.T)
