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

Robustness (the ``dropouts`` scenario: most frames lost to flash, occlusion, smoke):

* only *good* frames (quality ≥ 0.5, :attr:`Observation.is_good`) and only pairs of
  *neighbouring* frames enter (the frames at the edge of a dropout are the worst);
* the window fits are Huber M-estimates (IRLS), so an angle jump costs linearly;
* the search range is physical: a stamp is the frame's *arrival* time on the IMU
  clock, so the capture is earlier, never later — τ ∈ [0, max_offset_s] (0.2 s by
  default; no camera link we know of delivers later than 0.3 s);
* a confidence measure: ``quality`` (depth of the minimum), ``ambiguous`` (an F
  test of the best minimum against the best other one two frame intervals away; a
  periodic weave makes the cost periodic too) and ``std_s``, the standard error: the
  larger of the curvature's (Gauss–Newton, :func:`curvature_std`) and the
  delete-one-window jackknife's (:func:`jackknife_std`; windows that disagree, the
  error that remains once the frame noise has averaged out).  The pipeline reports an
  ambiguous, flat or vague curve in ``time_offset_method``/``time_offset_confident``
  instead of trusting it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit


@dataclass
class TimeOffset:
    offset_s: float  # capture time = stamp − offset_s
    cost_curve: np.ndarray  # (K, 2) [τ, normalised residual]
    n_pairs: int
    quality: float  # 1 − residual at the optimum / residual far from it (0 = no information)
    ambiguous: bool = False  # another, separate minimum of the cost is nearly as deep
    std_s: float = math.inf  # standard error of offset_s (s): curvature and window jackknife, the larger


def _second_minimum(taus, costs, sep_s):
    """Cost of the best local minimum at least ``sep_s`` from the global one (inf if none)."""
    y = np.where(np.isfinite(costs), np.asarray(costs, float), np.inf)
    i = int(np.argmin(y))
    lm = [j for j in range(len(y)) if (j == 0 or y[j] <= y[j - 1]) and (j == len(y) - 1 or y[j] <= y[j + 1])]
    other = [y[j] for j in lm if abs(taus[j] - taus[i]) >= sep_s and np.isfinite(y[j])]
    return min(other) if other else np.inf


def is_ambiguous(taus, costs, n_eff, n_par, sep_s, level=0.95):
    r"""True when another, separate minimum fits the data as well as the best one.

    The global minimum J₁ and the best local minimum J₂ at least ``sep_s`` from it
    (residual costs of the same n_eff observations with n_par parameters) are told
    apart by an F test of the extra residual:

        F = (J₂ − J₁) / (J₁ / (n_eff − n_par)),   ambiguous if F < F_{level}(1, n_eff − n_par).

    A flat curve (no motion) is ambiguous as well: every τ fits equally.
    """
    from scipy.stats import f as f_dist

    y = np.asarray(costs, float)
    if not np.isfinite(y).any():
        return True
    j1 = float(np.nanmin(y))
    dof = max(int(n_eff - n_par), 1)
    crit = float(f_dist.ppf(level, 1, dof))
    j2 = _second_minimum(taus, y, sep_s)
    if not j1 > 0:
        return False
    if float(np.nanmax(y)) - j1 < crit * j1 / dof:  # flat: no τ is better than another
        return True
    return bool(np.isfinite(j2) and (j2 - j1) / (j1 / dof) < crit)


def gyro_integral(t, gyr, interval_mean=True):
    r"""G(t_k) = ∫₀^{t_k} ω dt (N, 3), the gyro's integral at its own sample times.

    interval_mean (the simulator's and most MEMS IMUs' convention, FusionSettings
    ``gyro_interval_mean``): sample k is the mean rate over (t_{k−1}, t_k], so
        G(t_k) = Σ_{j ≤ k} ω_j (t_j − t_{j−1});
    else an instantaneous rate and the trapezoid Σ (ω_{j−1} + ω_j)/2 (t_j − t_{j−1}).
    The trapezoid over interval means lags by half a sample (2.5 ms at 200 Hz), which
    would shift the estimated offset by as much.
    """
    gyr = np.asarray(gyr, float)
    dt = np.diff(np.asarray(t, float))[:, None]
    inc = gyr[1:] * dt if interval_mean else 0.5 * (gyr[1:] + gyr[:-1]) * dt
    return np.vstack([np.zeros((1, 3)), np.cumsum(inc, axis=0)])


