r"""Fixed-interval smoother of the tip position for offline processing.

The causal tip filter (:mod:`.kernels`) must answer at time t with the frames up to t;
``weldsense process`` has the whole pass and can use the frames after t as well.  Per
world axis, over the vision tips the causal filter accepted (value z_j and variance r_j
at capture time t_j), a Rauch–Tung–Striebel smoother of the white-acceleration model
(the torch tip moved by a hand: velocity a random walk):

    x = [p, v],  x_{j+1} = F x_j + w,  F = [[1, Δ], [0, 1]],
    Q = q_a² [[Δ³/3, Δ²/2], [Δ²/2, Δ]]                       (Δ = t_{j+1} − t_j)
    z_j = p_j + e_j,  e_j ~ N(0, r_j)

forward (Kalman filter):

    x⁻ = F x,  P⁻ = F P Fᵀ + Q
    K = P⁻ Hᵀ / (H P⁻ Hᵀ + r),  x = x⁻ + K (z − H x⁻),  P = (I − K H) P⁻

backward (j = n−2 … 0):

    C_j = P_j Fᵀ (P⁻_{j+1})⁻¹
    x^s_j = x_j + C_j (x^s_{j+1} − x⁻_{j+1}),  P^s_j = P_j + C_j (P^s_{j+1} − P⁻_{j+1}) C_jᵀ

Between two frames the smoothed mean of this model is the cubic Hermite curve through
(p^s, v^s) at both ends, so the tip is evaluated at every IMU sample exactly:

    p(t) = h00 p_j + h10 Δ v_j + h01 p_{j+1} + h11 Δ v_{j+1},   s = (t − t_j) / Δ
    h00 = 2s³ − 3s² + 1, h10 = s³ − 2s² + s, h01 = −2s³ + 3s², h11 = s³ − s²

The density q_a suits a hand guiding the torch along the seam, not the torch brought down to
strike the arc and stopped within a few tenths of a second: the track rounds such a stop, and
its residuals run with one sign there.  :func:`maneuvers` finds those windows against the
pass's own residuals, and :func:`_rts_adaptive` smooths again with q_a raised over them by the
smallest factor (2, 4, …) that makes them look like the rest — the density is the hand's, per
stretch of the pass (gtaw-side seed 4: 0.9 mm of height and 0.35 mm along the travel at the
stop, travel speed 0.67 → 0.05 mm/s RMS over the half second after the arc struck).

Frames further apart than ``max_gap_s`` are not bridged (NaN there), nor is anything
before the first or after the last frame.  :func:`rts_axis` is the compiled loop,
:func:`rts_axis_reference` the same smoother with full numpy matrices; a test checks
both agree and that both equal the weighted least-squares solution of the model.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def rts_axis(t, z, r, qa, v0_var, out):
    """RTS over one axis: t, z, r, qa (n,) -> out (n, 4) = [p^s, v^s, P^s_pp, P^s_vv]; qa[k] is
    the acceleration density over the interval from frame k − 1 to frame k."""
    n = t.shape[0]
    if n == 0:
        return
    xf = np.empty((n, 2))
    Pf = np.empty((n, 3))  # [pp, pv, vv]
    xp = np.empty((n, 2))
    Pp = np.empty((n, 3))
    p, v = z[0], 0.0
    a, b, d = r[0], 0.0, v0_var
    xp[0, 0], xp[0, 1] = p, v  # the first frame sets the prior: p ~ N(z_0, r_0), v ~ N(0, v0_var)
    Pp[0, 0], Pp[0, 1], Pp[0, 2] = a, b, d
    for k in range(n):
        if k > 0:
            dt = t[k] - t[k - 1]
            q2 = qa[k] * qa[k]
            # x⁻ = F x,  P⁻ = F P Fᵀ + Q
            p = p + dt * v
            a2 = a + 2.0 * dt * b + dt * dt * d + q2 * dt * dt * dt / 3.0
            b2 = b + dt * d + q2 * dt * dt / 2.0
            d2 = d + q2 * dt
            a, b, d = a2, b2, d2
            xp[k, 0], xp[k, 1] = p, v
            Pp[k, 0], Pp[k, 1], Pp[k, 2] = a, b, d
            # K = P⁻ Hᵀ / S, H = [1, 0]
            S = a + r[k]
            k0, k1 = a / S, b / S
            y = z[k] - p
            p, v = p + k0 * y, v + k1 * y
            # P = (I − K H) P⁻
            a, b, d = (1.0 - k0) * a, (1.0 - k0) * b, d - k1 * b
        xf[k, 0], xf[k, 1] = p, v
        Pf[k, 0], Pf[k, 1], Pf[k, 2] = a, b, d
    out[n - 1, 0], out[n - 1, 1] = xf[n - 1, 0], xf[n - 1, 1]
    out[n - 1, 2], out[n - 1, 3] = Pf[n - 1, 0], Pf[n - 1, 2]
    sa, sb, sd = Pf[n - 1, 0], Pf[n - 1, 1], Pf[n - 1, 2]
    for k in range(n - 2, -1, -1):
        dt = t[k + 1] - t[k]
        fa, fb, fd = Pf[k, 0], Pf[k, 1], Pf[k, 2]
        # P Fᵀ = [[fa + Δ fb, fb], [fb + Δ fd, fd]]
        m00, m01, m10, m11 = fa + dt * fb, fb, fb + dt * fd, fd
        pa, pb, pd = Pp[k + 1, 0], Pp[k + 1, 1], Pp[k + 1, 2]
        det = pa * pd - pb * pb
        ia, ib, idd = pd / det, -pb / det, pa / det
        # C = P Fᵀ (P⁻)⁻¹
        c00 = m00 * ia + m01 * ib
        c01 = m00 * ib + m01 * idd
        c10 = m10 * ia + m11 * ib
        c11 = m10 * ib + m11 * idd
        e0 = out[k + 1, 0] - xp[k + 1, 0]
        e1 = out[k + 1, 1] - xp[k + 1, 1]
        out[k, 0] = xf[k, 0] + c00 * e0 + c01 * e1
        out[k, 1] = xf[k, 1] + c10 * e0 + c11 * e1
        # P^s = P + C (P^s_{k+1} − P⁻) Cᵀ
        da, db, dd = sa - pa, sb - pb, sd - pd
        t00 = c00 * da + c01 * db
        t01 = c00 * db + c01 * dd
        t10 = c10 * da + c11 * db
        t11 = c10 * db + c11 * dd
        sa = fa + t00 * c00 + t01 * c01
        sb = fb + t00 * c10 + t01 * c11
        sd = fd + t10 * c10 + t11 * c11
        out[k, 2], out[k, 3] = sa, sd


def rts_axis_reference(t, z, r, qa, v0_var):
    """The same smoother with full matrices (numpy), for the test: (n, 4) like rts_axis (qa one
    density or one per frame, as rts_axis's)."""
    n = len(t)
    qa = np.broadcast_to(np.asarray(qa, float), (n,))
    H = np.array([[1.0, 0.0]])
    xf, Pf, xp, Pp, Fs = [], [], [], [], []
    # the first frame sets the prior: p ~ N(z_0, r_0), v ~ N(0, v0_var)
    x = np.array([z[0], 0.0])
    P = np.diag([r[0], v0_var])
    for k in range(n):
        dt = t[k] - t[k - 1] if k else 0.0
        F = np.array([[1.0, dt], [0.0, 1.0]])
        Fs.append(F)
        if k:
            Q = qa[k] ** 2 * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]])
            x, P = F @ x, F @ P @ F.T + Q
            S = (H @ P @ H.T)[0, 0] + r[k]
            K = (P @ H.T)[:, 0] / S
            xp.append(x)
            Pp.append(P)
            x = x + K * (z[k] - x[0])
            P = (np.eye(2) - np.outer(K, H[0])) @ P
        else:
            xp.append(x)
            Pp.append(P)
        xf.append(x)
        Pf.append(P)
    xs, Ps = [None] * n, [None] * n
    xs[-1], Ps[-1] = xf[-1], Pf[-1]
    for k in range(n - 2, -1, -1):
        C = Pf[k] @ Fs[k + 1].T @ np.linalg.inv(Pp[k + 1])
        xs[k] = xf[k] + C @ (xs[k + 1] - xp[k + 1])
        Ps[k] = Pf[k] + C @ (Ps[k + 1] - Pp[k + 1]) @ C.T
    return np.array([[x[0], x[1], P[0, 0], P[1, 1]] for x, P in zip(xs, Ps, strict=True)])


