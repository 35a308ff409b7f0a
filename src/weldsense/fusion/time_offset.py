r"""The camera–IMU time offset, estimated from the data (frames arrive tens of ms late).

A frame stamped t_k was captured at t_k − τ on the IMU clock.  Over the interval
between two frames the vision angle changes by Δα_k; the gyro, integrated over the
same interval shifted by τ, gives ΔG_k(τ) = G(t_{k+1} − τ) − G(t_k − τ) with
G(t) = ∫ ω_S dt.  For small angles the change of the in-image axis angle is a linear
function of the body rotation, Δα ≈ cᵀ ΔG + β Δt (c depends on the slowly changing
view geometry, β absorbs the gyro bias), so for each τ we fit (c, β) by least squares
in windows of a few seconds and take the τ with the smallest residual.  This is a
cross-correlation of the vision angle rate with the gyro-derived rate of the same
angle that needs neither the mounting nor the heading.  The minimum over a 1 ms grid
is refined by a parabola through the three smallest points and then by a bounded
scalar search (the cost is exact at any τ because G is interpolated).

Marker mode uses the three components of the pose rotation increments instead of the
single angle (each with its own c).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class TimeOffset:
    offset_s: float  # capture time = stamp − offset_s
    cost_curve: np.ndarray  # (K, 2) [τ, normalised residual]
    n_pairs: int
    quality: float  # 1 − residual at the optimum / residual far from it (0 = no information)


def _gyro_integral(t, gyr):
    dt = np.diff(t)
    inc = 0.5 * (gyr[1:] + gyr[:-1]) * dt[:, None]
    return np.vstack([np.zeros((1, 3)), np.cumsum(inc, axis=0)])


def _pairs_from_observations(observations, min_quality=0.5, max_gap_s=0.2):
    """Consecutive good frames -> (t_a, t_b, Δsignal (P, C)); signal = angle or pose rotation."""
    from ..geometry import quaternion as quat

    items = []
    for it in observations:
        t, ob = it if isinstance(it, tuple) else ((it.t if it is not None else None), it)
        if ob is None or t is None or not (ob.quality >= min_quality):
            continue
        items.append((float(t), ob))
    items.sort(key=lambda x: x[0])
    use_pose = len(items) > 0 and sum(ob.pose_WT is not None for _, ob in items) > 0.5 * len(items)
    ta, tb, d = [], [], []
    for (t0, o0), (t1, o1) in zip(items[:-1], items[1:], strict=False):
        if t1 - t0 > max_gap_s or t1 <= t0:
            continue
        if use_pose:
            if o0.pose_WT is None or o1.pose_WT is None:
                continue
            q0 = quat.from_matrix(np.asarray(o0.pose_WT)[:3, :3])
            q1 = quat.from_matrix(np.asarray(o1.pose_WT)[:3, :3])
            d.append(quat.to_rotvec(quat.multiply(q1, quat.conjugate(q0))))
        else:
            da = (o1.angle_rad - o0.angle_rad + np.pi) % (2 * np.pi) - np.pi
            d.append([da])
        ta.append(t0)
        tb.append(t1)
    if not d:
        return np.zeros(0), np.zeros(0), np.zeros((0, 1))
    return np.array(ta), np.array(tb), np.array(d, dtype=float)


def _cost(tau, t_imu, G, ta, tb, dsig, win):
    Ga = np.column_stack([np.interp(ta - tau, t_imu, G[:, i]) for i in range(3)])
    Gb = np.column_stack([np.interp(tb - tau, t_imu, G[:, i]) for i in range(3)])
    X = np.column_stack([Gb - Ga, tb - ta])
    ssr = 0.0
    for idx in win:
        Xi = X[idx]
        Yi = dsig[idx]
        coef, *_ = np.linalg.lstsq(Xi, Yi, rcond=None)
        r = Yi - Xi @ coef
        ssr += float(np.sum(r * r))
    return ssr


def estimate_time_offset(t_imu, gyr, observations, max_offset_s=0.2, window_s=4.0, min_quality=0.5) -> TimeOffset:
    """Camera–IMU offset τ (s) with capture time = stamp − τ; see the module docstring.

    t_imu (N,) s, gyr (N, 3) rad/s in S, observations: Observation list or (stamp, obs) pairs.
    Returns offset 0 with quality 0 when there is too little motion or too few frames.
    """
    from scipy.optimize import minimize_scalar

    t_imu = np.asarray(t_imu, float)
    G = _gyro_integral(t_imu, np.asarray(gyr, float))
    ta, tb, dsig = _pairs_from_observations(observations, min_quality)
    keep = (ta - max_offset_s >= t_imu[0]) & (tb + max_offset_s <= t_imu[-1]) if len(ta) else np.zeros(0, bool)
    ta, tb, dsig = ta[keep], tb[keep], dsig[keep]
    if len(ta) < 30:
        return TimeOffset(0.0, np.zeros((0, 2)), int(len(ta)), 0.0)
    # windows of window_s, each with its own linear map c (view geometry changes slowly)
    wid = np.floor((ta - ta[0]) / window_s).astype(int)
    win = [np.flatnonzero(wid == w) for w in np.unique(wid)]
    win = [w for w in win if len(w) >= 8]
    sst = float(np.sum((dsig - dsig.mean(axis=0)) ** 2)) or 1.0
    taus = np.arange(-max_offset_s, max_offset_s + 1e-12, 0.001)
    costs = np.array([_cost(x, t_imu, G, ta, tb, dsig, win) for x in taus]) / sst
    i = int(np.argmin(costs))
    tau = float(taus[i])
    if 0 < i < len(taus) - 1:
        y0, y1, y2 = costs[i - 1], costs[i], costs[i + 1]
        den = y0 - 2 * y1 + y2
        if den > 0:
            tau = float(taus[i] + 0.5 * (y0 - y2) / den * 0.001)
    res = minimize_scalar(
        lambda x: _cost(x, t_imu, G, ta, tb, dsig, win),
        bounds=(tau - 0.002, tau + 0.002),
        method="bounded",
        options={"xatol": 1e-5},
    )
    if res.success and res.fun / sst <= costs[i] + 1e-12:
        tau = float(res.x)
    far = float(np.median(costs))
    q = float(np.clip(1.0 - costs[i] / far, 0.0, 1.0)) if far > 0 else 0.0
    return TimeOffset(tau, np.column_stack([taus, costs]), int(len(ta)), q)


def refine_time_offset_filter(make_estimator, t_imu, gyr, acc, frames, lo, hi, step=0.004, segment_s=30.0):
    r"""τ refined in the filter: the offset whose vision innovations are smallest.

    For each τ on a grid over [lo, hi] the estimator (``make_estimator()`` -> a fresh
    FusionEstimator) runs over the first ``segment_s`` of data with the frames at
    stamp − τ; the cost is the trimmed mean (95 %) of the squared innovations of the
    frames after the first quarter (the filter has converged by then).  A wrong τ makes
    the camera and the gyro disagree about *when* the torch turned, and every such
    disagreement shows in the innovations.  The grid minimum is refined with a parabola
    through its neighbours and a bounded scalar search.
    """
    from scipy.optimize import minimize_scalar

    from . import layout as L
    from .estimator import observations_to_rows

    t_imu = np.asarray(t_imu, float)
    m = int(np.searchsorted(t_imu, t_imu[0] + segment_s))
    m = max(m, 2)
    ts, gs, as_ = t_imu[:m], np.asarray(gyr, float)[:m], np.asarray(acc, float)[:m]
    frames = [f for f in frames if f[0] <= ts[-1] + hi]
    t_start = ts[0] + 0.25 * (ts[-1] - ts[0])

    def cost(tau):
        est = make_estimator()
        rows = observations_to_rows(frames, tau)
        out = est.run(ts, gs, as_, rows, stride=max(1, m // 100))
        d = out.frame_diag
        inn = d[:, L.D_INNOV : L.D_INNOV + 3]
        e = np.nansum(inn * inn, axis=1)
        fin = np.isfinite(inn[:, 0])
        ok = (out.frame_t > t_start) & fin
        if ok.sum() < 20:  # few good frames after the start: use them all
            ok = fin
        e = np.sort(e[ok])
        if len(e) < 8:
            return np.inf
        return float(np.mean(e[: int(0.95 * len(e))]))

    taus = np.arange(lo, hi + 1e-12, step)
    costs = np.array([cost(x) for x in taus])
    if not np.isfinite(costs).any():
        return None, np.column_stack([taus, costs])
    i = int(np.nanargmin(costs))
    tau = float(taus[i])
    if 0 < i < len(taus) - 1:
        y0, y1, y2 = costs[i - 1], costs[i], costs[i + 1]
        den = y0 - 2 * y1 + y2
        if den > 0:
            tau = float(taus[i] + 0.5 * (y0 - y2) / den * step)
    res = minimize_scalar(cost, bounds=(tau - step, tau + step), method="bounded", options={"xatol": 2e-4})
    if res.success and res.fun <= costs[i]:
        tau = float(res.x)
    return tau, np.column_stack([taus, costs])