def _pairs_from_observations(observations, min_quality=0.5, max_gap_s=None):
    """Adjacent good frames -> (t_a, t_b, Δsignal (P, C)); signal = angle or pose rotation.

    Only pairs of *neighbouring* frames count: two good frames with a bad or missing one
    between them (gap > 1.5 median frame intervals unless ``max_gap_s`` is given) are
    not paired, because the frames at the edges of a flash, an occlusion or a lost
    track are the least trustworthy and the linear map c of a long interval is the
    least accurate.
    """
    from ..geometry import quaternion as quat

    items, t_all = [], []
    for it in observations:
        t, ob = it if isinstance(it, tuple) else ((it.t if it is not None else None), it)
        if t is not None:
            t_all.append(float(t))
        if ob is None or t is None or not (ob.quality >= min_quality):
            continue
        items.append((float(t), ob))
    items.sort(key=lambda x: x[0])
    if max_gap_s is None:
        dt_all = np.diff(np.unique(t_all))
        max_gap_s = 1.5 * float(np.median(dt_all)) if len(dt_all) else 0.2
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


#: Huber threshold in robust standard deviations (95 % efficiency for Gaussian residuals).
HUBER_K = 1.345


def _huber_rho(u, k=HUBER_K):
    r"""ρ(u) = u²/2 for |u| ≤ k, k|u| − k²/2 beyond (quadratic core, linear tails)."""
    a = np.abs(u)
    return np.where(a <= k, 0.5 * u * u, k * a - 0.5 * k * k)


def _cost(tau, t_imu, G, ta, tb, dsig, win, n_irls=4):
    r"""Σ_windows Σ_pairs σ_w² ρ(r/σ_w): the Huber cost of the window fits at offset τ
    (the numpy reference of the compiled :func:`_cost_nb` the search runs).

    r = Δsig − X c_w with X = [ΔG(τ), Δt]; c_w by iteratively reweighted least squares
    (weights w = min(1, k σ_w / |r|), σ_w = 1.4826 MAD(r) re-estimated every pass), so a
    frame whose angle jumped (a mis-detection that still passed the quality test) pulls
    the fit with a bounded force instead of a squared one.
    """
    Ga = np.column_stack([np.interp(ta - tau, t_imu, G[:, i]) for i in range(3)])
    Gb = np.column_stack([np.interp(tb - tau, t_imu, G[:, i]) for i in range(3)])
    X = np.column_stack([Gb - Ga, tb - ta])
    total = 0.0
    for idx in win:
        Xi = X[idx]
        Yi = dsig[idx]
        coef, *_ = np.linalg.lstsq(Xi, Yi, rcond=None)
        r = Yi - Xi @ coef
        for _ in range(n_irls):
            sig = 1.4826 * float(np.median(np.abs(r))) + 1e-12
            w = np.minimum(1.0, HUBER_K * sig / (np.abs(r) + 1e-300))
            sw = np.sqrt(w.min(axis=1))[:, None]  # one weight per frame pair
            coef, *_ = np.linalg.lstsq(Xi * sw, Yi * sw, rcond=None)
            r = Yi - Xi @ coef
        sig = 1.4826 * float(np.median(np.abs(r))) + 1e-12
        total += float(np.sum(sig * sig * _huber_rho(r / sig)))
    return total