@njit(cache=True)
def hermite_eval(t, ps, vs, t_out, max_gap, pos, vel):
    """Cubic Hermite through (p^s, v^s) at the knots t, at every t_out (NaN off the knots' span)."""
    n = t.shape[0]
    j = 0
    for i in range(t_out.shape[0]):
        tq = t_out[i]
        pos[i] = np.nan
        vel[i] = np.nan
        if n == 0 or tq < t[0] or tq > t[n - 1]:
            continue
        while j + 1 < n - 1 and t[j + 1] <= tq:
            j += 1
        while j > 0 and t[j] > tq:
            j -= 1
        if n == 1:
            pos[i], vel[i] = ps[0], vs[0]
            continue
        dt = t[j + 1] - t[j]
        if dt > max_gap:
            continue
        if dt <= 0.0:
            pos[i], vel[i] = ps[j], vs[j]
            continue
        s = (tq - t[j]) / dt
        s2, s3 = s * s, s * s * s
        pos[i] = (2 * s3 - 3 * s2 + 1) * ps[j] + (s3 - 2 * s2 + s) * dt * vs[j] + (-2 * s3 + 3 * s2) * ps[j + 1] + (s3 - s2) * dt * vs[j + 1]
        vel[i] = ((6 * s2 - 6 * s) * ps[j] + (3 * s2 - 4 * s + 1) * dt * vs[j] + (-6 * s2 + 6 * s) * ps[j + 1] + (3 * s2 - 2 * s) * dt * vs[j + 1]) / dt


