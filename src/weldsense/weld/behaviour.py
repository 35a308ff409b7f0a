"""Welder behaviour (X3): weave, tremor, drift, habitual offset, sudden shifts and corrections.

The welder is modelled, per quantity x (travel/work angle, speed, CTWD, aim), as

    x(t) = target + offset + drift·(t - t_start)                  habit and fatigue
         + Σ_i ρ_i(t - t_i) [r_i + (Δ_i - r_i) e^{-max(t - t_i - T_i, 0)/τ_i}]   sudden shifts
           (ρ_i: the slip, a minimum-jerk rise 0 -> 1 over T_i s), corrected with τ_i
         + A_w sin(2π f_w t + φ_w)                                weave (aim, p_y)
         + tremor (6-12 Hz, angles) + noise

and :func:`analyse` estimates each term from one pass; the result is a
:class:`WelderModel`, "the welder's behaviour as a parameter of the system"
(METHODS.md X3), which a simulator or a predictor can take back.

Methods (all on the longest arc-on run, resampled to a uniform grid):

* weave: Welch PSD of the de-trended aim in 0.3-7 Hz; f_w = the peak (parabolic
  interpolation); A_w = sqrt(2 ∫ PSD) over f_w ± max(25 % f_w, 3 bins) — the
  amplitude of the sinusoid with that band power.
* tremor: the band power P of each angle over 6-12 Hz, less the noise floor seen at
  14-20 Hz, per 2 s segment, median over segments (a sudden shift does not count);
  amplitude = sqrt(2 P), RMS = sqrt(P).
* shifts: a windowed mean difference d(t) = mean(s[t, t+w]) - mean(s[t-w, t]) of
  the smoothed signal s; peaks of |d| above max(k·σ_d, ¼ band width) are
  change points; each is fitted with the rise-plus-first-order correction model above
  (variable projection: c, r, Δ linear; t_i, T_i and τ searched), time to correct
  (90 % of the return from the peak) = τ ln 10.  The slow wander of the hand
  (0.05-0.5 Hz, the band of a τ ≈ 1 s return) is what spoils τ, so the fit is done
  twice: first by least squares on 0.1 s block means; then, from what those fits
  leave over the pass, the wander's autocovariance r(l) is estimated and every shift
  refitted by generalised least squares with Σ = Toeplitz(r) (data and model whitened
  by L⁻¹, Σ = L Lᵀ).  Each τ gets an uncertainty: se(ln τ) = max(the fit's covariance
  s²(JᵀJ)⁻¹, a residual bootstrap that lays the fitted shift on the pass's own
  residual at other times and refits), a 95 % interval, and ``tau_resolved`` = False
  when se(ln τ) > 0.1: such a shift keeps its onset and size but gives no τ.
* drift and offset: a least-squares line through x over arc-on time outside the
  shift recovery windows: slope = drift, intercept at t_start - target = offset.
* correction (whole pass): an AR(1) model of the smoothed deviation sampled at
  10 Hz, e_{k+1} = φ e_k + ε, gives the return-to-target time constant
  τ_AR = -Δt / ln φ.
"""

from __future__ import annotations

from dataclasses import MISSING, asdict, dataclass, field

import numpy as np
from scipy import linalg, optimize, signal
from scipy.ndimage import uniform_filter1d

from .arc import arc_on as _arc_on
from .arc import runs, times_s
from .procedures import LABELS, QUANTITIES, load_procedure


@dataclass
class BehaviourSettings:
    """Parameters of :func:`analyse` (units in the names; bands in Hz).

    weave_band_hz = (0.3, 7.0); weave_min_amp_mm = 0.5 (smaller is not called a weave);
    weave_min_concentration = 0.35 (share of the weave-band power in the peak);
    tremor_band_hz = (6, 12); tremor_floor_band_hz = (14, 20); tremor_min_amp_deg = 0.15;
    shift_window_s = 0.15 (w of the step detector); shift_k = 5 (threshold in robust σ of d);
    shift_min_frac = 0.15 (minimum step as a fraction of the band width);
    shift_fit_s = 6 (fit window after a shift); shift_pre_s = 2 (baseline window before it:
    the baseline c trades off against τ, so slow wander in a short baseline biases τ);
    ar_rate_hz = 10; min_run_s = 3;
    speed_window_s = 0.5: the causal window the travel speed was smoothed with (DESIGN §3);
    the correction model is passed through the same filter before it is fitted to the speed
    (None: fit the step model to the speed as it is).
    Shift fit (see :func:`fit_correction`, :class:`NoiseModel`): shift_block_s = 0.1 (the fit
    works on means over 0.1 s blocks: tremor and noise average out, the fit is cheap);
    shift_gls = True (refit every shift by generalised least squares with the pass's own
    wander covariance); noise_acf_s = 10 (lags of that covariance, s; 0: an AR model of order
    <= noise_max_order = 8 by AIC instead); noise_skip_tau = 1 (the first τ after a shift's
    onset is not used to learn the wander); shift_boot = 12 (residual-bootstrap placements per
    shift, 0: none) every shift_boot_step_s = 0.5 s; shift_tau_max_rel_se = 0.1 (τ is called
    resolved when se(ln τ) <= 0.1, i.e. its 95 % interval is within about ±20 %);
    shift_refit = False (refit on a 5 τ window after the first fit: the ordinary-least-squares
    way to keep wander out, not needed with the GLS fit).
    """

    weave_band_hz: tuple[float, float] = (0.3, 7.0)
    weave_min_amp_mm: float = 0.5
    weave_min_concentration: float = 0.35
    tremor_band_hz: tuple[float, float] = (6.0, 12.0)
    tremor_floor_band_hz: tuple[float, float] = (14.0, 20.0)
    tremor_min_amp_deg: float = 0.15
    shift_window_s: float = 0.15
    shift_k: float = 5.0
    shift_min_frac: float = 0.15
    shift_fit_s: float = 6.0
    shift_pre_s: float = 2.0
    shift_refit: bool = False
    shift_block_s: float = 0.1
    shift_gls: bool = True
    shift_tau_max_rel_se: float = 0.1
    noise_max_order: int = 8
    noise_skip_tau: float = 1.0
    noise_acf_s: float = 10.0
    shift_boot: int = 12
    shift_boot_step_s: float = 0.5
    ar_rate_hz: float = 10.0
    min_run_s: float = 3.0
    speed_window_s: float | None = 0.5


