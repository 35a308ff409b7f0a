"""The welding quantities of DESIGN.md §3, computed from q_WT and the tip position.

World W: Z up, X = travel direction, origin on the joint line on the work surface.
Torch T: +Z_T points along the torch axis from the handle toward the tip.

    a = R_WT [0, 0, 1]      unit pointing direction in W
    b = -a
    travel angle = asin(a_x)            > 0 push, < 0 drag
    work angle   = atan2(b_z, b_y)      90° = perpendicular to the work seen along X
    tip height   = p_z
    CTWD         = p_z / (-a_z)         distance to the surface along the axis
    aim          = p_y
    travel speed = d(p_x)/dt, causal smoothing window <= 0.5 s

Everything here is SI (rad, m, m/s); the ``*_deg`` / ``*_mm`` conversion happens
at the edges.
"""

from __future__ import annotations

import numpy as np

from . import quaternion as quat

Z_T = np.array([0.0, 0.0, 1.0])


def pointing(q_WT):
    """a = R_WT e_z, shape (..., 3)."""
    q = np.asarray(q_WT, dtype=float)
    return quat.rotate(q, np.broadcast_to(Z_T, q.shape[:-1] + (3,)))


def travel_angle(q_WT):
    """asin(a_x) in rad; positive = push."""
    a = pointing(q_WT)
    return np.arcsin(np.clip(a[..., 0], -1.0, 1.0))


def work_angle(q_WT):
    """atan2(b_z, b_y) in rad with b = -a; π/2 = perpendicular seen along the weld axis."""
    b = -pointing(q_WT)
    return np.arctan2(b[..., 2], b[..., 1])


def tip_height(p_W):
    return np.asarray(p_W, dtype=float)[..., 2]