def _window_stat(t, z, r, ps, window_s):
    """Per frame, the mean of the normalised residuals ν = (z − p^s) / √r over its window
    (|t_j − t_k| ≤ window_s / 2) times √n: (the statistic, the windows' [lo, hi))."""
    nu = (z - ps) / np.sqrt(r)
    c = np.concatenate([[0.0], np.cumsum(nu)])
    lo = np.searchsorted(t, t - 0.5 * window_s, side="left")
    hi = np.searchsorted(t, t + 0.5 * window_s, side="right")
    n = hi - lo
    return np.abs(c[hi] - c[lo]) / np.sqrt(n), lo, hi


def maneuvers(t, z, r, ps, window_s, level):
    r"""Frames where the smoothed track misses its tips by more than it does elsewhere in the
    pass: a motion the white-acceleration density cannot follow (the torch brought down to
    strike the arc at 25 mm/s and stopped within a few tenths of a second), which rounds the
    track's corners into a run of residuals of one sign.

    Per window of n frames, m √n with m the mean of the normalised residuals
    ν_k = (z_k − p^s_k) / √r_k (:func:`_window_stat`); its typical size is the pass's own,
    σ_m = median |m √n| / 0.6745 (the tips' r need not be to scale: it carries the placement's
    shared offset).  Flagged: every frame of a window with |m √n| > level σ_m.  Returns the
    flags and σ_m.
    """
    stat, lo, hi = _window_stat(t, z, r, ps, window_s)
    sig = float(np.median(stat)) / 0.6745
    flag = np.zeros(len(t), bool)
    if not sig > 0.0:
        return flag, sig
    for k in np.flatnonzero(stat > level * sig):
        flag[lo[k] : hi[k]] = True
    return flag, sig