@njit(cache=True, nogil=True)
def _cost_nb(tau, t_imu, G, ta, tb, dsig, w0, w1, n_irls, per):
    """:func:`_cost` compiled: the same window fits, windows as index ranges
    [w0[j], w1[j]) of the pairs (sorted by t_a); releases the GIL (the live processor runs
    it beside the tracker).  ``per`` (len(w0),) receives each window's cost (always an
    array: one compiled version serves every caller).
    tests/test_fusion_time_offset.py checks both agree."""
    n, m = dsig.shape
    X = np.empty((n, 4))
    for k in range(3):
        X[:, k] = np.interp(tb - tau, t_imu, G[:, k]) - np.interp(ta - tau, t_imu, G[:, k])
    X[:, 3] = tb - ta
    total = 0.0
    for j in range(len(w0)):
        Xi = np.ascontiguousarray(X[w0[j] : w1[j]])
        Yi = np.ascontiguousarray(dsig[w0[j] : w1[j]])
        rc = 2.220446049250313e-16 * max(Xi.shape[0], 4)
        coef = np.linalg.lstsq(Xi, Yi, rc)[0]
        r = Yi - Xi @ coef
        for _ in range(n_irls):
            sig = 1.4826 * np.median(np.abs(r)) + 1e-12
            sw = np.empty((Xi.shape[0], 1))
            for i in range(Xi.shape[0]):
                wmin = 1.0
                for c in range(m):
                    wmin = min(wmin, HUBER_K * sig / (abs(r[i, c]) + 1e-300))
                sw[i, 0] = math.sqrt(wmin)
            coef = np.linalg.lstsq(Xi * sw, Yi * sw, rc)[0]
            r = Yi - Xi @ coef
        sig = 1.4826 * np.median(np.abs(r)) + 1e-12
        cw = 0.0
        for i in range(r.shape[0]):
            for c in range(m):
                u = abs(r[i, c]) / sig
                rho = 0.5 * u * u if u <= HUBER_K else HUBER_K * u - 0.5 * HUBER_K * HUBER_K
                cw += sig * sig * rho
        per[j] = cw
        total += cw
    return total


def estimate_time_offset(t_imu, gyr, observations, max_offset_s=0.2, window_s=4.0, min_quality=0.5, min_offset_s=0.0,
                         interval_mean=True) -> TimeOffset:
    """Camera–IMU offset τ (s) with capture time = stamp − τ; see the module docstring.

    t_imu (N,) s, gyr (N, 3) rad/s in S, observations: Observation list or (stamp, obs) pairs;
    interval_mean: the gyro samples are interval means (:func:`gyro_integral`).
    Returns offset 0 with quality 0 when there is too little motion or too few frames.
    """
    from scipy.optimize import minimize_scalar

    t_imu = np.asarray(t_imu, float)
    G = gyro_integral(t_imu, gyr, interval_mean)
    ta, tb, dsig = _pairs_from_observations(observations, min_quality)
    keep = (ta - max_offset_s >= t_imu[0]) & (tb - min_offset_s <= t_imu[-1]) if len(ta) else np.zeros(0, bool)
    ta, tb, dsig = ta[keep], tb[keep], dsig[keep]
    if len(ta) < 30:
        return TimeOffset(0.0, np.zeros((0, 2)), int(len(ta)), 0.0)
    # windows of window_s, each with its own linear map c (view geometry changes slowly)
    wid = np.floor((ta - ta[0]) / window_s).astype(int)
    win = [np.flatnonzero(wid == w) for w in np.unique(wid)]
    win = [w for w in win if len(w) >= 8]
    sst = float(np.sum((dsig - dsig.mean(axis=0)) ** 2)) or 1.0
    # (the pairs are in t_a order: each window is a contiguous range)
    w0 = np.array([w[0] for w in win], np.int64)
    w1 = np.array([w[-1] + 1 for w in win], np.int64)
    G = np.ascontiguousarray(G)
    dsig = np.ascontiguousarray(dsig, dtype=float)

    scratch = np.empty(len(w0))

    def cost(x):
        return _cost_nb(float(x), t_imu, G, ta, tb, dsig, w0, w1, 4, scratch)

    taus = np.arange(min_offset_s, max_offset_s + 1e-12, 0.001)
    per = np.empty((len(taus), len(w0)))
    costs = np.array([_cost_nb(float(x), t_imu, G, ta, tb, dsig, w0, w1, 4, per[k]) for k, x in enumerate(taus)]) / sst
    i = int(np.argmin(costs))
    tau = _grid_argmin(taus, costs)
    res = minimize_scalar(
        cost,
        bounds=(tau - 0.002, tau + 0.002),
        method="bounded",
        options={"xatol": 1e-5},
    )
    if res.success and res.fun / sst <= costs[i] + 1e-12:
        tau = float(res.x)
    far = float(np.median(costs))
    q = float(np.clip(1.0 - costs[i] / far, 0.0, 1.0)) if far > 0 else 0.0
    # ambiguity: a second minimum ≥ 2 frame intervals away that the data cannot reject;
    # neighbouring increments share a frame, so only about half of them are independent
    sep = 2.0 * float(np.median(tb - ta))
    n_par = len(win) * 4 * dsig.shape[1]  # (c, β) per window and signal component
    n_eff = 0.5 * len(ta) * dsig.shape[1]
    amb = is_ambiguous(taus, costs, n_eff, n_par, sep_s=sep)
    std = max(curvature_std(taus, costs * sst, i, n_eff, n_par), jackknife_std(taus, per))
    return TimeOffset(tau, np.column_stack([taus, costs]), int(len(ta)), q, bool(amb), std)