@dataclass
class WelderModel:
    """The welder's behaviour as parameters (units in the names), per quantity where it applies."""

    weave_freq_hz: float | None = None
    weave_amp_mm: float | None = None
    tremor_freq_hz: float | None = None
    tremor_amp_deg: float | None = None
    drift_per_s: dict = field(default_factory=dict)  # quantity -> unit/s
    offset: dict = field(default_factory=dict)  # quantity -> unit
    correction_tau_s: dict = field(default_factory=dict)  # quantity -> s, median over its shifts
    ar1_tau_s: dict = field(default_factory=dict)  # quantity -> s, AR(1) return-to-target

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> WelderModel:
        return cls(**{k: d.get(k, v.default if v.default is not MISSING else v.default_factory())
                      for k, v in cls.__dataclass_fields__.items()})  # fmt: skip

    def shift_tau_s(self) -> float | None:
        """The welder's correction time constant: median over the quantities that have one."""
        v = [x for x in self.correction_tau_s.values() if x is not None]
        return float(np.median(v)) if v else None

    def feedback_dwell_s(self, lo: float = 0.3, hi: float = 1.5) -> float:
        """A feedback dwell matched to this welder: half the correction time constant, in [lo, hi] s.

        A welder who corrects a slip by themselves within τ should not be told to before
        about τ/2 has passed; one who does not correct (no τ) gets the shortest dwell.
        """
        tau = self.shift_tau_s()
        return float(np.clip(0.5 * tau, lo, hi)) if tau is not None else lo


# --------------------------------------------------------------------------- helpers


def _uniform(t, x, fs):
    """Resample (t, x) to a uniform grid at fs, interpolating over NaNs."""
    ok = np.isfinite(x)
    if ok.sum() < 2:
        return None, None
    tg = np.arange(t[ok][0], t[ok][-1], 1.0 / fs)
    return tg, np.interp(tg, t[ok], x[ok])


def _welch(x, fs, seg_s=8.0, average="mean"):
    n = len(x)
    nper = int(min(n, max(16, round(seg_s * fs))))
    return signal.welch(
        x, fs=fs, window="hann", nperseg=nper, detrend="linear", scaling="density", average=average
    )


def _peak_freq(f, P, lo, hi):
    """Frequency of the PSD maximum in [lo, hi], refined by a parabola through 3 bins (log power)."""
    sel = np.flatnonzero((f >= lo) & (f <= hi))
    if sel.size < 3:
        return None, None
    k = sel[np.argmax(P[sel])]
    if 0 < k < len(P) - 1 and np.all(P[k - 1 : k + 2] > 0):
        a, b, c = np.log(P[k - 1 : k + 2])
        den = a - 2 * b + c
        delta = 0.5 * (a - c) / den if den != 0 else 0.0
        delta = float(np.clip(delta, -0.5, 0.5))
    else:
        delta = 0.0
    return float(f[k] + delta * (f[1] - f[0])), int(k)


def _band_power(f, P, lo, hi):
    sel = (f >= lo) & (f <= hi)
    if sel.sum() < 1:
        return 0.0
    return (
        float(np.trapezoid(P[sel], f[sel]))
        if sel.sum() > 1
        else float(P[sel].sum() * (f[1] - f[0]))
    )


# --------------------------------------------------------------------------- weave and tremor


def weave(t, aim_mm, settings: BehaviourSettings | None = None) -> dict:
    """Weave frequency (Hz) and amplitude (mm) of the lateral tip position p_y."""
    s = settings or BehaviourSettings()
    out = {"detected": False, "frequency_hz": None, "amplitude_mm": None, "concentration": None}
    fs = _rate(t)
    tg, x = _uniform(np.asarray(t, float), np.asarray(aim_mm, float), fs)
    lo, hi = s.weave_band_hz
    if x is None or len(x) < 2 * fs / lo:
        return out
    f, P = _welch(x, fs)
    f0, k = _peak_freq(f, P, lo, min(hi, 0.45 * fs))
    if f0 is None:
        return out
    half = max(0.25 * f0, 3 * (f[1] - f[0]))
    p_peak = _band_power(f, P, f0 - half, f0 + half)
    p_all = _band_power(f, P, 0.5 * lo, min(hi, 0.45 * fs))
    amp = float(np.sqrt(2.0 * p_peak))
    conc = p_peak / p_all if p_all > 0 else 0.0
    out.update(frequency_hz=f0, amplitude_mm=amp, concentration=float(conc))
    out["detected"] = bool(amp >= s.weave_min_amp_mm and conc >= s.weave_min_concentration)
    return out


def tremor(t, angle_deg, settings: BehaviourSettings | None = None, average="robust") -> dict:
    """Tremor of one angle: band power over 6-12 Hz above the noise floor, amplitude and RMS (deg).

    ``average`` over the 2 s segments: "robust" (default) the mean of the segments below
    median + 5·(1.4826 MAD), "median", or "mean".
    """
    s = settings or BehaviourSettings()
    out = {"detected": False, "frequency_hz": None, "amplitude_deg": None, "rms_deg": None}
    fs = _rate(t)
    lo, hi = s.tremor_band_hz
    if fs < 2.2 * hi:
        out["note"] = f"sample rate {fs:.0f} Hz too low for the {lo:g}-{hi:g} Hz tremor band"
        return out
    tg, x = _uniform(np.asarray(t, float), np.asarray(angle_deg, float), fs)
    if x is None or len(x) < 2 * fs:
        return out
    # band power per 2 s segment, then a robust mean over segments: a sudden shift (a step,
    # broadband) spoils one or two segments, which stand far above the others and are left
    # out; a hand's tremor is several close frequencies that beat and a slowly varying
    # envelope, so its segment powers are skewed and their median is below its mean power
    nper = int(min(len(x), round(2.0 * fs)))
    f, _tt, S = signal.spectrogram(x, fs=fs, window="hann", nperseg=nper, noverlap=nper // 2,
                                   detrend="linear", scaling="density")  # fmt: skip
    sel = (f >= lo) & (f <= hi)
    seg = np.trapezoid(S[sel], f[sel], axis=0)
    flo, fhi = s.tremor_floor_band_hz
    if fhi < 0.45 * fs:
        fsel = (f >= flo) & (f <= fhi)
        seg = seg - np.median(S[fsel], axis=0) * (hi - lo)
    med = float(np.median(seg))
    if average == "median":
        p = med
    elif average == "mean":
        p = float(np.mean(seg))
    else:
        mad = 1.4826 * float(np.median(np.abs(seg - med)))
        p = float(np.mean(seg[seg <= med + 5.0 * mad])) if mad > 0 else med
    p_band = max(p, 0.0)
    P = np.median(S, axis=1)
    f0, _ = _peak_freq(f, P, lo, hi)
    amp = float(np.sqrt(2.0 * p_band))
    out.update(frequency_hz=f0, amplitude_deg=amp, rms_deg=float(np.sqrt(p_band)))
    out["detected"] = bool(amp >= s.tremor_min_amp_deg)
    return out