def ctwd(q_WT, p_W):
    """p_z / (-a_z); NaN when the torch does not point down (a_z >= 0)."""
    a = pointing(q_WT)
    down = -a[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.asarray(p_W, dtype=float)[..., 2] / down
    return np.where(down > 1e-6, out, np.nan)


def aim(p_W):
    return np.asarray(p_W, dtype=float)[..., 1]


def travel_speed(t, p_x, window_s=0.5, block=4096, min_span_s=0.0):
    """d(p_x)/dt smoothed causally: slope of a least-squares line over the last ``window_s``.

    The window is causal (only samples at or before t_k) and at most 0.5 s wide,
    as DESIGN.md §3 requires; the first samples use what history exists, NaN
    samples are left out.  A window whose valid samples span less than ``min_span_s``
    gives NaN (after a gap, two camera frames 33 ms apart turn a 1 px tip error into
    20 mm/s).  Per window, with S = n, St = Σt, Sx = Σx, ...:

        slope = (S·Σtx − Σt·Σx) / (S·Σt² − (Σt)²)

    evaluated with prefix sums in blocks whose time origin is re-based to the
    block's first sample, so the cancellation in the denominator stays small
    even for hour-long recordings.
    """
    t = np.asarray(t, dtype=float)
    x = np.asarray(p_x, dtype=float)
    if window_s > 0.5 + 1e-12:
        raise ValueError(f"travel speed window must be <= 0.5 s, got {window_s}")
    n = len(t)
    out = np.full(n, np.nan)
    lo_all = np.searchsorted(t, t - window_s, side="left")
    for b0 in range(0, n, block):
        b1 = min(n, b0 + block)
        s0 = lo_all[b0]  # first sample any window of this block needs
        tt = t[s0:b1] - t[s0]
        xx = x[s0:b1]
        ok = np.isfinite(xx)
        w = ok.astype(float)
        xz = np.where(ok, xx, 0.0)

        def cs(v):
            return np.concatenate([[0.0], np.cumsum(v)])

        S, St, Sx, Stt, Stx = cs(w), cs(w * tt), cs(xz), cs(w * tt * tt), cs(tt * xz)
        lo = lo_all[b0:b1] - s0
        hi = np.arange(b0, b1) - s0 + 1
        s = S[hi] - S[lo]
        st, sx = St[hi] - St[lo], Sx[hi] - Sx[lo]
        stt, stx = Stt[hi] - Stt[lo], Stx[hi] - Stx[lo]
        den = s * stt - st * st
        with np.errstate(divide="ignore", invalid="ignore"):
            slope = (s * stx - st * sx) / den
        good = (s >= 2) & (den > 1e-12 * np.maximum(s * stt, 1e-300))
        if min_span_s > 0.0:
            # the window's first valid sample (at or after its start) and last (at or before
            # its end), from running extremes of the valid samples' indices
            idx = np.arange(len(tt))
            last = np.maximum.accumulate(np.where(ok, idx, -1))[hi - 1]
            first = np.minimum.accumulate(np.where(ok, idx, len(tt))[::-1])[::-1][np.minimum(lo, len(tt) - 1)]
            span = np.where(first <= last, tt[np.clip(last, 0, None)] - tt[np.clip(first, 0, len(tt) - 1)], 0.0)
            good &= span >= min_span_s
        out[b0:b1] = np.where(good, slope, np.nan)
    return out


def travel_speed_from_velocity(t, v_x, window_s=0.5):
    """The travel speed of :func:`travel_speed` from a velocity signal instead of positions.

    A filter that estimates the tip velocity v_x (at the IMU rate) gives the same quantity
    as DESIGN §3's causal least-squares slope of p_x by taking that slope of the
    velocity's integral, so estimate and definition are smoothed alike:

        X_k = Σ_{j≤k} ½ (v_j + v_{j−1}) (t_j − t_{j−1})       (trapezoid, X_0 = 0)
        speed_k = travel_speed(t, X)_k                           (LS slope over window_s)

    which weighs v over the window with the parabola 6 s (W − s) / W³ (s: age).  Across
    samples where v_x is NaN, X is carried on with the mean of the velocities at the
    gap's edges, and the output is NaN there.
    """
    t = np.asarray(t, dtype=float)
    v = np.asarray(v_x, dtype=float)
    ok = np.isfinite(v)
    out = np.full(len(t), np.nan)
    if ok.sum() < 2:
        return out
    idx = np.flatnonzero(ok)
    vi = v[idx]
    ti = t[idx]
    # trapezoid between consecutive valid samples (a gap is bridged by its edges' mean)
    X = np.concatenate([[0.0], np.cumsum(0.5 * (vi[1:] + vi[:-1]) * np.diff(ti))])
    out[idx] = travel_speed(ti, X, window_s)
    return out


def torch_from_angles(travel, work, roll=0.0):
    """q_WT of a torch with the given travel and work angles (rad) and a roll about its axis.

    Inverse of :func:`travel_angle` / :func:`work_angle`: a = -b with
    b = (-sin τ, cos τ cos ω, cos τ sin ω), τ = travel, ω = work.  The torch's
    X_T is chosen horizontal-ish (perpendicular to a and to world Y where possible),
    then rotated by ``roll`` about Z_T.
    """
    tau = np.asarray(travel, dtype=float)
    om = np.asarray(work, dtype=float)
    b = np.stack([-np.sin(tau), np.cos(tau) * np.cos(om), np.cos(tau) * np.sin(om)], axis=-1)
    z = -b
    ref = np.broadcast_to(np.array([0.0, 1.0, 0.0]), z.shape)
    x = np.cross(ref, z)
    x /= np.linalg.norm(x, axis=-1, keepdims=True)
    y = np.cross(z, x)
    R = np.stack([x, y, z], axis=-1)  # columns: torch axes in W
    q = quat.from_matrix(R)
    roll = np.asarray(roll, dtype=float)
    return quat.multiply(q, quat.exp(np.stack([0 * roll, 0 * roll, 0.5 * roll], axis=-1)))