def _grid_argmin(taus, y):
    """Minimum of a cost sampled on a uniform grid, refined by a parabola through its
    neighbours."""
    i = int(np.nanargmin(y))
    if 0 < i < len(taus) - 1:
        den = y[i - 1] - 2 * y[i] + y[i + 1]
        if den > 0:
            return float(taus[i] + 0.5 * (y[i - 1] - y[i + 1]) / den * (taus[1] - taus[0]))
    return float(taus[i])


def jackknife_std(taus, per):
    r"""Delete-one-window jackknife standard error of the offset.

    per (K, W): each window's cost on the grid.  τ̂₍ᵢ₎ minimises the cost without window
    i, and

        SE² = (W − 1)/W Σᵢ (τ̂₍ᵢ₎ − τ̄)²

    It catches what the curvature cannot: windows that disagree about the offset (the
    linear map of a window, the view, the motion), the error that dominates once the
    frame noise has averaged out.  inf with fewer than 3 windows.
    """
    W = per.shape[1]
    if W < 3:
        return math.inf
    tot = per.sum(axis=1)
    t_i = np.array([_grid_argmin(taus, tot - per[:, j]) for j in range(W)])
    return float(math.sqrt((W - 1) / W * np.sum((t_i - t_i.mean()) ** 2)))


def curvature_std(taus, J, i, n_eff, n_par, half_width=3):
    r"""Standard error of the offset from the cost's curvature at its minimum (Gauss–Newton).

    The cost is J(τ) = ½ Σ r² in its quadratic core, so J'' = Σ (∂r/∂τ)² and, with the
    residual variance σ² = 2 J_min / (n_eff − n_par) over the n_eff independent residuals,

        Var(τ̂) = σ² / J''.

    J'' is the second coefficient of a least-squares parabola through the grid points
    within ``half_width`` steps of the grid minimum i (the IRLS weights make single grid
    steps rough).  Returns inf when the curve is not convex there or too short.
    """
    lo, hi = max(0, i - half_width), min(len(taus), i + half_width + 1)
    x, y = np.asarray(taus[lo:hi], float), np.asarray(J[lo:hi], float)
    ok = np.isfinite(y)
    dof = n_eff - n_par
    if ok.sum() < 3 or dof <= 0:
        return math.inf
    a2 = float(np.polyfit(x[ok] - x[ok].mean(), y[ok], 2)[0])  # J ≈ a2 τ² + …, J'' = 2 a2
    if not a2 > 0:
        return math.inf
    sigma2 = 2.0 * float(np.nanmin(y)) / dof
    return math.sqrt(sigma2 / (2.0 * a2))