def _rate(t):
    t = np.asarray(t, float)
    dt = np.diff(t)
    dt = dt[np.isfinite(dt) & (dt > 0)]
    return float(1.0 / np.median(dt)) if dt.size else 1.0


# --------------------------------------------------------------------------- shifts and corrections


def _smooth(x, fs, window_s):
    n = max(1, int(round(window_s * fs)))
    return uniform_filter1d(x, n, mode="nearest") if n > 1 else x


def _minimum_jerk(s):
    """Smooth 0 -> 1 movement profile 10 s³ - 15 s⁴ + 6 s⁵ on [0, 1], flat outside."""
    s = np.clip(s, 0.0, 1.0)
    return s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)


def _shift_columns(u, tau, rise):
    """Columns (h - e, e) of the shift model at u = t - t0 for a rise of ``rise`` s.

        ρ(u) = m(u / T_r)   (m: minimum-jerk 0 -> 1 profile; ρ = H(u) when T_r = 0)
        e(u) = ρ(u) exp(-max(u - T_r, 0)/τ),   h(u) = ρ(u)
    """
    h = (u >= 0).astype(float) if rise <= 0 else _minimum_jerk(u / rise)
    e = h * np.exp(-np.clip(u - max(rise, 0.0), 0, None) / tau)
    return h - e, e


@dataclass
class NoiseModel:
    """What is left of a quantity around a shift (wander, tremor, noise), as the shift fit sees it.

    The fit works on means over blocks of ``block`` samples (which average the tremor and
    the sensor noise away and make the fit cheap), and models what remains — mostly the
    slow wander of the hand — as an AR(p) process at the block rate:

        n_k = Σ_{j=1..p} a_j n_{k-j} + ε_k,   ε_k ~ N(0, σ²) white

    The shift fit is then generalised least squares: data and model columns both go
    through the whitening filter ε_k = n_k - Σ_j a_j n_{k-j} before the least squares, so
    the slow wander no longer counts as evidence for or against a time constant, and the
    parameter covariance σ² (JᵀJ)⁻¹ of the whitened fit is honest.  ``ar = ()`` is
    ordinary least squares on the block means.
    """

    block: int = 1
    ar: tuple = ()
    sigma: float | None = None  # innovation std ε (edge units), None: not estimated
    acf: tuple = ()  # autocovariance at block lags 0, 1, ... (used instead of ar when given)
    _chol: dict = field(default_factory=dict, repr=False, compare=False)

    def reduce(self, y):
        """Block means of y (n,) or (n, k), then the whitening filter."""
        m = max(1, int(self.block))
        nb = y.shape[0] // m
        yb = y[: nb * m].reshape(nb, m, *y.shape[1:]).mean(axis=1)
        if self.acf:
            # Σ = Toeplitz(r_0 .. r_{n-1}) = L Lᵀ;  whitened = L⁻¹ y
            L = self._chol.get(nb)
            if L is None:
                r = np.zeros(nb)
                k = min(nb, len(self.acf))
                r[:k] = self.acf[:k]
                L = linalg.cholesky(linalg.toeplitz(r), lower=True)
                self._chol[nb] = L
            return linalg.solve_triangular(L, yb, lower=True)
        p = len(self.ar)
        if p == 0:
            return yb
        # ε_k = n_k - Σ_j a_j n_{k-j}, k = p .. nb-1 (the conditional likelihood)
        out = yb[p:].copy()
        for j, a in enumerate(self.ar, 1):
            out -= a * yb[p - j : nb - j]
        return out


def _levinson(r, p_max):
    """Yule-Walker AR fits of orders 0..p_max from autocovariances r[0..p_max] (Levinson-Durbin).

    Returns [(a (p,), σ_p²)] for every order whose reflection coefficient stays inside
    (-1, 1) (a pooled autocovariance need not be positive definite).
    """
    a = np.zeros(0)
    v = float(r[0])
    out = [(a, v)]
    for p in range(1, p_max + 1):
        k = (r[p] - a @ r[p - 1 : 0 : -1]) / v if p > 1 else r[1] / v
        if not -1.0 < k < 1.0:
            break
        a = np.concatenate([a - k * a[::-1], [k]])
        v = v * (1.0 - k * k)
        out.append((a.copy(), float(v)))
    return out


def noise_model(t, resid, block_s=0.1, max_order=8, valid=None, acf_lags=0) -> NoiseModel:
    """AR(p) model (order by AIC) of a residual on a uniform grid, at the rate of blocks of block_s.

    ``valid`` (bool, same length) marks the samples to learn from (arc settling, shift
    recoveries left out); blocks with any invalid sample are gaps, and the autocovariance
    pooled over the lags that do not span a gap:

        r_l = Σ_k v_k v_{k+l} n_k n_{k+l} / Σ_k v_k v_{k+l},   AIC(p) = N ln σ_p² + 2p
    """
    t = np.asarray(t, float)
    x = np.asarray(resid, float)
    m = max(1, int(round(block_s * _rate(t))))
    ok = np.isfinite(x) if valid is None else (np.asarray(valid, bool) & np.isfinite(x))
    nb = x.size // m
    if nb < 4 * (max_order + 1):
        return NoiseModel(block=m)
    xb = np.where(ok, x, 0.0)[: nb * m].reshape(nb, m).mean(axis=1)
    vb = ok[: nb * m].reshape(nb, m).all(axis=1).astype(float)
    n_ok = int(vb.sum())
    if n_ok < 4 * (max_order + 1):
        return NoiseModel(block=m)
    y = (xb - (xb * vb).sum() / n_ok) * vb
    r = np.array(
        [(y[: nb - l] @ y[l:]) / max((vb[: nb - l] @ vb[l:]), 1.0) for l in range(max_order + 1)]
    )
    if r[0] <= 0:
        return NoiseModel(block=m)
    if acf_lags:
        # the pass's own wander: unbiased pooled autocovariance up to acf_lags blocks, tapered
        # (Tukey) and made positive definite by clipping its spectrum
        L = min(int(acf_lags), nb - 1)
        ra = np.array([(y[: nb - l] @ y[l:]) / max((vb[: nb - l] @ vb[l:]), 1.0) for l in range(L + 1)])
        ra *= 0.5 * (1 + np.cos(np.pi * np.arange(L + 1) / (L + 1)))
        S = np.fft.rfft(np.concatenate([ra, ra[-1:0:-1]])).real
        S = np.maximum(S, max(S.max(), 1e-30) * 1e-4)
        ra = np.fft.irfft(S, n=2 * L)[: L + 1]
        return NoiseModel(block=m, acf=tuple(float(v) for v in ra), sigma=float(np.sqrt(ra[0])))
    fits = _levinson(r, max_order)
    aic = [n_ok * np.log(v) + 2 * len(a) for a, v in fits]
    a, v = fits[int(np.argmin(aic))]
    return NoiseModel(block=m, ar=tuple(float(c) for c in a), sigma=float(np.sqrt(v)))