def _rts_adaptive(tt, zz, rr, qa, v0_var, maneuver):
    """rts_axis at the density qa, then — where :func:`maneuvers` flags frames — again with
    the density over the flagged frames' intervals raised by the smallest of ``maneuver``'s
    factors (2, 4, …) that brings every flagged window's statistic within half the level
    (in units of the pass's typical one): the track follows the hand there about as closely
    as elsewhere.  Where no factor does, the run is no motion a hand's density explains (the
    tips after the torch is found again, a placement's step) and the plain track stays."""
    n = len(tt)
    res = np.empty((n, 4))
    rts_axis(tt, zz, rr, np.full(n, float(qa)), v0_var, res)
    if maneuver is None or n < 3:
        return res
    window_s, level, factors, max_interval_s = maneuver
    flag, sig = maneuvers(tt, zz, rr, res[:, 0], window_s, level)
    if not flag.any():
        return res
    # the interval k − 1 → k touches a flagged frame — and is no vision gap (longer than
    # max_interval_s): across a gap the track is a cubic between its ends, and a raised
    # density bends it (dropouts seed 2's height across its 2 s occlusion: CTWD 0.33 → 1.9 mm)
    dt = np.diff(tt, prepend=tt[0])
    hit = (flag | np.concatenate([[False], flag[:-1]])) & (dt <= max_interval_s)
    if not hit.any():
        return res
    trial = np.empty((n, 4))
    for f in factors:
        rts_axis(tt, zz, rr, np.where(hit, float(qa) * float(f), float(qa)), v0_var, trial)
        if _window_stat(tt, zz, rr, trial[:, 0], window_s)[0][flag].max() <= 0.5 * level * sig:
            return trial
    return res


def smooth_tip(t_frames, z, r, t_out, acc_noise, max_gap_s, v0_std=0.02, maneuver=None):
    """Smoothed tip position and velocity at t_out from the accepted vision tips.

    t_frames (M,), z (M, 3) m (NaN: axis not measured in that frame), r (M, 3) m²;
    acc_noise q_a one density for all axes or one per world axis (3,), m/s²/√Hz; max_gap_s
    likewise one or per axis, s; ``maneuver`` (window_s, level, factors, max_interval_s) or None: the
    density raised where the track cannot follow the tips (:func:`_rts_adaptive`); returns
    pos (N, 3), vel (N, 3) — NaN per axis where it cannot be smoothed.
    """
    qa = np.broadcast_to(np.asarray(acc_noise, float), (3,))
    gap = np.broadcast_to(np.asarray(max_gap_s, float), (3,))
    t_frames = np.asarray(t_frames, float)
    z = np.asarray(z, float)
    r = np.asarray(r, float)
    t_out = np.ascontiguousarray(t_out, dtype=float)
    pos = np.full((len(t_out), 3), np.nan)
    vel = np.full((len(t_out), 3), np.nan)
    for i in range(3):
        ok = np.isfinite(z[:, i]) & np.isfinite(r[:, i]) & (r[:, i] > 0) & np.isfinite(t_frames)
        if ok.sum() < 2:
            continue
        order = np.argsort(t_frames[ok], kind="stable")
        tt = np.ascontiguousarray(t_frames[ok][order])
        res = _rts_adaptive(tt, np.ascontiguousarray(z[ok, i][order]), np.ascontiguousarray(r[ok, i][order]), float(qa[i]),
                            float(v0_std) ** 2, maneuver)
        p_i, v_i = np.empty(len(t_out)), np.empty(len(t_out))
        hermite_eval(tt, np.ascontiguousarray(res[:, 0]), np.ascontiguousarray(res[:, 1]), t_out, float(gap[i]), p_i, v_i)
        pos[:, i], vel[:, i] = p_i, v_i
    return pos, vel