def refine_time_offset_filter(make_estimator, t_imu, gyr, acc, frames, lo, hi, step=0.004, segment_s=30.0):
    r"""τ refined in the filter: the offset whose vision innovations are smallest.

    For each τ on a grid over [max(lo, 0), hi] the estimator (``make_estimator()`` -> a
    fresh FusionEstimator) runs over the first ``segment_s`` of data with the frames at
    stamp − τ; the cost is the trimmed mean (95 %) of the squared innovations of the
    frames after the first quarter (the filter has converged by then).  A wrong τ makes
    the camera and the gyro disagree about *when* the torch turned, and every such
    disagreement shows in the innovations.  The search starts at 0: a stamp is the
    frame's *arrival* time, so the capture can only be earlier (τ ≥ 0).  The grid
    minimum is refined with a parabola through its neighbours and a bounded scalar search.

    Returns (τ or None, curve (K, 3) [τ, cost, fraction of the frames after the start
    that the filter used]).  A small used fraction means the vision was mostly lost or
    rejected: the innovations are then recovery transients and say little about τ.
    """
    from scipy.optimize import minimize_scalar

    from . import layout as L
    from .estimator import observations_to_rows

    lo = max(float(lo), 0.0)
    t_imu = np.asarray(t_imu, float)
    m = int(np.searchsorted(t_imu, t_imu[0] + segment_s))
    m = max(m, 2)
    ts, gs, as_ = t_imu[:m], np.asarray(gyr, float)[:m], np.asarray(acc, float)[:m]
    frames = [f for f in frames if f[0] <= ts[-1] + hi]
    t_start = ts[0] + 0.25 * (ts[-1] - ts[0])

    def run(tau):
        est = make_estimator()
        rows = observations_to_rows(frames, tau, noise_only=True)
        out = est.run(ts, gs, as_, rows, stride=max(1, m // 100))
        d = out.frame_diag
        inn = d[:, L.D_INNOV : L.D_INNOV + 3]
        fin = np.isfinite(inn[:, 0])
        late = out.frame_t > t_start
        ok = late & fin
        if ok.sum() < 20:  # few good frames after the start: use them all
            ok = fin
        n_late = max(int(np.sum(late & (out.frame_t <= ts[-1]))), 1)
        used = float(np.nansum(d[late, L.D_USED])) / n_late
        if ok.sum() < 8:
            return np.inf, used
        e = np.sort(np.nansum(inn[ok] * inn[ok], axis=1))
        return float(np.mean(e[: int(0.95 * len(e))])), used

    def cost(tau):
        return run(tau)[0]

    taus = np.arange(lo, hi + 1e-12, step)
    cu = np.array([run(x) for x in taus]).reshape(-1, 2)
    costs = cu[:, 0]
    curve = np.column_stack([taus, cu])
    if not np.isfinite(costs).any():
        return None, curve
    i = int(np.nanargmin(costs))
    tau = _grid_argmin(taus, costs)
    res = minimize_scalar(cost, bounds=(max(lo, tau - step), tau + step), method="bounded", options={"xatol": 2e-4})
    if res.success and res.fun <= costs[i]:
        tau = float(res.x)
    return tau, curve


def choose_time_offset(tau_filter, used_fraction, tau_cc, cc_quality, cc_ambiguous, cc_std_s=math.inf, min_used=0.5,
                       min_cc_quality=0.3, agree_s=0.01, confident_std_s=0.0015):
    """The offset to use, from the filter-innovation search and the cross-correlation.

    The filter's curve is trusted when the filter used at least ``min_used`` of the frames
    near its optimum (with vision mostly lost its innovations are recovery transients, not
    timing); else the cross-correlation when its quality is at least ``min_cc_quality`` and
    either agrees with the filter's curve within ``agree_s`` or its standard error
    ``cc_std_s`` is at most ``confident_std_s`` (the filter's innovations, with most frames
    lost, are recovery transients: a sharp cross-correlation outweighs them, a vague one
    that disagrees says the data cannot tell); else the filter's, flagged uncertain.  The
    cross-correlation is confident when it is not ambiguous and its standard error is at
    most ``confident_std_s``.  Returns (τ or None, method, confident).
    """
    if tau_filter is not None and used_fraction >= min_used:
        return float(tau_filter), "filter innovations", True
    agree = tau_filter is None or tau_cc is None or abs(float(tau_cc) - float(tau_filter)) <= agree_s
    if tau_cc is not None and cc_quality >= min_cc_quality and (agree or cc_std_s <= confident_std_s):
        confident = not cc_ambiguous and cc_std_s <= confident_std_s
        se = f"{1e3 * cc_std_s:.1f} ms" if math.isfinite(cc_std_s) else "unknown"
        why = " (ambiguous: several minima)" if cc_ambiguous else ("" if confident else f" (standard error {se}: uncertain)")
        return float(tau_cc), "cross-correlation" + why, confident
    if tau_filter is not None:
        return float(tau_filter), "filter innovations (few frames used: uncertain)", False
    return None, "none (too few good frames with motion)", False