def fit_correction(
    t, x, t_guess, fit_s=6.0, pre_s=1.0, search_s=0.3, prefilter=None, free_residual=False,
    max_rise_s=0.5, noise: NoiseModel | None = None, prefilter_margin_s=1.0, max_rel_se=0.1,
    start=None, uncertainty=True,
):  # fmt: skip
    """Fit a shift and its correction around a shift near ``t_guess``:

        x = c + ρ(t - t0)[r + (Δ - r) exp(-max(t - t0 - T_r, 0)/τ)] + n(t)

    ρ is the slip itself: a smooth minimum-jerk movement from 0 to 1 over the rise time
    T_r (a human hand does not jump; T_r = 0 is the ideal step H), after which the
    welder's first-order correction returns it with τ. Δ is the size at the peak; n is
    the wander and noise of :class:`NoiseModel` (generalised least squares: data and
    model go through the same block means and whitening filter).

    ``x`` should have the slow drift removed already (see :func:`analyse`).
    Variable projection: for given (t0, T_r, τ) the model is linear in (c, r, Δ - r)
    and solved by least squares. First the step model (T_r = 0): t0 on a grid (one
    sample step, ±search_s) and τ by a bounded scalar minimisation; then (t0, T_r, ln τ)
    are refined together by Nelder-Mead from there (T_r in [0, max_rise_s]; 0 disables).
    ``prefilter(t, column)`` — a linear filter the measurement went through (e.g. the
    causal slope window of the travel speed, or the weave-period average of the aim) —
    is applied to each model column first (over the window widened by
    ``prefilter_margin_s`` each side, then cut back), so the fit sees the model exactly
    as the data were smoothed.

    Uncertainty: the covariance of all parameters from the whitened fit,
    cov = s² (JᵀJ)⁻¹ with s² = SSE/(n - k) and J the Jacobian of the whitened model, gives
    se(ln τ); tau_ci_s is the 95 % interval τ·exp(±1.96 se), and ``tau_resolved`` is
    False when se(ln τ) > max_rel_se (or τ sits on a search bound): the data cannot tell τ.
    Returns dict(t0 (onset), rise_s T_r, size Δ, residual r, tau_s, tau_se_s, tau_ci_s,
    tau_rel_se = se(ln τ), tau_resolved, rms) or None (tau_se_s, tau_ci_s and tau_rel_se
    are None when the covariance is singular; :func:`shifts` adds tau_rel_se_fit,
    tau_rel_se_boot and fit_s, the window after the onset).
    """
    t = np.asarray(t, float)
    x = np.asarray(x, float)
    nm = noise or NoiseModel()
    lo, hi = t_guess - pre_s - search_s, t_guess + fit_s
    margin = prefilter_margin_s if prefilter is not None else 0.0
    sel = (t >= lo - margin) & (t <= hi + margin) & np.isfinite(x)
    tt, xx = t[sel], x[sel]
    inner = (tt >= lo) & (tt <= hi)
    if inner.sum() < 10 * nm.block:
        return None
    dt = float(np.median(np.diff(tt)))
    cols0 = [np.ones_like(tt)]
    if prefilter is not None:
        cols0 = [prefilter(tt, c) for c in cols0]
    inner &= np.all(np.isfinite(np.stack(cols0, axis=1)), axis=1)
    y = nm.reduce(xx[inner])
    C = nm.reduce(np.stack([c[inner] for c in cols0], axis=1))
    if y.size < 6:
        return None
    tau_lo, tau_hi = 0.05, 60.0

    def design(t0, tau, rise):
        he, e = _shift_columns(tt - t0, tau, rise)
        cs = [he, e] if free_residual else [e]
        if prefilter is not None:
            cs = [prefilter(tt, c) for c in cs]
        return np.concatenate([C, nm.reduce(np.stack([c[inner] for c in cs], axis=1))], axis=1)

    def solve(t0, tau, rise=0.0):
        A = design(t0, tau, rise)
        # 2-3 well-scaled columns: the normal equations are exact enough and far cheaper than an SVD
        try:
            coef = np.linalg.solve(A.T @ A, A.T @ y)
        except np.linalg.LinAlgError:
            coef, *_ = np.linalg.lstsq(A, y, rcond=None)
        res = y - A @ coef
        return float(res @ res), coef

    best = None

    def search(grid):
        nonlocal best
        for t0 in grid:
            r = optimize.minimize_scalar(
                lambda lt, t0=t0: solve(t0, np.exp(lt))[0],
                bounds=(np.log(tau_lo), np.log(tau_hi)),
                method="bounded",
                options={"xatol": 1e-3},
            )
            if best is None or r.fun < best[0]:
                best = (r.fun, t0, float(np.exp(r.x)))

    if start is None:
        # coarse grid over ±search_s, then finer steps around the best coarse point
        step = max(dt, search_s / 8)
        search(np.arange(t_guess - search_s, t_guess + search_s + 1e-12, step))
        if step > dt:
            c0 = best[1]
            search(np.arange(c0 - step, c0 + step + 1e-12, max(dt, step / 4)))
        sse, t0, tau = best
        rise = 0.0
        starts = [(t0, 0.0), (t0 - 0.05, 0.1), (t0 - 0.1, 0.2)]
    else:  # a refit from a known answer (the bootstrap): Nelder-Mead from there only
        t0, rise, tau = start
        sse = solve(t0, tau, rise)[0]
        starts = [(t0, rise)]
    # a refit for the bootstrap needs ln τ to a few thousandths, not the first fit's 1e-3 in every parameter
    xatol, maxiter = (1e-3, 400) if start is None else (3e-3, 200)
    if max_rise_s > 0:
        # the step fit puts t0 inside the rise; start the rise a little before it
        def cost(p):
            t0_, rise_, lt = p
            if not (0.0 <= rise_ <= max_rise_s) or abs(t0_ - t_guess) > search_s + max_rise_s:
                return np.inf
            return solve(t0_, np.exp(np.clip(lt, np.log(tau_lo), np.log(tau_hi))), rise_)[0]

        for t0s, rs in starts:
            r_ = optimize.minimize(
                cost, [t0s, rs, np.log(tau)], method="Nelder-Mead",
                options={"xatol": xatol, "fatol": 1e-9 * max(sse, 1e-12), "maxiter": maxiter,
                         "initial_simplex": [[t0s, rs, np.log(tau)], [t0s + 0.03, rs, np.log(tau)],
                                             [t0s, rs + 0.05, np.log(tau)],
                                             [t0s, rs, np.log(tau) + 0.2]]},
            )  # fmt: skip
            if np.isfinite(r_.fun) and r_.fun < sse:
                sse = float(r_.fun)
                t0, rise = float(r_.x[0]), float(r_.x[1])
                tau = float(np.exp(np.clip(r_.x[2], np.log(tau_lo), np.log(tau_hi))))
    sse, coef = solve(t0, tau, rise)
    se = _log_tau_se(design, y, coef, sse, t0, tau, rise, max_rise_s) if uncertainty else np.nan
    c, size = coef[0], coef[-1]
    r = coef[1] if free_residual else 0.0
    on_bound = not (1.05 * tau_lo < tau < tau_hi / 1.05)
    return {
        "t0": float(t0),
        "rise_s": float(rise),
        "baseline": float(c),
        "size": float(size),
        "residual": float(r),
        "tau_s": float(tau),
        **_tau_interval(float(tau), se),
        "tau_resolved": bool(np.isfinite(se) and se <= max_rel_se and not on_bound),
        "time_to_correct_s": float(tau * np.log(10.0)),
        "rms": float(np.sqrt(sse / y.size)),
    }


