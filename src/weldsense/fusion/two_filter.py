r"""Two-filter smoother of the torch's orientation and the gyro bias, for offline processing.

The causal filter answers at time t with the data up to t: after the start it has to
learn the heading (and with it the work angle) from vision's weak side-view evidence,
and the gyro bias lags the torch's warming.  ``weldsense process`` has the whole pass,
so it runs the same filter a second time over the pass played backwards and combines
the two estimates at every sample (Fraser and Potter's two-filter smoother).

Backward filter: the same estimator, same settings, over the time-reversed pass.  With
τ = −t, the IMU samples in reverse order, each gyro sample the mean rate over the
interval that *ends* at its reversed instant (for interval-mean gyros, sample k+1 of
the forward pass covers (t_k, t_{k+1}], which reversed ends at τ = −t_k):

    τ_j = −t_{N−1−j},   ω'_j = −ω̄_{N−j}   (ω'_0 = −ω̄_{N−1}),   f'_j = f_{N−j}

(instantaneous gyros: ω'_j = −ω_{N−1−j}, f'_j = f_{N−1−j}).  The orientation is the same
physical q_WT; dq/dτ = −dq/dt is what −ω integrates.  The measured rate −ω̄ = −ω − b
carries the bias −b, so the backward bias is b_b = −b'; frames keep their content at
τ = −t_capture.  The backward filter starts at the forward filter's final orientation
with its own prior covariance (see :func:`smooth_orientation`), and it does not use the
frames the forward filter's χ² gate rejected (:func:`gate_rejected`).

Combination at each sample, in the filter's error coordinates (q = q̂ ⊗ exp(δθ/2), δθ
in T; P_f, P_b the two filters' δθ covariances, C_f, C_b their δb covariances):

    δ = 2 log(q_f* ⊗ q_b)
    δ_s = P_f (P_f + P_b)⁻¹ δ,                q_s = q_f ⊗ exp(δ_s / 2)
    b_s = b_f + C_f (C_f + C_b)⁻¹ (b_b − b_f)

(the information-weighted mean (P_f⁻¹ + P_b⁻¹)⁻¹ (P_f⁻¹ x_f + P_b⁻¹ x_b) written with one
inverse of a sum, which stays finite when one filter is sure).  The cross-covariance
between δθ and δb, and the one frame both filters used at the instant itself, are
neglected.

Where a filter has not yet fixed its heading from vision (its ``INIT`` level below 2)
its heading is only the start-of-pass convention, not comparable with the other's:
the smoother then takes the other filter alone, or the forward filter's when neither
has a heading (no vision: IMU-only processing is left exactly as the causal filter).

:func:`combine` is the compiled per-row loop, :func:`combine_reference` the same in numpy;
a test checks that both agree.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from ..geometry import quaternion as quat
from ..geometry.quaternion_nb import exp_s, mul_s, normalize_s
from ..geometry.sym3_nb import inv_sym3_s, mul_sym3_s
from . import layout as L


def reverse_imu(t, gyr, acc, interval_mean: bool = True):
    """(τ, ω', f') of the pass played backwards (see the module docstring)."""
    t = np.asarray(t, float)
    gyr = np.asarray(gyr, float)
    acc = np.asarray(acc, float)
    tau = -t[::-1].copy()
    if interval_mean and len(t) > 1:
        idx = np.concatenate([[len(t) - 1], np.arange(len(t) - 1, 0, -1)])
    else:
        idx = np.arange(len(t) - 1, -1, -1)
    return tau, np.ascontiguousarray(-gyr[idx]), np.ascontiguousarray(acc[idx])


def _reversed_span(t, gyr, acc, lo, hi, interval_mean, tau, g, a):
    """Samples lo..hi−1 of :func:`reverse_imu`'s pass written into ``tau``, ``g``, ``a``
    (buffers of at least hi − lo rows): the same numbers without the whole reversed copy."""
    n = len(t)
    m = hi - lo
    np.negative(t[n - hi : n - lo][::-1], out=tau[:m])
    if interval_mean and n > 1:
        # ω'_j = −ω̄_{N−j} (j >= 1), ω'_0 = −ω̄_{N−1}
        j0 = lo
        if lo == 0:
            g[0] = -gyr[n - 1]
            a[0] = acc[n - 1]
            j0 = 1
        if hi > j0:
            np.negative(gyr[n - hi + 1 : n - j0 + 1][::-1], out=g[j0 - lo : m])
            a[j0 - lo : m] = acc[n - hi + 1 : n - j0 + 1][::-1]
    else:
        np.negative(gyr[n - hi : n - lo][::-1], out=g[:m])
        a[:m] = acc[n - hi : n - lo][::-1]


def reverse_rows(rows, rejected=None):
    """Observation rows (layout O_*) of the reversed pass: τ = −t_capture, in τ order.

    ``rejected`` (bool per row, forward order): frames the causal filter's gate rejected,
    which the backward filter then counts as frames without a usable observation
    (:func:`gate_rejected`)."""
    rows = np.asarray(rows, float)
    out = rows[::-1].copy()
    out[:, L.O_T] = -out[:, L.O_T]
    if rejected is not None:
        r = np.asarray(rejected, bool)[::-1]
        out[r, L.O_KIND] = 0.0
        out[r, L.O_QUAL] = 0.0
    return np.ascontiguousarray(out)


def gate_rejected(diag):
    """The frames the causal filter's χ² gate rejected, from its per-frame diagnostics
    (layout D_*): not used, with an innovation tried (D_NIS finite) — not the frames of too
    low a quality nor the ambiguous marker frames its prediction could not resolve
    (D_BRANCH −1), which the backward filter, with its own prediction, may still use.

    The backward filter starts at the end of the pass, uncertain of its heading (its own
    prior): a run of wrong frames there (a far marker's pose locked on its other IPPE
    solution, 7° off, for the last second of a 0.7 m pass, which the causal filter rejected
    at NIS 17–29) would pass its gate and pull the smoothed work angle 2° off over the six
    seconds before.  An outlier to the filter that knew more is one to the smoother."""
    d = np.asarray(diag, float)
    if d.ndim != 2 or len(d) == 0:
        return np.zeros(len(d), bool)
    return (d[:, L.D_USED] == 0.0) & np.isfinite(d[:, L.D_NIS]) & ~(d[:, L.D_BRANCH] == -1.0)


def _blocks(p_diag, p_off, first: int):
    """(N, 3, 3) symmetric blocks from the diagonal (offset ``first``) and the 3 off-diagonals."""
    n = len(p_diag)
    M = np.empty((n, 3, 3))
    for i in range(3):
        M[:, i, i] = p_diag[:, first + i]
    for k, (i, j) in enumerate(((0, 1), (0, 2), (1, 2))):
        M[:, i, j] = M[:, j, i] = p_off[:, k]
    return M


@dataclass
class Smoothed:
    q_WT: np.ndarray  # (N, 4)
    gyro_bias_T: np.ndarray  # (N, 3) rad/s, in T
    source: np.ndarray  # (N,) int8: 0 forward only, 1 backward only, 2 both combined


def combine_reference(fwd: np.ndarray, bwd: np.ndarray) -> Smoothed:
    """The smoothed orientation and bias at every sample, in plain numpy (what
    :func:`combine`'s compiled loop computes row by row).

    ``fwd``: the forward filter's output rows (layout R_*), ``bwd``: the backward filter's
    rows already put back in forward time order (row k of both at the same instant).
    """
    qf = fwd[:, L.R_Q : L.R_Q + 4]
    qb = bwd[:, L.R_Q : L.R_Q + 4]
    bf = fwd[:, L.R_BG : L.R_BG + 3]
    bb = -bwd[:, L.R_BG : L.R_BG + 3]
    has_f = fwd[:, L.R_INIT] >= 2.0
    has_b = bwd[:, L.R_INIT] >= 2.0
    both = has_f & has_b
    only_b = has_b & ~has_f
    Pf = _blocks(fwd[:, L.R_PDIAG : L.R_PDIAG + 9], fwd[:, L.R_POFF : L.R_POFF + 3], 0)
    Pb = _blocks(bwd[:, L.R_PDIAG : L.R_PDIAG + 9], bwd[:, L.R_POFF : L.R_POFF + 3], 0)
    Cf = _blocks(fwd[:, L.R_PDIAG : L.R_PDIAG + 9], fwd[:, L.R_POFF + 3 : L.R_POFF + 6], 3)
    Cb = _blocks(bwd[:, L.R_PDIAG : L.R_PDIAG + 9], bwd[:, L.R_POFF + 3 : L.R_POFF + 6], 3)
    # rows where a filter has no heading may hold anything: give the sum a harmless value there
    eye = np.eye(3)
    Pf[~both], Pb[~both], Cf[~both], Cb[~both] = eye, eye, eye, eye
    # δ = 2 log(q_f* ⊗ q_b);  δ_s = P_f (P_f + P_b)⁻¹ δ;  q_s = q_f ⊗ exp(δ_s/2)
    d = 2.0 * quat.log(quat.normalize(quat.multiply(quat.conjugate(qf), qb)))
    d[~both] = 0.0
    ds = np.einsum("nij,nj->ni", Pf, np.linalg.solve(Pf + Pb, d[..., None])[..., 0])
    q = quat.normalize(quat.multiply(qf, quat.exp(0.5 * ds)))
    # b_s = b_f + C_f (C_f + C_b)⁻¹ (b_b − b_f)
    db = np.where(both[:, None], bb - bf, 0.0)
    b = bf + np.einsum("nij,nj->ni", Cf, np.linalg.solve(Cf + Cb, db[..., None])[..., 0])
    q = np.where(only_b[:, None], qb, np.where(both[:, None], q, qf))
    b = np.where(only_b[:, None], bb, b)
    source = np.where(both, 2, np.where(only_b, 1, 0)).astype(np.int8)
    return Smoothed(q_WT=q, gyro_bias_T=b, source=source)


@njit(cache=True, inline="always")
def _combine_one(f, r, q_out, b_out, k):
    """Row k of the smoothed output from the forward row f and the backward row r (the
    equations of the module docstring); returns the row's source (0, 1, 2)."""
    has_f = f[L.R_INIT] >= 2.0
    has_b = r[L.R_INIT] >= 2.0
    if has_b and not has_f:
        for i in range(4):
            q_out[k, i] = r[L.R_Q + i]
        for i in range(3):
            b_out[k, i] = -r[L.R_BG + i]
        return 1
    if not (has_f and has_b):
        for i in range(4):
            q_out[k, i] = f[L.R_Q + i]
        for i in range(3):
            b_out[k, i] = f[L.R_BG + i]
        return 0
    # δ = 2 log(q_f* ⊗ q_b), on the w >= 0 hemisphere
    fw, fx, fy, fz = f[L.R_Q], f[L.R_Q + 1], f[L.R_Q + 2], f[L.R_Q + 3]
    dw, dx, dy, dz = mul_s(fw, -fx, -fy, -fz, r[L.R_Q], r[L.R_Q + 1], r[L.R_Q + 2], r[L.R_Q + 3])
    dw, dx, dy, dz = normalize_s(dw, dx, dy, dz)
    if dw < 0.0:
        dw, dx, dy, dz = -dw, -dx, -dy, -dz
    # δ = g u with g = 2 atan2(|u|, w) / |u| (u the vector part); the two filters agree to
    # well under a degree, and for x = |u| / w < 0.01 the series 2 (1 − x²/3 + x⁴/5 − x⁶/7) / w
    # is exact to 1e-17 and spares the square root and the arctangent (per sample, per pass)
    sn2 = dx * dx + dy * dy + dz * dz
    if dw > 0.0 and sn2 < 1e-4 * dw * dw:
        rw = 1.0 / dw
        x2 = sn2 * rw * rw
        g = 2.0 * rw * (1.0 - x2 * (1.0 / 3.0 - x2 * (0.2 - x2 * (1.0 / 7.0))))
    else:
        sn = math.sqrt(sn2)
        g = 2.0 * math.atan2(sn, dw) / sn if sn > 1e-12 else 2.0
    d0, d1, d2 = g * dx, g * dy, g * dz
    # δ_s = P_f (P_f + P_b)⁻¹ δ
    pf = (f[L.R_PDIAG], f[L.R_POFF], f[L.R_POFF + 1], f[L.R_PDIAG + 1], f[L.R_POFF + 2], f[L.R_PDIAG + 2])
    pb = (r[L.R_PDIAG], r[L.R_POFF], r[L.R_POFF + 1], r[L.R_PDIAG + 1], r[L.R_POFF + 2], r[L.R_PDIAG + 2])
    i0, i1, i2, i3, i4, i5 = inv_sym3_s(pf[0] + pb[0], pf[1] + pb[1], pf[2] + pb[2], pf[3] + pb[3], pf[4] + pb[4],
                                        pf[5] + pb[5])
    x0, x1, x2 = mul_sym3_s(i0, i1, i2, i3, i4, i5, d0, d1, d2)
    s0, s1, s2 = mul_sym3_s(pf[0], pf[1], pf[2], pf[3], pf[4], pf[5], x0, x1, x2)
    # q_s = q_f ⊗ exp(δ_s/2)
    e = exp_s(0.5 * s0, 0.5 * s1, 0.5 * s2)
    w, x, y, z = mul_s(fw, fx, fy, fz, e[0], e[1], e[2], e[3])
    w, x, y, z = normalize_s(w, x, y, z)
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    q_out[k, 0], q_out[k, 1], q_out[k, 2], q_out[k, 3] = w, x, y, z
    # b_s = b_f + C_f (C_f + C_b)⁻¹ (b_b − b_f)
    cf = (f[L.R_PDIAG + 3], f[L.R_POFF + 3], f[L.R_POFF + 4], f[L.R_PDIAG + 4], f[L.R_POFF + 5], f[L.R_PDIAG + 5])
    cb = (r[L.R_PDIAG + 3], r[L.R_POFF + 3], r[L.R_POFF + 4], r[L.R_PDIAG + 4], r[L.R_POFF + 5], r[L.R_PDIAG + 5])
    v0 = -r[L.R_BG] - f[L.R_BG]
    v1 = -r[L.R_BG + 1] - f[L.R_BG + 1]
    v2 = -r[L.R_BG + 2] - f[L.R_BG + 2]
    i0, i1, i2, i3, i4, i5 = inv_sym3_s(cf[0] + cb[0], cf[1] + cb[1], cf[2] + cb[2], cf[3] + cb[3], cf[4] + cb[4],
                                        cf[5] + cb[5])
    x0, x1, x2 = mul_sym3_s(i0, i1, i2, i3, i4, i5, v0, v1, v2)
    s0, s1, s2 = mul_sym3_s(cf[0], cf[1], cf[2], cf[3], cf[4], cf[5], x0, x1, x2)
    b_out[k, 0] = f[L.R_BG] + s0
    b_out[k, 1] = f[L.R_BG + 1] + s1
    b_out[k, 2] = f[L.R_BG + 2] + s2
    return 2


@njit(cache=True)
def _combine_rows(fwd, bwd, q_out, b_out, src_out):
    """Row by row, the equations of the module docstring (see :func:`combine_reference`)."""
    for k in range(fwd.shape[0]):
        src_out[k] = _combine_one(fwd[k], bwd[k], q_out, b_out, k)


@njit(cache=True)
def _combine_chunk(fwd_rows, buf, lo, hi, n, stride, q_out, b_out, src_out):
    """The backward samples lo..hi−1 (their rows in ``buf``) combined in place with the
    forward output rows at the same instants: backward sample j is the instant of IMU
    sample m = n − 1 − j, forward output row m / stride where stride divides m."""
    if stride == 1:  # (no integer division per sample)
        for j in range(lo, hi):
            k = n - 1 - j
            src_out[k] = _combine_one(fwd_rows[k], buf[j - lo], q_out, b_out, k)
        return
    for j in range(lo, hi):
        m = n - 1 - j
        if m % stride != 0:
            continue
        k = m // stride
        src_out[k] = _combine_one(fwd_rows[k], buf[j - lo], q_out, b_out, k)


def combine(fwd: np.ndarray, bwd: np.ndarray) -> Smoothed:
    """The smoothed orientation and bias at every sample (compiled; the equations of the
    module docstring, :func:`combine_reference` the same in numpy).

    ``fwd``: the forward filter's output rows (layout R_*), ``bwd``: the backward filter's
    rows already put back in forward time order (row k of both at the same instant).
    """
    fwd = np.ascontiguousarray(fwd, dtype=float)
    bwd = np.ascontiguousarray(bwd, dtype=float)
    n = len(fwd)
    out = Smoothed(q_WT=np.empty((n, 4)), gyro_bias_T=np.empty((n, 3)), source=np.empty(n, np.int8))
    _combine_rows(fwd, bwd, out.q_WT, out.gyro_bias_T, out.source)
    return out


def smooth_orientation(estimator_factory, t, gyr, acc, obs_rows, fwd_rows, fwd_final_state, stride: int = 1,
                       interval_mean: bool = True, chunk: int = 65536, in_place: bool = False,
                       fwd_diag=None) -> Smoothed:
    """Run a fresh estimator (``estimator_factory()``, the forward filter's settings and
    geometry) over the reversed pass and combine it with the forward output rows
    ``fwd_rows`` (those of IMU samples 0, stride, 2·stride, …).

    The backward filter starts at the forward filter's final orientation
    (``fwd_final_state``, the state after the last sample) with its own prior covariance
    (tilt from gravity, heading σ ``init_heading_std``), so the two estimates stay
    independent.  Started from gravity and its own heading scan instead, it would
    linearise about the scan's heading — a side view's first frame fixes it only to a
    few degrees — and claim more than it knows while it learns the heading (measured:
    a 5° work-angle error where its covariance said 28° of heading, which pulled the
    combination 0.8° off).

    The backward run goes ``chunk`` samples at a time, each combined as it is done, so
    memory stays that of the forward output however long the recording.  With
    ``in_place`` the smoothed orientation and bias overwrite the forward rows' own
    (``fwd_rows`` must then be a C-contiguous float array, and the result's arrays are views
    of it): no second copy of them (an hour at 1 kHz is 200 MB of them, and a fresh
    allocation pays for touching every page).

    ``fwd_diag``: the forward filter's per-frame diagnostics; the frames its gate rejected
    are not used backward (:func:`gate_rejected`).
    """
    from .kernels import run_batch

    if in_place:
        if not (isinstance(fwd_rows, np.ndarray) and fwd_rows.dtype == np.float64 and fwd_rows.flags.c_contiguous):
            raise ValueError("in_place needs the forward rows as one C-contiguous float64 array")
        out_q, out_b = fwd_rows[:, L.R_Q : L.R_Q + 4], fwd_rows[:, L.R_BG : L.R_BG + 3]
    else:
        fwd_rows = np.ascontiguousarray(fwd_rows, dtype=float)
        out_q, out_b = fwd_rows[:, L.R_Q : L.R_Q + 4].copy(), fwd_rows[:, L.R_BG : L.R_BG + 3].copy()
    stride = max(1, int(stride))
    source = np.zeros(len(fwd_rows), np.int8)
    t = np.asarray(t, float)
    gyr = np.asarray(gyr, float)
    acc = np.asarray(acc, float)
    n = len(t)
    if n < 2:
        return Smoothed(q_WT=out_q, gyro_bias_T=out_b, source=source)
    est = estimator_factory()
    rejected = None
    if fwd_diag is not None and obs_rows is not None:
        if len(fwd_diag) != len(obs_rows):
            raise ValueError(f"fwd_diag has {len(fwd_diag)} rows for {len(obs_rows)} observation rows: "
                             "it must be the forward run's per-frame diagnostics of these observations")
        rejected = gate_rejected(fwd_diag)
    obs = reverse_rows(obs_rows, rejected) if obs_rows is not None and len(obs_rows) else np.zeros((0, L.N_OBS))
    diag = np.full((len(obs), L.N_DIAG), np.nan)
    # the reversed pass a chunk at a time (reused buffers: no reversed copy of the whole pass)
    m = min(chunk, n - 1) + 1
    tau, g, a = np.empty(m), np.empty((m, 3)), np.empty((m, 3))
    _reversed_span(t, gyr, acc, 0, 1, interval_mean, tau, g, a)
    est.update_imu(tau[0], g[0], a[0])  # tilt from gravity, the rest detector started
    f = np.asarray(fwd_final_state, float)
    st = est.s
    if f[L.INIT] >= 2.0:  # the forward filter's heading was fixed by vision: start there (no heading scan)
        st[L.Q : L.Q + 4] = f[L.Q : L.Q + 4]
        st[L.INIT] = 2.0
    # backward sample j is the instant t_{N−1−j}: forward output row k (sample k·stride) is
    # backward sample N−1−k·stride; sample 0 (the last instant) stays the forward filter's.
    # Frames captured before backward sample 1 are processed after it (one IMU period late).
    buf = np.empty((m - 1, L.N_ROW))
    j0 = 0
    for lo in range(1, n, chunk):
        hi = min(n, lo + chunk)
        # this chunk's samples and the next one's first instant (which frames go with it)
        _reversed_span(t, gyr, acc, lo, min(n, hi + 1), interval_mean, tau, g, a)
        t_next = tau[hi - lo] if hi < n else np.inf
        j1 = int(np.searchsorted(obs[:, L.O_T], t_next, side="left"))
        run_batch(st, est.c, tau[: hi - lo], g[: hi - lo], a[: hi - lo], obs[j0:j1], 1, buf[: hi - lo], diag[j0:j1])
        j0 = j1
        _combine_chunk(fwd_rows, buf, lo, hi, n, stride, out_q, out_b, source)
    return Smoothed(q_WT=out_q, gyro_bias_T=out_b, source=source)
