r"""The IMU-to-torch mounting R_TS, estimated from a motion segment when sensor.yaml lacks T_BS.

Marker mode (full 6-DoF poses) — a hand-eye / Wahba problem on angular velocities:
between consecutive frames the vision rate in T is ω_T = log(R_WT,kᵀ R_WT,k+1)/Δt and the
gyro's mean rate over the same interval (shifted by the time offset) is ω̄_S, so

    ω_T ≈ R_TS (ω̄_S − b)     ⇒    min over (R_TS, b) Σ |ω_T − R_TS (ω̄_S − b)|²

started from the Kabsch solution (scipy ``Rotation.align_vectors``) of the de-meaned rates
and refined with ``scipy.optimize.least_squares`` over (rotation vector, b).

Silhouette mode — the side camera sees one angle per frame, so only the torch axis in the
sensor frame, u_S = R_ST e_z (two degrees of freedom; the roll about the axis changes none of
the welding quantities), is observable.  With the IMU's own attitude q_WS(t) (gravity + gyro,
arbitrary heading), the predicted in-image angle is that of the tip p and the tail
p − L R_z(ψ) R_WS u_S projected through the camera model; (u_S, ψ) minimise the squared
angle residuals (multi-start least squares).  R_TS is then the smallest rotation taking u_S
to e_z.  The IMU's attitude is only as good as its tilt: the hand's tremor swings an IMU on
the handle by metres per second squared, which gravity alone cannot tell from a tilt, so the
fit is repeated on the attitude of a filter that removes the lever arm's accelerations
(``FusionSettings.gravity_lever_arm``) along the axis the previous fit found.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..geometry import quaternion as quat
from .time_offset import gyro_integral

#: fits of the torch axis in S: the first on the IMU's attitude with the tremor's lever
#: accelerations left in (their direction is not known yet), the others with them removed
#: along the axis last found (on 8 simulated passes without T_BS the axis error fell from
#: 1.7–13° to 0.2–2.0°, the angle residual from 0.3–1.3° to about 0.1°)
SILHOUETTE_PASSES = 3

#: stretches of the pass for the silhouette axis's jackknife std (:func:`mounting_from_silhouette`)
JACKKNIFE_BLOCKS = 4


def _robust_var(r) -> float:
    """The residuals' robust variance: their median square over χ²₁'s median, 0.455 (an
    outlier frame — a wrong IPPE solution's rate, a flagged-good frame's angle — is not noise)."""
    return float(np.median(r * r)) / 0.4549


def _largest_std(C) -> float:
    """The largest principal std of a covariance block (NaN where it is not finite)."""
    if not np.all(np.isfinite(C)):
        return float("nan")
    return float(np.sqrt(max(np.linalg.eigvalsh(C).max(), 0.0)))


def _fit_cov(J, k, s2) -> np.ndarray:
    """Σ = k s² (JᵀJ)⁻¹ of a least-squares fit (NaN where JᵀJ is singular)."""
    try:
        return k * s2 * np.linalg.inv(J.T @ J)
    except np.linalg.LinAlgError:
        return np.full((J.shape[1], J.shape[1]), np.nan)


@dataclass
class Mounting:
    R_TS: np.ndarray
    method: str
    residual_rad: float
    n: int
    #: the rotation's std from the fit, rad (largest principal value; NaN where not computed):
    #: marker poses' whole rotation (:func:`mounting_from_poses`), the silhouette's torch axis
    #: (:func:`mounting_from_silhouette`)
    sigma_rad: float = float("nan")
    #: the whole rotation is determined (marker poses); False: only the torch axis in S (the
    #: roll about it is not observable from silhouette angles)
    rotation_observable: bool = False


def _good(observations, time_offset):
    out = []
    for it in observations:
        t, ob = it if isinstance(it, tuple) else ((it.t if it is not None else None), it)
        if ob is None or t is None or not ob.is_good:
            continue
        out.append((float(t) - time_offset, ob))
    out.sort(key=lambda x: x[0])
    return out


def mounting_from_poses(t, gyr, poses, baseline_s=0.2, interval_mean=True) -> Mounting | None:
    """Wahba/hand-eye on angular velocities; poses: list of (capture time, R_WT 3x3);
    interval_mean: the gyro samples are interval means (time_offset.gyro_integral).

    Rates are taken over a baseline of ~``baseline_s`` (several frames) so that the pose
    noise, divided by the baseline, stays below the welder's angular rates.
    """
    from scipy.optimize import least_squares
    from scipy.spatial.transform import Rotation

    G = gyro_integral(t, gyr, interval_mean)
    wT, wS = [], []
    tp = np.array([p[0] for p in poses])
    max_gap_s = 2.0 * baseline_s
    pairs = []
    span = []
    for i, t0 in enumerate(tp):
        j = int(np.searchsorted(tp, t0 + baseline_s))
        if j < len(tp):
            pairs.append((poses[i], poses[j]))
            span.append(j - i)
    for (t0, R0), (t1, R1) in pairs:
        dt = t1 - t0
        if not (0 < dt <= max_gap_s) or t0 < t[0] or t1 > t[-1]:
            continue
        wT.append(Rotation.from_matrix(R0.T @ R1).as_rotvec() / dt)
        wS.append(np.array([np.interp(t1, t, G[:, i]) - np.interp(t0, t, G[:, i]) for i in range(3)]) / dt)
    if len(wT) < 20:
        return None
    wT, wS = np.array(wT), np.array(wS)
    if np.linalg.matrix_rank(wS - wS.mean(0), tol=1e-3 * max(np.abs(wS).max(), 1e-9)) < 3:
        return None  # motion about fewer than three axes: rotation not determined
    R0, _ = Rotation.align_vectors(wT - wT.mean(0), wS - wS.mean(0))

    def resid(x):
        return (wT - Rotation.from_rotvec(x[:3]).apply(wS - x[3:])).ravel()

    sol = least_squares(resid, np.concatenate([R0.as_rotvec(), np.zeros(3)]), loss="soft_l1", f_scale=0.02)
    R = Rotation.from_rotvec(sol.x[:3]).as_matrix()
    r = resid(sol.x)
    # the fit's covariance, Σ = k s² (JᵀJ)⁻¹: s² the residuals' robust variance, k the pairs
    # per baseline — consecutive pairs share most of their interval, so their rates' errors
    # are not independent (on 11 simulated marker passes, 26–52 px markers, the true mounting
    # lay within 0.2–0.8 σ of the fit)
    k = float(np.median(span)) if span else 1.0
    sigma = _largest_std(_fit_cov(sol.jac, k, _robust_var(r))[:3, :3])
    r = r.reshape(-1, 3)
    return Mounting(R, "hand-eye on angular velocities (marker poses)", float(np.sqrt(np.mean(np.sum(r * r, 1)))), len(wT),
                    sigma, rotation_observable=True)


def _axis_angles(c, q_WS, u_S, psi, tips, L):
    from .kernels import axis_angles

    a = quat.rotate(q_WS, np.broadcast_to(u_S, (len(q_WS), 3)))
    cz, sz = np.cos(psi), np.sin(psi)
    a = np.column_stack([cz * a[:, 0] - sz * a[:, 1], sz * a[:, 0] + cz * a[:, 1], a[:, 2]])
    return axis_angles(c, a, np.ascontiguousarray(tips, dtype=float), float(L), np.empty(len(a)))


def mounting_from_silhouette(t, gyr, acc, obs, camera, torch_length_m, settings=None) -> Mounting | None:
    """Torch axis in S from in-image angles and the IMU's own attitude (see module docstring)."""
    from scipy.optimize import least_squares

    from .estimator import FusionEstimator, Geometry, pack_coefficients
    from .settings import FusionSettings

    obs = [(tc, ob) for tc, ob in obs if ob.tip_W is not None and t[0] <= tc <= t[-1]]
    if len(obs) < 30 or camera is None or camera.T_WC is None:
        return None
    obs = obs[:: max(1, len(obs) // 200)]
    tc = np.array([o[0] for o in obs])
    k = np.clip(np.searchsorted(t, tc), 0, len(t) - 1)
    tips = np.array([np.asarray(o[1].tip_W, float) for o in obs])
    alpha = np.array([o[1].angle_rad for o in obs])
    c = pack_coefficients(FusionSettings(), Geometry(camera=camera, torch_length_m=torch_length_m))

    def unit(x):
        th, ph = x[0], x[1]
        return np.array([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)])

    def fit(q_WS, starts, idx=slice(None)):
        a_, q_, p_ = alpha[idx], q_WS[idx], tips[idx]

        def resid(x):
            e = a_ - _axis_angles(c, q_, unit(x), x[2], p_, torch_length_m)
            return (e + np.pi) % (2 * np.pi) - np.pi

        best = None
        for x0 in starts:
            sol = least_squares(resid, x0, loss="soft_l1", f_scale=0.02, max_nfev=40)
            r = resid(sol.x)
            cost = float(np.mean(r**2))
            if best is None or cost < best[0]:
                best = (cost, sol.x, r, sol.jac)
        return best

    grid = [np.array([th, ph, psi]) for th in np.radians([30, 90, 150]) for ph in np.radians([0, 90, 180, 270])
            for psi in np.radians([0, 90, 180, 270])]
    # IMU only, the gravity update's heading correction kept (decouple_heading=0): with no
    # vision there is no vision-built heading-tilt correlation for a biased gravity to
    # exploit, only the legitimate one with the gyro bias (measured on 4 gtaw-side seeds:
    # neither choice is better throughout, this one is the established behaviour); the
    # lever arm's accelerations not removed: its direction in S is what is being estimated
    base = settings or FusionSettings(decouple_heading=0.0)
    est = FusionEstimator(replace(base, gravity_lever_arm=0.0), Geometry(R_TS=np.eye(3), camera=camera), use_vision=False)
    q_WS = est.run(t, gyr, acc).q_WT[k]
    best = fit(q_WS, grid)
    for _ in range(SILHOUETTE_PASSES - 1):
        # again with the lever arm's accelerations removed, along the axis just found: the
        # IMU's own tilt is then held by gravity far more tightly (the tremor no longer tilts it)
        R1 = _smallest_rotation(unit(best[1]), np.array([0.0, 0.0, 1.0]))
        est = FusionEstimator(base, Geometry(R_TS=R1, camera=camera), use_vision=False)
        q_WS = quat.multiply(est.run(t, gyr, acc).q_WT[k], np.broadcast_to(quat.from_matrix(R1), (len(k), 4)))
        # the axis in S carries over; the heading is this run's own (any of four quadrants)
        best = fit(q_WS, [np.array([best[1][0], best[1][1], psi]) for psi in best[1][2] + np.radians([0, 90, 180, 270])])
    u = unit(best[1])
    R_TS = _smallest_rotation(u, np.array([0.0, 0.0, 1.0]))
    sigma = _axis_sigma(best[1], best[2], best[3])
    # the axis's std: the Jacobian's or the delete-one-block jackknife's over JACKKNIFE_BLOCKS
    # stretches of the pass, the larger (an error that drifts over the pass — the IMU's own
    # tilt, the hand's tremor — moves the blocks' fits apart, which the residuals' scatter
    # does not show: on a fillet's lean a 17° error under a Jacobian σ of 4.4°)
    n = len(alpha)
    if n >= 10 * JACKKNIFE_BLOCKS:
        edges = np.linspace(0, n, JACKKNIFE_BLOCKS + 1).astype(int)
        # (each from the whole pass's solution: without a quarter of the frames it moves little)
        us = np.array([unit(fit(q_WS, [best[1]], np.r_[0:edges[b], edges[b + 1]:n])[1]) for b in range(JACKKNIFE_BLOCKS)])
        B = JACKKNIFE_BLOCKS
        jack = float(np.sqrt((B - 1) / B * np.sum((us - us.mean(axis=0)) ** 2)))
        sigma = jack if not np.isfinite(sigma) else max(sigma, jack)
    return Mounting(R_TS, "torch axis in S from silhouette angles (roll about the axis not observable)", float(np.sqrt(best[0])), len(obs),
                    sigma)


def _axis_sigma(x, r, J) -> float:
    r"""The torch axis's std from the silhouette fit, rad (largest principal value).

    Over x = (θ, φ, ψ): Σ = τ s² (JᵀJ)⁻¹, s² the residuals' robust variance, τ their
    integrated autocorrelation time in frames, 1 + 2 Σ_l ρ_l summed while ρ_l > 0 (the
    IMU's attitude error and the hand's tremor last seconds: neighbouring frames' residuals
    are not independent).  The axis u = (sin θ cos φ, sin θ sin φ, cos θ) moves by
    δu = e_θ δθ + sin θ e_φ δφ, so its angular covariance is D Σ_θφ D, D = diag(1, sin θ).
    """
    n = len(r)
    if n < 10 or J is None:
        return float("nan")
    s2 = _robust_var(r)
    rc = np.clip(r - np.median(r), -3.0 * np.sqrt(s2), 3.0 * np.sqrt(s2))
    v = float(np.dot(rc, rc))
    tau = 1.0
    if v > 0:
        for lag in range(1, n // 4):
            rho = float(np.dot(rc[:-lag], rc[lag:])) / v
            if rho <= 0:
                break
            tau += 2.0 * rho
    C = _fit_cov(J, tau, s2)
    D = np.diag([1.0, np.sin(x[0])])
    return _largest_std(D @ C[:2, :2] @ D)


def _smallest_rotation(u, v):
    """R with R u = v, rotating about u × v."""
    u = u / np.linalg.norm(u)
    v = v / np.linalg.norm(v)
    ax = np.cross(u, v)
    s = np.linalg.norm(ax)
    cth = float(np.dot(u, v))
    if s < 1e-12:
        return np.eye(3) if cth > 0 else quat.to_matrix(quat.from_rotvec([np.pi, 0, 0]))
    return quat.to_matrix(quat.from_rotvec(ax / s * np.arctan2(s, cth)))


def estimate_mounting(t, gyr, acc, observations, time_offset, camera, torch_length_m, max_segment_s=30.0,
                      interval_mean=True) -> Mounting | None:
    """R_TS from the first ``max_segment_s`` of motion: marker poses if present, else silhouette angles."""
    t = np.asarray(t, float)
    good = _good(observations, time_offset)
    good = [g for g in good if g[0] <= t[0] + max_segment_s]
    m = np.searchsorted(t, t[0] + max_segment_s + 1.0)
    ts, gs, as_ = t[:m], np.asarray(gyr, float)[:m], np.asarray(acc, float)[:m]
    poses = [(tc, np.asarray(ob.pose_WT, float)[:3, :3]) for tc, ob in good if ob.pose_WT is not None]
    if len(poses) >= 20:
        return mounting_from_poses(ts, gs, poses, interval_mean=interval_mean)
    return mounting_from_silhouette(ts, gs, as_, good, camera, torch_length_m)