def _bootstrap_tau(tg, res, e, inner, prefilter, kw, s):
    """Residual bootstrap of τ by placement: the fitted shift laid on this pass's own residual
    at other times, n*(t) = r(t + δ) (wander, tremor and noise as this welder made them),
    and fitted again; se_boot = std(ln τ*) over the placements δ (at least 1 s from 0, the
    window inside the searched run).  The shift's se(ln τ) becomes max(se_fit, se_boot), and
    its 95 % interval and ``tau_resolved`` follow.  Changes ``e`` in place.
    """
    fs = 1.0 / float(np.median(np.diff(tg)))
    e["tau_rel_se_fit"], e["tau_rel_se_boot"] = e["tau_rel_se"], None
    t0 = e["t"]
    lo, hi = t0 - s.shift_pre_s - 0.2, t0 + e["fit_s"]
    win = np.flatnonzero((tg >= lo - kw["prefilter_margin_s"]) & (tg <= hi + kw["prefilter_margin_s"]))
    if win.size < 10:
        return
    fit0 = dict(e, t0=t0)
    model = correction_curve(tg[win], fit0, prefilter)
    ok_pos = np.flatnonzero(inner)
    first, last = ok_pos[0], ok_pos[-1]
    step = max(1, int(round(s.shift_boot_step_s * fs)))
    deltas = [d for d in range(first - win[0], last - win[-1] + 1, step) if abs(d) >= fs]
    if len(deltas) > s.shift_boot:
        deltas = [deltas[i] for i in np.linspace(0, len(deltas) - 1, s.shift_boot).round().astype(int)]
    lt = []
    for d in deltas:
        sig = np.full(tg.size, np.nan)
        sig[win] = model + res[win + d]
        f = fit_correction(tg, sig, t0, fit_s=e["fit_s"], search_s=0.2, start=(t0, e["rise_s"], e["tau_s"]),
                           uncertainty=False, **kw)
        if f is not None:
            lt.append(np.log(f["tau_s"]))
    if len(lt) < 4 or e["tau_rel_se"] is None:
        return
    se_b = float(np.std(lt, ddof=1))
    e["tau_rel_se_boot"] = se_b
    se = max(e["tau_rel_se"], se_b)
    e.update(_tau_interval(e["tau_s"], se))
    e["tau_resolved"] = bool(e["tau_resolved"] and se <= s.shift_tau_max_rel_se)


def _tau_interval(tau, se):
    """se(ln τ) -> tau_rel_se, tau_se_s and the 95 % interval τ·exp(±1.96 se) (None: no bound)."""
    if se is None or not np.isfinite(se):
        return {"tau_rel_se": None, "tau_se_s": None, "tau_ci_s": None}
    return {
        "tau_rel_se": float(se),
        "tau_se_s": float(tau * se),
        "tau_ci_s": (float(tau * np.exp(-1.96 * se)), float(tau * np.exp(1.96 * se))),
    }


def _log_tau_se(design, y, coef, sse, t0, tau, rise, max_rise_s):
    """se(ln τ) of the whitened fit: cov = s² (JᵀJ)⁻¹, J = ∂(A(θ)β)/∂(β, t0, T_r, ln τ).

    T_r is left out when it sits on a bound of [0, max_rise_s] (it is not free there).
    The derivatives in (t0, T_r, ln τ) are central differences.
    """
    A = design(t0, tau, rise)
    k_lin = A.shape[1]
    free_rise = max_rise_s > 0 and 0.005 < rise < max_rise_s - 0.005
    h_t, h_l = 0.005, 0.01
    J = [A]
    J.append((design(t0 + h_t, tau, rise) @ coef - design(t0 - h_t, tau, rise) @ coef)[:, None] / (2 * h_t))
    if free_rise:
        J.append((design(t0, tau, rise + h_t) @ coef - design(t0, tau, rise - h_t) @ coef)[:, None] / (2 * h_t))
    J.append(
        (design(t0, tau * np.exp(h_l), rise) @ coef - design(t0, tau * np.exp(-h_l), rise) @ coef)[:, None]
        / (2 * h_l)
    )
    J = np.concatenate(J, axis=1)
    dof = y.size - J.shape[1]
    if dof <= 0:
        return float("inf")
    s2 = sse / dof
    try:
        cov = s2 * np.linalg.inv(J.T @ J)
    except np.linalg.LinAlgError:
        return float("inf")
    v = cov[-1, -1]
    return float(np.sqrt(v)) if v > 0 and np.isfinite(v) and k_lin > 0 else float("inf")


def correction_curve(t, fit, prefilter=None):
    """The fitted shift ρ(t - t0)[r + (Δ - r) exp(-max(t - t0 - T_r, 0)/τ)] on t (through ``prefilter``)."""
    u = np.asarray(t, float) - fit["t0"]
    he, e = _shift_columns(u, fit["tau_s"], fit.get("rise_s", 0.0))
    y = fit["residual"] * he + fit["size"] * e
    if prefilter is not None:
        y = np.nan_to_num(prefilter(np.asarray(t, float), y))
    return y


def shifts(
    t,
    x,
    band,
    settings: BehaviourSettings | None = None,
    smooth_s=0.1,
    trend=None,
    fit_smoothed=False,
    max_shifts: int = 20,
    noise: NoiseModel | None = None,
    return_residual: bool = False,
    start: list | None = None,
):
    """Sudden shifts of one quantity and the welder's correction of each (see module docstring).

    Shifts are peeled off one at a time, earliest first: detect change points on the
    residual, fit the earliest (its window ends before the next candidate), subtract
    the fitted correction, repeat — so shifts that overlap, or a correction's own
    return slope, do not fool the detector.
    ``trend`` (same length as x), when given, is subtracted before the corrections are fitted.
    ``smooth_s``: moving-average window of the detection signal (one weave period for the aim);
    ``fit_smoothed`` fits the corrections to that signal instead of the raw one (the same
    moving average is then applied to the model, so the smoothing does not bias size or τ).
    ``noise``: the wander model of the fit (:class:`NoiseModel`; None: ordinary least
    squares on block means of ``settings.shift_block_s``).
    The first and last max(1 s, 2w) + w of the run are not searched (arc start and stop).
    With ``return_residual``, returns (shifts, (t_grid, residual, valid)): what is left
    after the shifts, in the domain the fit works in, with the samples fit to learn a
    noise model from (``valid``: not the run's edges, not a shift's onset).
    """
    s = settings or BehaviourSettings()
    t = np.asarray(t, float)
    fs = _rate(t)
    x = np.asarray(x, float)
    if trend is not None:
        x = x - np.asarray(trend, float)
    tg, x = _uniform(t, x, fs)
    ws = s.shift_window_s
    pre = None
    margin = 0.0
    if band.quantity == "travel_speed" and s.speed_window_s:
        ws = max(ws, s.speed_window_s)  # the speed's own smoothing spreads a step over its window
        pre = _speed_filter(s.speed_window_s)
        margin = s.speed_window_s
    ws = max(ws, smooth_s)  # a detector shorter than the smoothing would see a blurred step
    guard = max(1.0, 2 * ws) + ws
    empty = ([], None) if return_residual else []
    if x is None or tg[-1] - tg[0] < 2 * guard + 2 * ws:
        return empty
    fpre = pre
    if fit_smoothed:
        n_sm = max(1, int(round(smooth_s * fs)))

        def fpre(tt, c, pre=pre):  # the measurement filter, then the detector's moving average
            c = pre(tt, c) if pre is not None else c
            return uniform_filter1d(c, n_sm, mode="nearest") if n_sm > 1 else c

        margin += smooth_s
    nm = noise or NoiseModel(block=max(1, int(round(s.shift_block_s * fs))))
    w = max(2, int(round(ws * fs)))
    n = len(x)
    inner = (tg >= tg[0] + guard) & (tg <= tg[-1] - guard)

    def detector(sig):
        # d_k = mean(s[k, k+w)) - mean(s[k-w, k)): a step of size Δ gives |d| ≈ |Δ| at its onset
        c = np.concatenate([[0.0], np.cumsum(sig)])
        k = np.arange(w, n - w)
        d = np.zeros(n)
        d[k] = (c[k + w] - c[k]) / w - (c[k] - c[k - w]) / w
        return d

    resid = x.copy()
    d0 = detector(_smooth(resid, fs, smooth_s))
    core = d0[w : n - w]
    sigma = 1.4826 * float(np.median(np.abs(core - np.median(core)))) if core.size else 0.0
    thr = max(s.shift_k * sigma, s.shift_min_frac * band.width)
    out: list[dict] = []
    done: list[float] = []  # times already explained or rejected
    search = max(ws, 0.2)
    kw = dict(pre_s=s.shift_pre_s, prefilter=fpre, noise=nm, prefilter_margin_s=margin + 0.05,
              max_rel_se=s.shift_tau_max_rel_se)  # fmt: skip
    for _ in range(max_shifts):
        xs = _smooth(resid, fs, smooth_s)
        d = detector(xs)
        peaks, _ = signal.find_peaks(
            np.where(inner, np.abs(d), 0.0), height=thr, distance=max(1, int(0.5 * fs))
        )
        cand = [tg[p] for p in peaks if all(abs(tg[p] - u) > 2 * ws for u in done)]
        if not cand:
            break
        tp = cand[0]
        later = [u for u in cand[1:] if u > tp + search]
        room = (later[0] - search - tp) if later else s.shift_fit_s
        fit_s = float(np.clip(room, 0.5, s.shift_fit_s))
        sig = xs if fit_smoothed else resid
        near = [e for e in (start or []) if abs(e["t"] - tp) <= search]
        st = (near[0]["t"], near[0]["rise_s"], near[0]["tau_s"]) if near else None
        # (a shift an earlier pass fitted: Nelder-Mead from there, no grid search)
        fit = fit_correction(tg, sig, tp, fit_s=fit_s, search_s=search, start=st, **kw)
        if fit is not None:
            fit["fit_s"] = fit_s
        if fit is not None and s.shift_refit:  # refit on a window matched to the correction
            fit_s2 = float(np.clip(5.0 * fit["tau_s"], 1.5, fit_s))
            fit2 = fit_correction(tg, sig, fit["t0"], fit_s=fit_s2, search_s=min(search, 0.1), **kw)
            if fit2 is not None:
                fit = dict(fit2, fit_s=fit_s2)
        done.append(tp)
        if (
            fit is None
            or not (thr <= abs(fit["size"]) <= 20.0 * band.width)
            or not (tg[0] + guard - search <= fit["t0"] <= tg[-1] - guard)
        ):
            continue
        resid = resid - correction_curve(tg, fit, pre)  # the raw residual: unsmoothed model
        done.append(fit["t0"])
        fit["t"] = fit.pop("t0")
        fit["quantity"] = band.quantity
        out.append(fit)
    out.sort(key=lambda e: e["t"])
    res = _smooth(resid, fs, smooth_s) if fit_smoothed else resid
    if noise is not None and s.shift_boot > 0:
        for e in out:
            _bootstrap_tau(tg, res, e, inner, fpre, kw, s)
    if not return_residual:
        return out
    valid = (tg >= tg[0] + guard) & (tg <= tg[-1] - guard)
    for e in out:  # the onset and the first τ of a shift: what a misfit would leave
        valid &= ~((tg >= e["t"] - 0.2 - margin) & (tg <= e["t"] + e["rise_s"] + s.noise_skip_tau * e["tau_s"]))
    return out, (tg, res, valid)


def _speed_filter(window_s):
    """The travel speed's smoothing as a linear filter of a speed signal: slope of ∫v over window_s."""
    from ..geometry.quantities import travel_speed

    def f(t, v):
        x = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])
        return travel_speed(t, x, window_s)

    return f


def ar1_time_constant(t, x, rate_hz=10.0):
    """AR(1) e_{k+1} = φ e_k + ε on the de-trended signal at rate_hz; τ = -Δt/ln φ (s)."""
    t = np.asarray(t, float)
    fs = _rate(t)
    tg, xx = _uniform(t, np.asarray(x, float), fs)
    if xx is None:
        return None, None
    xs = _smooth(xx, fs, 1.0 / rate_hz)
    step = max(1, int(round(fs / rate_hz)))
    e = xs[::step]
    if e.size < 20:
        return None, None
    tt = np.arange(e.size) / rate_hz
    e = e - np.polyval(np.polyfit(tt, e, 1), tt)
    a, b = e[:-1], e[1:]
    den = float(a @ a)
    if den <= 0:
        return None, None
    phi = float(a @ b / den)
    if not 0.0 < phi < 1.0:
        return phi, None
    return phi, float(-1.0 / rate_hz / np.log(phi))


# --------------------------------------------------------------------------- drift and offset


def _mean_or_none(v, target):
    return float(np.mean(v) - target) if v.size else None


def drift_offset(t, x, target, exclude=None) -> dict:
    """Least-squares line x = a + g (t - t_start) outside ``exclude``: drift g, offset a - target."""
    t = np.asarray(t, float)
    x = np.asarray(x, float)
    ok = np.isfinite(x)
    if exclude is not None:
        ok &= ~np.asarray(exclude, bool)
    if ok.sum() < 10:
        return {"drift_per_s": None, "drift_per_min": None, "offset": None, "mean_deviation": None}
    fin = np.isfinite(x)
    t0 = float(t[fin][0])  # t_start: the start of the run, excluded samples or not
    g, a = np.polyfit(t[ok] - t0, x[ok], 1)
    span = float(t[fin][-1] - t0)
    return {
        "drift_per_s": float(g),
        "drift_per_min": float(60.0 * g),
        "change_over_pass": float(g * span),
        "offset": float(a - target),
        "mean_deviation": float(np.mean(x[ok]) - target),
        "first_half_deviation": _mean_or_none(x[ok][t[ok] - t0 < span / 2], target),
        "second_half_deviation": _mean_or_none(x[ok][t[ok] - t0 >= span / 2], target),
    }


# --------------------------------------------------------------------------- the whole pass


def _windows(t, sh):
    """Recovery windows of the shifts: [t_i - 0.2 s, t_i + max(5 τ_i, 1 s)]."""
    excl = np.zeros(t.size, bool)
    for e in sh:
        excl |= (t >= e["t"] - 0.2) & (t <= e["t"] + max(5 * e["tau_s"], 1.0))
    return excl


def analyse(
    estimates_df, procedure, arc_mask=None, settings: BehaviourSettings | None = None
) -> dict:
    """Welder behaviour over the longest arc-on run of a pass (numbers in deg, mm, mm/s, s, Hz).

    Returns {"weave", "tremor", "quantities": {q: drift/offset/correction}, "shifts": [...],
    "model": WelderModel.to_dict(), "findings": [plain sentences]}.
    """
    s = settings or BehaviourSettings()
    proc = load_procedure(procedure)
    df = estimates_df
    t = times_s(df)
    mask = _arc_on(df, proc) if arc_mask is None else np.asarray(arc_mask, bool)
    r = runs(mask)
    out = {
        "weave": None,
        "tremor": None,
        "quantities": {},
        "shifts": [],
        "model": None,
        "findings": [],
    }
    if len(r) == 0:
        out["findings"].append("No arc-on time was found, so no behaviour could be measured.")
        return out
    a, b = max(r, key=lambda ab: t[ab[1] - 1] - t[ab[0]])
    if t[b - 1] - t[a] < s.min_run_s:
        out["findings"].append("The arc-on time is too short to measure behaviour.")
        return out
    tr = t[a:b]

    def col(q):
        c = QUANTITIES[q][0]
        return df[c].to_numpy(dtype=float)[a:b] if c in df.columns else None

    model = WelderModel()
    aim = col("aim")
    if aim is not None and np.isfinite(aim).sum() > 10:
        out["weave"] = weave(tr, aim, s)
        if out["weave"]["detected"]:
            model.weave_freq_hz = out["weave"]["frequency_hz"]
            model.weave_amp_mm = out["weave"]["amplitude_mm"]
    trem = {}
    for q in ("travel_angle", "work_angle"):
        x = col(q)
        if x is not None and np.isfinite(x).sum() > 10:
            trem[q] = tremor(tr, x, s)
    if trem:
        amps = {
            q: v["amplitude_deg"] for q, v in trem.items() if v.get("amplitude_deg") is not None
        }
        top = max(amps, key=amps.get) if amps else None
        out["tremor"] = {
            "per_angle": trem,
            "detected": any(v["detected"] for v in trem.values()),
            "amplitude_deg": amps[top] if top else None,
            "frequency_hz": trem[top]["frequency_hz"] if top else None,
        }
        if out["tremor"]["detected"]:
            model.tremor_amp_deg = out["tremor"]["amplitude_deg"]
            model.tremor_freq_hz = out["tremor"]["frequency_hz"]

    for q, band in proc.bands.items():
        x = col(q)
        if x is None or np.isfinite(x).sum() < 10:
            continue
        # two passes: shifts on the raw signal, drift outside their recovery windows,
        # then the shifts again with that drift removed (so drift does not bias τ)
        kw = {}
        if q == "aim" and model.weave_freq_hz:  # average over one weave period: the weave vanishes
            kw = {"smooth_s": 1.0 / model.weave_freq_hz, "fit_smoothed": True}
        # the run's first and last second (plus the speed's smoothing window) are the
        # welder settling in and lifting off: left out of drift and offset
        edge = 1.0 + (s.speed_window_s or 0.0 if q == "travel_speed" else 0.0)
        edges = (tr < tr[0] + edge) | (tr > tr[-1] - edge)
        sh = shifts(tr, x, band, s, **kw)
        excl = _windows(tr, sh) | edges
        do = drift_offset(tr, x, band.target, excl)
        if sh and do["drift_per_s"] is not None:
            trend = do["drift_per_s"] * (tr - tr[np.isfinite(x)][0])
            nm = None
            if s.shift_gls:
                # refit with the drift removed; what those fits leave (wander, tremor, noise)
                # gives the covariance of the generalised least-squares fit after it
                sh, aux = shifts(tr, x, band, s, trend=trend, return_residual=True, **kw)
                if aux is not None:
                    tg, res, valid = aux
                    nm = noise_model(tg, res, s.shift_block_s, s.noise_max_order, valid,
                                     acf_lags=int(round(s.noise_acf_s / s.shift_block_s)))  # fmt: skip
            sh = shifts(tr, x, band, s, trend=trend, noise=nm, start=sh, **kw)
            excl = _windows(tr, sh) | edges
            do = drift_offset(tr, x, band.target, excl)
        phi, tau_ar = ar1_time_constant(
            tr[~excl] if (~excl).sum() > 20 else tr,
            x[~excl] if (~excl).sum() > 20 else x,
            s.ar_rate_hz,
        )
        # the quantity's τ: median over the shifts whose τ the fit resolved (a shift drowned in
        # wander keeps its size and onset but gives no time constant)
        taus = [e["tau_s"] for e in sh if e.get("tau_resolved", True)]
        qd = dict(do)
        qd.update(
            unit=band.unit,
            n_shifts=len(sh),
            n_tau_unresolved=len(sh) - len(taus),
            correction_tau_s=float(np.median(taus)) if taus else None,
            time_to_correct_s=float(np.median(taus) * np.log(10)) if taus else None,
            ar1_phi=phi,
            ar1_tau_s=tau_ar,
        )
        # habitual: the offset is at least a quarter of the half band and the same sign in both halves
        # habitual: the line's offset at the start and the mean deviation are both at least
        # 1/8 of the band width, with the same sign (a pure drift has an offset near zero)
        qd["habitual_offset"] = bool(
            do["offset"] is not None
            and abs(do["offset"]) >= 0.125 * band.width
            and abs(do["mean_deviation"]) >= 0.125 * band.width
            and np.sign(do["offset"]) == np.sign(do["mean_deviation"])
        )
        out["quantities"][q] = qd
        out["shifts"].extend(sh)
        if do["drift_per_s"] is not None:
            model.drift_per_s[q] = do["drift_per_s"]
            model.offset[q] = do["offset"]
        if qd["correction_tau_s"] is not None:
            model.correction_tau_s[q] = qd["correction_tau_s"]
        if tau_ar is not None:
            model.ar1_tau_s[q] = tau_ar
    out["shifts"].sort(key=lambda e: e["t"])
    for e in out["shifts"]:
        e["t"] = float(e["t"])
    out["model"] = model.to_dict()
    out["findings"] = findings(out, proc)
    return out


def findings(res: dict, proc) -> list[str]:
    """Behaviour in plain words for the report."""
    f: list[str] = []
    w = res.get("weave")
    if w and w["detected"]:
        f.append(
            f"Weave: the tip swings side to side at {w['frequency_hz']:.2f} Hz with an amplitude of "
            f"{w['amplitude_mm']:.1f} mm."
        )
    elif w:
        f.append("No weave: the tip travels straight along the joint (stringer bead).")
    tr = res.get("tremor")
    if tr and tr["detected"]:
        f.append(
            f"Hand tremor of {tr['amplitude_deg']:.2f}° at about {tr['frequency_hz']:.1f} Hz in the torch angle."
        )
    elif tr and tr.get("amplitude_deg") is not None:
        f.append("No noticeable hand tremor.")
    for q, d in res.get("quantities", {}).items():
        band = proc.bands[q]
        unit = "°" if band.unit == "deg" else f" {band.unit}"
        label = LABELS[q].lower()
        if (
            d.get("change_over_pass") is not None
            and abs(d["change_over_pass"]) >= 0.25 * band.width
        ):
            way = "rose" if d["change_over_pass"] > 0 else "fell"
            f.append(
                f"The {label} {way} steadily by {abs(d['change_over_pass']):.1f}{unit} over the pass "
                f"({d['drift_per_min']:+.2f}{unit} per minute) — a sign of fatigue or a changing grip."
            )
        if d.get("habitual_offset"):
            way = "above" if d["offset"] > 0 else "below"
            f.append(
                f"Habit: the {label} is held {abs(d['offset']):.1f}{unit} {way} the target "
                f"({band.target:g}{unit}) from the start of the pass."
            )
        if d.get("n_shifts") and d.get("correction_tau_s") is not None:
            f.append(
                f"{d['n_shifts']} sudden change(s) of the {label}; the welder brought it back with a time "
                f"constant of {d['correction_tau_s']:.1f} s (90 % corrected after {d['time_to_correct_s']:.1f} s)."
            )
            if d.get("n_tau_unresolved"):
                f.append(
                    f"For {d['n_tau_unresolved']} of them the slow wander of the hand hides how fast it was "
                    f"corrected, so they are left out of that time constant."
                )
        elif d.get("n_shifts"):
            f.append(
                f"{d['n_shifts']} sudden change(s) of the {label}; the slow wander of the hand hides how fast "
                f"the welder corrected them, so no correction time is given."
            )
    if not f:
        f.append("Steady pass: no weave, tremor, drift, habit or sudden change stood out.")
    return f
