r"""The equations of the fusion estimator, compiled with numba.

Both paths call these functions: the per-sample API (``FusionEstimator.update_imu``
/ ``update_vision``) calls :func:`imu_step` / :func:`vision_step` once per event,
and the batch loop :func:`run_batch` calls the very same functions in a compiled
loop.  :mod:`.reference` re-derives the orientation filter in plain numpy with
full matrices; a test checks both agree.

Error-state (multiplicative) Kalman filter
------------------------------------------
Nominal state: q = q_WT, b = gyro bias expressed in T (b_T = R_TS b_S), ḃ = the
bias's rate of change in T.  Error state x = [δθ, δb, δḃ] (9), the true orientation
being q ⊗ exp(δθ/2) (δθ in the torch frame).  With ω = R_TS ω_meas − b:

    q_{k+1}  = q_k ⊗ exp(ω_{k+1} Δt / 2)  (sample k+1 = mean rate of the interval ending
               at t_{k+1}; or the trapezoid for instantaneous samples), then q ← q / |q|
    b_{k+1}  = b_k + ḃ_k Δt,   ḃ_{k+1} = ḃ_k          (b held at b_k over the interval)
    F = [[R_Δᵀ, −Δt I, 0], [0, I, Δt I], [0, 0, I]],  R_Δ = R(exp(ω Δt / 2))
    Q = [[σ_g² Δt I, 0, 0],
         [0, (σ_bw² Δt + σ_bd² Δt³/3) I, σ_bd² Δt²/2 I],
         [0, σ_bd² Δt²/2 I, σ_bd² Δt I]]
    P ← F P Fᵀ + Q

The bias model is db/dt = ḃ + w_b, dḃ/dt = w_ḃ (w_b, w_ḃ white with densities σ_bw,
σ_bd): a random walk on the bias plus a random walk on its rate; the b–ḃ block of Q is
that model's exact discretisation over Δt.  The rate state is there for the thermal
drift of a MEMS gyro near the arc: the torch warms by tens of kelvin along a
first-order rise with τ of tens of seconds, so the bias ramps nearly linearly for
several seconds — which a pure random walk can only follow with a lag of
ḃ / (the walk's bandwidth).  With σ_bd = 0 the prior of ḃ is taken as 0 too, ḃ stays
0 and the filter is exactly the 6-state [δθ, δb] one.

Renormalising q after every product keeps it on the unit sphere: the product of
two unit quaternions in floating point drifts from |q| = 1 by ~1e-16 per step and
that error would otherwise grow into a scale on every rotated vector.

Every correction z = h(x) + v, v ~ N(0, R):

    y = z − h(x̂),  S = H P Hᵀ + R,  NIS = yᵀ S⁻¹ y   (reject if NIS > χ²_m(p_gate))
    K = P Hᵀ S⁻¹,  δx = K y
    P ← (I − K H) P (I − K H)ᵀ + K R Kᵀ        (Joseph form: stays symmetric and
                                              positive semi-definite with any gain,
                                              unlike P − K H P, which round-off can
                                              make indefinite after many updates)
    q ← q ⊗ exp(δθ / 2), q ← q / |q|,  b ← b + δb,  ḃ ← ḃ + δḃ

(the reset Jacobian I − [δθ/2]× is taken as I: δθ is small after each update).

Corrections:

* gravity (tilt): z = f̄ / |f̄| (averaged specific force in T, less the lever arm's mean
  acceleration ᾱ × r + mean(ω × (ω × r)), ᾱ = (ω(t₁) − ω(t₀)) / T over the window, r = t_TS,
  with gravity_lever_arm), h = R_WTᵀ e_z,
  H = [[h]×, 0, 0]; skipped ("acceleration rejected") when | |f̄| − g | > acc_reject,
  σ grows with | |f̄| − g |.  With decouple_heading the gain's attitude rows are
  projected off h, K_θ ← (I − h hᵀ) K_θ: gravity never rotates the estimate about the
  vertical (it carries no heading information; see :func:`att_update_proj`).
* zero rate at rest: z = ω̄_meas (in T), h = b, H = [0, I, 0].
* silhouette: z = α, the in-image angle of the torch axis; h = atan2(Δv, Δu) of the
  tip p and the tail p − L a (a = R_WT e_z) projected through the full camera model
  (pinhole + Brown–Conrady distortion); H by finite differences of h over δθ.
* marker: z = q_meas, y = 2 log(q̂* ⊗ q_meas), H = [I, 0, 0], R the pose's rotation
  covariance in T, all of it (:func:`_marker_rot_noise`).

When no vision tip has come for ``tip_hold_s`` the tip coasts at constant velocity
(u − β := 0) instead of double-integrating the accelerometer, whose bias and the
gravity leaking through tilt errors would make it run away.

Tip filter (per world axis i, state [p_i, v_i, β_i] of the tip): a kinematic model
driven by vision, a = −β with β a slowly walking acceleration.  The accelerometer is
not an input: a tilt error δ leaks g·δ (0.17 m/s² per degree) into the tip
acceleration, which integrates into mm/s within 0.1 s — above the 0.3 mm/s the
travel speed needs (feeding it made the speed RMSE 2–3× worse on every scenario).

    p ← p + v Δt − ½ β Δt²,  v ← v − β Δt
    F = [[1, Δt, −Δt²/2], [0, 1, −Δt], [0, 0, 1]]
    Q = σ_a² [[Δt³/3, Δt²/2, 0], [Δt²/2, Δt, 0], [0, 0, 0]] + diag(0, 0, σ_β² Δt)

A vision tip measures p directly (H = [1, 0, 0] per axis), R = σ_pos² + (σ_px Z_C / f_x)²
with the tracker's tip std σ_px where given — for a silhouette tip along and across the
torch axis apart, shared between x and z by the axis direction (:func:`tip_noise_xz`);
silhouette tips are gated by NIS ≤ χ²₁.  A marker pose gives the tip as the marker's
origin minus the filter's own attitude times the lever (:func:`marker_tip`), not the
pose's tip, whose rotation noise times the lever would dominate.

Sensor health (X1): per sensor a 3-state hidden Markov model (good, degraded, lost),
forward-filtered: π ← normalise(B[:, o] ⊙ Aᵀ π), with sticky A (stay = health_stay).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..geometry.quaternion_nb import exp_s, matrix_s, mul_s, normalize_s, rotate_s
from .layout import (
    ACC_SUM,
    BA,
    BD,
    BG,
    BPREV,
    C_ACC_DIR,
    C_ACC_RANGE,
    C_ACC_REJ,
    C_AIM_PRIOR,
    C_AXIS_PLANE,
    C_BIAS_RATE_WALK,
    C_BIAS_WALK,
    C_CAM_C,
    C_CHI1,
    C_CHI2,
    C_CHI3,
    C_CX,
    C_CY,
    C_DECOUPLE_HEADING,
    C_DIST,
    C_DRIFT_MAX,
    C_FX,
    C_FY,
    C_G,
    C_GRAV_DT,
    C_GYR_RANGE,
    C_GYRO_INTERVAL,
    C_GYRO_NOISE,
    C_HAS_CAM,
    C_HEADING_SCAN,
    C_HSTAY,
    C_INIT_BIAS,
    C_INIT_BIAS_RATE,
    C_INIT_HEADING,
    C_INIT_TILT,
    C_LEN,
    C_LEVER,
    C_MIN_Q,
    C_R_CW,
    C_R_TS,
    C_RAY_ONLY,
    C_RECOVER,
    C_RESOLVE_AMB,
    C_REST_ACC,
    C_REST_GYR,
    C_REST_TAU,
    C_RIGID,
    C_RIGID_D0,
    C_RIGID_D0_VAR,
    C_RIGID_MIN_N,
    C_RIGID_TAU,
    C_T_CW,
    C_T_TS,
    C_TIP_ACC,
    C_TIP_B0,
    C_TIP_BIAS,
    C_TIP_COAST_MAX,
    C_TIP_HOLD,
    C_TIP_MAX_SIG,
    C_TIP_SIG_PX,
    C_TIP_V0,
    C_USE_VIS,
    C_VIS_ANGLE,
    C_VIS_POS,
    C_VIS_ROT,
    C_ZR_NOISE,
    CENT_SUM,
    D_BRANCH,
    D_INNOV,
    D_NIS,
    D_POS_INNOV,
    D_RIGID,
    D_SYMBOL,
    D_TIP_R,
    D_TIP_Z,
    D_USED,
    F_ACC_REJ,
    F_IMU_OK,
    F_INIT,
    F_RECOVER,
    F_REST,
    F_VIS_OK,
    F_VIS_REJ,
    F_VIS_USED,
    FLAGS,
    GYR_SUM,
    HI,
    HV,
    INIT,
    N_ACC,
    N_DIAG,
    N_ROW,
    NE,
    NIS_G,
    O_ANGLE,
    O_END,
    O_END_SIG,
    O_KIND,
    O_PLANE,
    O_PM,
    O_PWT,
    O_QRES,
    O_QUAL,
    O_QWT,
    O_QWT2,
    O_SPM,
    O_SPOS,
    O_SROT,
    O_SROT2,
    O_SROTC,
    O_SROTC2,
    O_T,
    O_TIP,
    O_TM,
    O_TMEAS,
    O_TQ,
    O_TSIG,
    O_TSIG_AC,
    OMEGA,
    PA,
    POS_INIT,
    PP,
    R_BD,
    R_BG,
    R_FLAGS,
    R_HI,
    R_HV,
    R_INIT,
    R_NISG,
    R_PDIAG,
    R_POFF,
    R_PPDIAG,
    R_Q,
    R_TIP,
    R_VTIP,
    RD_N,
    RD_SUM,
    RD_T,
    RD_VAR,
    RD_W,
    RIG,
    RS_CUR,
    RS_N,
    RS_PREV,
    RS_T0,
    T_FRAME,
    T_GRAV,
    T_LAST,
    T_TIP,
    T_VIS,
    VS,
    W_GRAV,
    WPREV,
    P,
    Q,
    V,
)

# Emission matrix of the health HMM: B[state, symbol], symbols 0 good-looking,
# 1 doubtful, 2 missing/outlier.  Rows: good, degraded, lost.
_EMIT = np.array([[0.90, 0.08, 0.02], [0.25, 0.50, 0.25], [0.02, 0.18, 0.80]])


# ---- small linear algebra on the flat state ---------------------------------------------


@njit(cache=True, inline="always")
def _rot(c, k, x, y, z):
    """3x3 row-major matrix stored at c[k:k+9] times (x, y, z)."""
    return (
        c[k] * x + c[k + 1] * y + c[k + 2] * z,
        c[k + 3] * x + c[k + 4] * y + c[k + 5] * z,
        c[k + 6] * x + c[k + 7] * y + c[k + 8] * z,
    )


@njit(cache=True)
def _wrap(a):
    return (a + math.pi) % (2.0 * math.pi) - math.pi


# ---- camera model -------------------------------------------------------------------------


@njit(cache=True)
def project(c, X, Y, Z):
    """World point -> distorted pixel (u, v), OpenCV's pinhole + radial-tangential model.

    p_C = R_CW p + t_CW;  x = X_C/Z_C, y = Y_C/Z_C, r² = x² + y²
    x' = x (1 + k1 r² + k2 r⁴ + k3 r⁶) + 2 p1 x y + p2 (r² + 2x²)
    y' = y (1 + k1 r² + k2 r⁴ + k3 r⁶) + p1 (r² + 2y²) + 2 p2 x y
    u = fx x' + cx,  v = fy y' + cy
    """
    xc, yc, zc = _rot(c, C_R_CW, X, Y, Z)
    xc += c[C_T_CW]
    yc += c[C_T_CW + 1]
    zc += c[C_T_CW + 2]
    x = xc / zc
    y = yc / zc
    r2 = x * x + y * y
    k1, k2, p1, p2, k3 = c[C_DIST], c[C_DIST + 1], c[C_DIST + 2], c[C_DIST + 3], c[C_DIST + 4]
    rad = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * rad + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * rad + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    return c[C_FX] * xd + c[C_CX], c[C_FY] * yd + c[C_CY]


@njit(cache=True)
def axis_angles(c, a, tips, length, out):
    """In-image angle of each torch: the tip tips[k] and the tail tips[k] − length a[k]
    (W, m) projected through the camera model; out[k] = atan2(v_tip − v_tail, u_tip − u_tail)."""
    for k in range(a.shape[0]):
        u1, v1 = project(c, tips[k, 0], tips[k, 1], tips[k, 2])
        u0, v0 = project(c, tips[k, 0] - length * a[k, 0], tips[k, 1] - length * a[k, 1], tips[k, 2] - length * a[k, 2])
        out[k] = math.atan2(v1 - v0, u1 - u0)
    return out


@njit(cache=True)
def predict_angle(c, qw, qx, qy, qz, tx, ty, tz):
    """In-image axis angle atan2(Δv, Δu) from the tail p − L a to the tip p."""
    ax, ay, az = rotate_s(qw, qx, qy, qz, 0.0, 0.0, 1.0)
    L = c[C_LEN]
    u1, v1 = project(c, tx, ty, tz)
    u0, v0 = project(c, tx - L * ax, ty - L * ay, tz - L * az)
    return math.atan2(v1 - v0, u1 - u0)


@njit(cache=True)
def predict_plane(c, qw, qx, qy, qz, nx, ny, nz, tx, ty, tz):
    r"""How far the measured axis plane is from holding the estimated axis, as an angle (rad).

    The plane through the camera centre C with unit normal n holds the torch's axis a =
    R_WT e_z when n·a = 0.  The plane that holds a, turned by δ about the ray
    r̂ = (p − C)/|p − C| to the tip p, has the normal n cos δ + (r̂ × n) sin δ, for which

        h = (n·a) / ((r̂ × n)·a) = tan δ

    — to first order the image angle's error where the lens does not distort (the same
    noise, the same gate); NaN when the axis points along the ray (seen end-on).
    """
    ax, ay, az = rotate_s(qw, qx, qy, qz, 0.0, 0.0, 1.0)
    rx, ry, rz = tx - c[C_CAM_C], ty - c[C_CAM_C + 1], tz - c[C_CAM_C + 2]
    rn = math.sqrt(rx * rx + ry * ry + rz * rz)
    if not rn > 0.0:
        return math.nan
    rx, ry, rz = rx / rn, ry / rn, rz / rn
    # m = r̂ × n
    mx = ry * nz - rz * ny
    my = rz * nx - rx * nz
    mz = rx * ny - ry * nx
    den = mx * ax + my * ay + mz * az
    if abs(den) < 0.1:
        return math.nan
    return (nx * ax + ny * ay + nz * az) / den


# ---- the attitude update ---------------------------------------------------------------


@njit(cache=True)
def _inject(s, dx):
    """q ← q ⊗ exp(δθ/2) (renormalised), b ← b + δb, ḃ ← ḃ + δḃ."""
    e = exp_s(0.5 * dx[0], 0.5 * dx[1], 0.5 * dx[2])
    w, x, y, z = mul_s(s[Q], s[Q + 1], s[Q + 2], s[Q + 3], e[0], e[1], e[2], e[3])
    w, x, y, z = normalize_s(w, x, y, z)
    s[Q], s[Q + 1], s[Q + 2], s[Q + 3] = w, x, y, z
    for i in range(3):
        s[BG + i] += dx[3 + i]
        s[BD + i] += dx[6 + i]


@njit(cache=True, inline="always")
def _n_active(s):
    """NE, or 6 while the bias rate has no covariance (P_ḃḃ = 0: no rate state).

    P is positive semi-definite, so a zero diagonal block means zero rows and columns;
    the loops then skip them — the same numbers, the 6-state filter's cost.
    """
    if s[PA + NE * 6 + 6] == 0.0 and s[PA + NE * 7 + 7] == 0.0 and s[PA + NE * 8 + 8] == 0.0:
        return 6
    return NE


@njit(cache=True)
def _inv_small(S, m):
    """Inverse of a 1x1, 2x2 or 3x3 symmetric positive-definite matrix (adjugate form)."""
    Si = np.empty((m, m))
    if m == 1:
        Si[0, 0] = 1.0 / S[0, 0]
    elif m == 2:
        d = S[0, 0] * S[1, 1] - S[0, 1] * S[1, 0]
        Si[0, 0] = S[1, 1] / d
        Si[1, 1] = S[0, 0] / d
        Si[0, 1] = -S[0, 1] / d
        Si[1, 0] = -S[1, 0] / d
    else:
        a, b, c_ = S[0, 0], S[0, 1], S[0, 2]
        d, e, f = S[1, 0], S[1, 1], S[1, 2]
        g, h, i = S[2, 0], S[2, 1], S[2, 2]
        A = e * i - f * h
        B = -(d * i - f * g)
        C = d * h - e * g
        det = a * A + b * B + c_ * C
        Si[0, 0] = A / det
        Si[1, 0] = B / det
        Si[2, 0] = C / det
        Si[0, 1] = -(b * i - c_ * h) / det
        Si[1, 1] = (a * i - c_ * g) / det
        Si[2, 1] = -(a * h - b * g) / det
        Si[0, 2] = (b * f - c_ * e) / det
        Si[1, 2] = -(a * f - c_ * d) / det
        Si[2, 2] = (a * e - b * d) / det
    return Si


@njit(cache=True)
def _innovation_terms(s, H, R, n):
    """P Hᵀ and S⁻¹ = (H P Hᵀ + R)⁻¹ over the first n error states (H (m, NE), m <= 3)."""
    m = H.shape[0]
    PHt = np.zeros((NE, m))
    for i in range(n):
        for j in range(m):
            acc = 0.0
            for k in range(n):
                acc += s[PA + NE * i + k] * H[j, k]
            PHt[i, j] = acc
    S = np.empty((m, m))
    for i in range(m):
        for j in range(m):
            acc = R[i, j]
            for k in range(n):
                acc += H[i, k] * PHt[k, j]
            S[i, j] = acc
    return PHt, _inv_small(S, m)


@njit(cache=True)
def _quad(y, Si):
    """yᵀ S⁻¹ y."""
    m = y.shape[0]
    acc = 0.0
    for i in range(m):
        for j in range(m):
            acc += y[i] * Si[i, j] * y[j]
    return acc


@njit(cache=True)
def att_nis(s, H, y, R):
    """NIS = yᵀ (H P Hᵀ + R)⁻¹ y of a candidate measurement, the state unchanged."""
    _, Si = _innovation_terms(s, H, R, _n_active(s))
    return _quad(y, Si)


@njit(cache=True)
def att_update(s, H, y, R, gate):
    """Kalman update of [δθ, δb, δḃ] with innovation y (m,), H (m, NE), R (m, m), m <= 3.

    Returns the NIS; the state is changed only if NIS <= gate (gate <= 0: no gate).
    Explicit loops (m <= 3, NE = 9 states): BLAS calls on such tiny matrices cost more
    than the arithmetic.
    """
    return att_update_proj(s, H, y, R, gate, 0.0, 0.0, 0.0)


@njit(cache=True)
def att_update_proj(s, H, y, R, gate, ux, uy, uz):
    """:func:`att_update` whose attitude correction is kept off the unit direction u (in T).

    With u ≠ 0 the gain's attitude rows are projected, K_θ ← (I − u uᵀ) K_θ, so the
    update cannot rotate the estimate about u.  The gravity update uses u = h (world
    up in T): gravity carries no information about the heading (H u = [h]× h = 0),
    and the optimal gain moves the heading only through the cross-covariance the weak
    heading information of vision has built — which turns every bias of the gravity
    direction (accelerometer bias and misalignment, the tangential acceleration of a
    turning torch) into a heading error of several degrees, amplified by 1/sin(travel
    angle) (measured: 2° → 5° in 2.5 s of vision dropout).  Accelerometer-decoupled
    heading is what VQF and x-io Fusion do; the Joseph form below keeps P consistent
    with any gain, this suboptimal one included.
    """
    m = y.shape[0]
    n = _n_active(s)
    PHt, Si = _innovation_terms(s, H, R, n)
    nis = _quad(y, Si)
    if gate > 0.0 and nis > gate:
        return nis
    K = np.zeros((NE, m))
    for i in range(n):
        for j in range(m):
            acc = 0.0
            for k in range(m):
                acc += PHt[i, k] * Si[k, j]
            K[i, j] = acc
    if ux != 0.0 or uy != 0.0 or uz != 0.0:
        # K_θ ← (I − u uᵀ) K_θ
        for j in range(m):
            d = ux * K[0, j] + uy * K[1, j] + uz * K[2, j]
            K[0, j] -= d * ux
            K[1, j] -= d * uy
            K[2, j] -= d * uz
    dx = np.zeros(NE)
    for i in range(n):
        acc = 0.0
        for j in range(m):
            acc += K[i, j] * y[j]
        dx[i] = acc
    # Joseph form (see module docstring): P ← (I − K H) P (I − K H)ᵀ + K R Kᵀ
    IKH = np.eye(NE)
    for i in range(n):
        for j in range(n):
            acc = 0.0
            for k in range(m):
                acc += K[i, k] * H[k, j]
            IKH[i, j] -= acc
    T = np.zeros((NE, NE))
    for i in range(n):
        for j in range(n):
            acc = 0.0
            for k in range(n):
                acc += IKH[i, k] * s[PA + NE * k + j]
            T[i, j] = acc
    KR = np.zeros((NE, m))
    for i in range(n):
        for j in range(m):
            acc = 0.0
            for k in range(m):
                acc += K[i, k] * R[k, j]
            KR[i, j] = acc
    for i in range(n):
        for j in range(i, n):
            acc = 0.0
            for k in range(n):
                acc += T[i, k] * IKH[j, k]
            for k in range(m):
                acc += KR[i, k] * K[j, k]
            s[PA + NE * i + j] = acc
            s[PA + NE * j + i] = acc
    _inject(s, dx)
    return nis


@njit(cache=True, inline="always")
def _propagate_cov6(s, c, dt, r00, r01, r02, r10, r11, r12, r20, r21, r22):
    """P ← F P Fᵀ + Q of the 6-state filter (no rate state), in 3x3 blocks P = [[A, B], [Bᵀ, C]]:

    A' = R_Δᵀ A R_Δ − Δt (R_Δᵀ B + Bᵀ R_Δ) + Δt² C + σ_g² Δt I
    B' = R_Δᵀ B − Δt C
    C' = C + σ_bw² Δt I

    (what the general two-pass form of :func:`att_propagate` gives with D, E, G = 0,
    at the cost of the earlier 6-state filter).
    """
    qg = c[C_GYRO_NOISE] ** 2 * dt
    qb = c[C_BIAS_WALK] ** 2 * dt
    # M = R_Δᵀ A  and  N = R_Δᵀ B  (row i of R_Δᵀ = column i of R_Δ)
    for blk in range(2):
        off = 0 if blk == 0 else 3
        for j in range(3):
            a0 = s[PA + NE * 0 + off + j]
            a1 = s[PA + NE * 1 + off + j]
            a2 = s[PA + NE * 2 + off + j]
            m0 = r00 * a0 + r10 * a1 + r20 * a2
            m1 = r01 * a0 + r11 * a1 + r21 * a2
            m2 = r02 * a0 + r12 * a1 + r22 * a2
            # column j of A (blk 0) or B (blk 1) is replaced by column j of R_Δᵀ A / R_Δᵀ B
            s[PA + NE * 0 + off + j] = m0
            s[PA + NE * 1 + off + j] = m1
            s[PA + NE * 2 + off + j] = m2
    # now the upper-left block holds M = R_Δᵀ A, the upper-right N = R_Δᵀ B
    for i in range(3):
        m0 = s[PA + NE * i + 0]
        m1 = s[PA + NE * i + 1]
        m2 = s[PA + NE * i + 2]
        # row i of M R_Δ
        s[PA + NE * i + 0] = m0 * r00 + m1 * r10 + m2 * r20
        s[PA + NE * i + 1] = m0 * r01 + m1 * r11 + m2 * r21
        s[PA + NE * i + 2] = m0 * r02 + m1 * r12 + m2 * r22
    for i in range(3):
        for j in range(i, 3):
            a = (
                s[PA + NE * i + j]
                - dt * (s[PA + NE * i + 3 + j] + s[PA + NE * j + 3 + i])
                + dt * dt * s[PA + NE * (3 + i) + 3 + j]
            )
            if i == j:
                a += qg
            s[PA + NE * i + j] = a
            s[PA + NE * j + i] = a
    for i in range(3):
        for j in range(3):
            b = s[PA + NE * i + 3 + j] - dt * s[PA + NE * (3 + i) + 3 + j]
            s[PA + NE * i + 3 + j] = b
            s[PA + NE * (3 + j) + i] = b
        s[PA + NE * (3 + i) + 3 + i] += qb


@njit(cache=True, inline="always")
def att_propagate(s, c, wx, wy, wz, dt):
    """q ← q ⊗ exp(ω Δt/2), b ← b + ḃ Δt;  P ← F P Fᵀ + Q (see the module docstring).

    F = [[R_Δᵀ, −Δt I, 0], [0, I, Δt I], [0, 0, I]] is applied in two passes over the
    flat P, rows then columns, with scalar loops and no temporary arrays (this runs
    at the IMU rate; without a rate state the 6-state block form :func:`_propagate_cov6`):

        X = F P:    X_θ· = R_Δᵀ P_θ· − Δt P_b·,   X_b· = P_b· + Δt P_ḃ·,   X_ḃ· = P_ḃ·
        P' = X Fᵀ:  P'_·θ = X_·θ R_Δ − Δt X_·b,   P'_·b = X_·b + Δt X_·ḃ,   P'_·ḃ = X_·ḃ

    then P' ← (P' + P'ᵀ)/2 + Q.  In 3x3 blocks P = [[A, B, D], [Bᵀ, C, E], [Dᵀ, Eᵀ, G]]
    this is A' = R_Δᵀ A R_Δ − Δt (R_Δᵀ B + Bᵀ R_Δ) + Δt² C + σ_g² Δt I, and with D, E,
    G = 0 (σ_bd = 0) exactly the 6-state filter's A', B' = R_Δᵀ B − Δt C, C' = C + σ_bw² Δt I.
    """
    e0, e1, e2, e3 = exp_s(0.5 * dt * wx, 0.5 * dt * wy, 0.5 * dt * wz)
    w, x, y, z = mul_s(s[Q], s[Q + 1], s[Q + 2], s[Q + 3], e0, e1, e2, e3)
    # renormalise (see module docstring)
    w, x, y, z = normalize_s(w, x, y, z)
    s[Q], s[Q + 1], s[Q + 2], s[Q + 3] = w, x, y, z
    # b ← b + ḃ Δt (the bias is held at b_k over the interval just integrated)
    for i in range(3):
        s[BG + i] += s[BD + i] * dt
    # R_Δ entries
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = matrix_s(e0, e1, e2, e3)
    n = _n_active(s)
    if n == 6 and c[C_BIAS_RATE_WALK] == 0.0:
        _propagate_cov6(s, c, dt, r00, r01, r02, r10, r11, r12, r20, r21, r22)
        return
    # rows: X = F P, column by column (row i of R_Δᵀ = column i of R_Δ)
    for j in range(n):
        a0 = s[PA + NE * 0 + j]
        a1 = s[PA + NE * 1 + j]
        a2 = s[PA + NE * 2 + j]
        b0 = s[PA + NE * 3 + j]
        b1 = s[PA + NE * 4 + j]
        b2 = s[PA + NE * 5 + j]
        s[PA + NE * 0 + j] = r00 * a0 + r10 * a1 + r20 * a2 - dt * b0
        s[PA + NE * 1 + j] = r01 * a0 + r11 * a1 + r21 * a2 - dt * b1
        s[PA + NE * 2 + j] = r02 * a0 + r12 * a1 + r22 * a2 - dt * b2
        if n == NE:
            s[PA + NE * 3 + j] = b0 + dt * s[PA + NE * 6 + j]
            s[PA + NE * 4 + j] = b1 + dt * s[PA + NE * 7 + j]
            s[PA + NE * 5 + j] = b2 + dt * s[PA + NE * 8 + j]
    # columns: P' = X Fᵀ, row by row (X_i· R_Δ: element k = Σ_l X_il R_Δ[l, k])
    for i in range(n):
        k = PA + NE * i
        a0 = s[k]
        a1 = s[k + 1]
        a2 = s[k + 2]
        b0 = s[k + 3]
        b1 = s[k + 4]
        b2 = s[k + 5]
        s[k] = a0 * r00 + a1 * r10 + a2 * r20 - dt * b0
        s[k + 1] = a0 * r01 + a1 * r11 + a2 * r21 - dt * b1
        s[k + 2] = a0 * r02 + a1 * r12 + a2 * r22 - dt * b2
        if n == NE:
            s[k + 3] = b0 + dt * s[k + 6]
            s[k + 4] = b1 + dt * s[k + 7]
            s[k + 5] = b2 + dt * s[k + 8]
    for i in range(n):
        for j in range(i + 1, n):
            a = 0.5 * (s[PA + NE * i + j] + s[PA + NE * j + i])
            s[PA + NE * i + j] = a
            s[PA + NE * j + i] = a
    # Q: white rate noise on δθ; white noise on ḃ integrated into b (Q_bb, Q_bḃ)
    qg = c[C_GYRO_NOISE] ** 2 * dt
    qd = c[C_BIAS_RATE_WALK] ** 2
    qbb = c[C_BIAS_WALK] ** 2 * dt + qd * dt * dt * dt / 3.0
    qbd = qd * dt * dt / 2.0
    qdd = qd * dt
    for i in range(3):
        s[PA + NE * i + i] += qg
        s[PA + NE * (3 + i) + 3 + i] += qbb
        if qd > 0.0:
            s[PA + NE * (3 + i) + 6 + i] += qbd
            s[PA + NE * (6 + i) + 3 + i] += qbd
            s[PA + NE * (6 + i) + 6 + i] += qdd


@njit(cache=True)
def init_attitude(s, c, fx, fy, fz):
    """Tilt from the specific force f_T; the heading (unobservable without vision) fixed.

    Gravity gives the tilt only.  The heading (rotation about world Z) is fixed by a
    convention that does not assume how the IMU or the torch is rolled: the horizontal
    part of the torch's pointing direction a = Z_T is along +X_W at the first sample
    (a_W = (sin θ, 0, −cos θ), θ the tilt from vertical), i.e. the start of the pass
    defines the travel direction.  World X in T is then r0 = (e_z − u_z u) / |e_z − u_z u| (e_z
    projected on the horizontal plane), world Y r1 = u × r0.  IMU-only angles are
    therefore relative to that start direction: the work angle starts at 90° and the
    travel angle at the full tilt from vertical.  Vision (heading scan, marker pose)
    later replaces the heading; a torch pointing straight down leaves r0 undefined and
    falls back to X_T horizontal.
    """
    n = math.sqrt(fx * fx + fy * fy + fz * fz)
    ux, uy, uz = fx / n, fy / n, fz / n  # world up in T
    r0x, r0y, r0z = -uz * ux, -uz * uy, 1.0 - uz * uz
    m = math.sqrt(r0x * r0x + r0y * r0y + r0z * r0z)
    if m < 1e-6:  # pointing straight down/up: take X_T's horizontal part instead
        r0x, r0y, r0z = 1.0 - ux * ux, -ux * uy, -ux * uz
        m = math.sqrt(r0x * r0x + r0y * r0y + r0z * r0z)
    r0x, r0y, r0z = r0x / m, r0y / m, r0z / m
    # r1 = u × r0 (world Y = Z × X)
    r1x = uy * r0z - uz * r0y
    r1y = uz * r0x - ux * r0z
    r1z = ux * r0y - uy * r0x
    R = np.empty((3, 3))
    R[0, 0], R[0, 1], R[0, 2] = r0x, r0y, r0z
    R[1, 0], R[1, 1], R[1, 2] = r1x, r1y, r1z
    R[2, 0], R[2, 1], R[2, 2] = ux, uy, uz
    w, x, y, z = _matrix_to_quat(R)
    s[Q], s[Q + 1], s[Q + 2], s[Q + 3] = w, x, y, z
    # P_θθ = σ_tilt² (I − u uᵀ) + σ_h² u uᵀ  (heading = rotation about u in T)
    st = c[C_INIT_TILT] ** 2
    sh = c[C_INIT_HEADING] ** 2
    u = (ux, uy, uz)
    # P_bb = σ_b0² I;  P_ḃḃ = σ_ḃ0² I, ḃ = 0 (0 without a bias-rate walk: the 6-state filter)
    for i in range(NE):
        for j in range(NE):
            s[PA + NE * i + j] = 0.0
    sd = c[C_INIT_BIAS_RATE] ** 2 if c[C_BIAS_RATE_WALK] > 0.0 else 0.0
    for i in range(3):
        for j in range(3):
            d = 1.0 if i == j else 0.0
            s[PA + NE * i + j] = st * (d - u[i] * u[j]) + sh * u[i] * u[j]
        s[PA + NE * (3 + i) + 3 + i] = c[C_INIT_BIAS] ** 2
        s[PA + NE * (6 + i) + 6 + i] = sd
        s[BD + i] = 0.0
    s[INIT] = 1.0


@njit(cache=True)
def _matrix_to_quat(R):
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 0.0:
        S = math.sqrt(tr + 1.0) * 2.0
        w = 0.25 * S
        x = (R[2, 1] - R[1, 2]) / S
        y = (R[0, 2] - R[2, 0]) / S
        z = (R[1, 0] - R[0, 1]) / S
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        S = math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2]) * 2.0
        w = (R[2, 1] - R[1, 2]) / S
        x = 0.25 * S
        y = (R[0, 1] + R[1, 0]) / S
        z = (R[0, 2] + R[2, 0]) / S
    elif R[1, 1] > R[2, 2]:
        S = math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2]) * 2.0
        w = (R[0, 2] - R[2, 0]) / S
        x = (R[0, 1] + R[1, 0]) / S
        y = 0.25 * S
        z = (R[1, 2] + R[2, 1]) / S
    else:
        S = math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1]) * 2.0
        w = (R[1, 0] - R[0, 1]) / S
        x = (R[0, 2] + R[2, 0]) / S
        y = (R[1, 2] + R[2, 1]) / S
        z = 0.25 * S
    return normalize_s(w, x, y, z)


# ---- gravity and zero-rate corrections -----------------------------------------------------


@njit(cache=True)
def lever_acceleration(c, w0x, w0y, w0z, w1x, w1y, w1z, T, cx, cy, cz):
    """Mean acceleration of the IMU relative to the tip over a gravity window of length T
    (T frame), for the rigid torch with the IMU at r = t_TS from the tip:

        a_IMU = a_tip + α × r + ω × (ω × r),   ᾱ = (ω(t₁) − ω(t₀)) / T   (exact mean of α),

    the centripetal term's window mean c̄ = Σ ω_k × (ω_k × r) / n given by the caller.
    Returns (ᾱ × r + c̄) — what the accelerometer shows on top of the tip's own (slow)
    acceleration and gravity."""
    rx, ry, rz = c[C_T_TS], c[C_T_TS + 1], c[C_T_TS + 2]
    ax, ay, az = (w1x - w0x) / T, (w1y - w0y) / T, (w1z - w0z) / T
    return (ay * rz - az * ry + cx, az * rx - ax * rz + cy, ax * ry - ay * rx + cz)


@njit(cache=True)
def gravity_update(s, c, fx, fy, fz):
    """Tilt from the averaged specific force f̄ (in T); returns NIS (NaN if rejected)."""
    n = math.sqrt(fx * fx + fy * fy + fz * fz)
    dev = abs(n - c[C_G])
    if dev > c[C_ACC_REJ] or n < 1e-6:
        return -1.0
    hx, hy, hz = rotate_s(s[Q], -s[Q + 1], -s[Q + 2], -s[Q + 3], 0.0, 0.0, 1.0)
    y = np.array([fx / n - hx, fy / n - hy, fz / n - hz])
    H = np.zeros((3, NE))
    # [h]× : h × δθ ... z ≈ h + [h]× δθ
    H[0, 1] = -hz
    H[0, 2] = hy
    H[1, 0] = hz
    H[1, 2] = -hx
    H[2, 0] = -hy
    H[2, 1] = hx
    sig = c[C_ACC_DIR] ** 2 + (dev / c[C_G]) ** 2
    R = np.eye(3) * sig
    # heading decoupled from gravity: no correction about h (see att_update_proj)
    if c[C_DECOUPLE_HEADING] != 0.0:
        return att_update_proj(s, H, y, R, c[C_CHI2], hx, hy, hz)
    return att_update(s, H, y, R, c[C_CHI2])


@njit(cache=True)
def zero_rate_update(s, c, wx, wy, wz):
    """At rest the raw rate ω̄ (in T) measures the bias: y = ω̄ − b, H = [0, I, 0]."""
    y = np.array([wx - s[BG], wy - s[BG + 1], wz - s[BG + 2]])
    H = np.zeros((3, NE))
    H[0, 3] = 1.0
    H[1, 4] = 1.0
    H[2, 5] = 1.0
    R = np.eye(3) * c[C_ZR_NOISE] ** 2
    return att_update(s, H, y, R, c[C_CHI3])


# ---- tip filter --------------------------------------------------------------------------


@njit(cache=True, inline="always")
def tip_propagate(s, c, ux, uy, uz, dt):
    """Per axis: x ← F x + [½Δt², Δt, 0] u, P ← F P Fᵀ + Q (scalar form, no temporaries)."""
    qa = c[C_TIP_ACC] ** 2
    qb = c[C_TIP_BIAS] ** 2 * dt
    h = 0.5 * dt * dt
    for i in range(3):
        u = ux if i == 0 else (uy if i == 1 else uz)
        a = u - s[BA + i]
        s[P + i] += s[V + i] * dt + h * a
        s[V + i] += a * dt
        k = PP + 9 * i
        p00, p01, p02 = s[k], s[k + 1], s[k + 2]
        p11, p12, p22 = s[k + 4], s[k + 5], s[k + 8]
        # A = F P
        a00 = p00 + dt * p01 - h * p02
        a01 = p01 + dt * p11 - h * p12
        a02 = p02 + dt * p12 - h * p22
        a11 = p11 - dt * p12
        a12 = p12 - dt * p22
        # P' = A Fᵀ + Q
        n00 = a00 + dt * a01 - h * a02 + qa * dt * dt * dt / 3.0
        n01 = a01 - dt * a02 + qa * h
        n02 = a02
        n11 = a11 - dt * a12 + qa * dt
        n12 = a12
        n22 = p22 + qb
        s[k], s[k + 1], s[k + 2] = n00, n01, n02
        s[k + 3], s[k + 4], s[k + 5] = n01, n11, n12
        s[k + 6], s[k + 7], s[k + 8] = n02, n12, n22


@njit(cache=True)
def tip_nis(s, i, z, r2):
    """NIS y² / S of a position measurement z of axis i, without updating."""
    S = s[PP + 9 * i] + r2
    y = z - s[P + i]
    return y * y / S


@njit(cache=True)
def tip_update_axis(s, i, z, r2):
    """Scalar position update of axis i: y = z − p_i, H = [1, 0, 0]; Joseph form.

        S = P₀₀ + r²,   K = P·₀ / S,   x ← x + K y
        P ← (I − K H) P (I − K H)ᵀ + K r² Kᵀ:   A = (I − K H) P,  A_ab = P_ab − K_a P_0b,
                                                P'_ab = A_ab − A_a0 K_b + K_a K_b r²

    (scalar loops over the 3x3 block: a matrix product through BLAS costs more than this
    arithmetic, and it runs three times a frame).
    """
    k = PP + 9 * i
    S = s[k] + r2
    y = z - s[P + i]
    K0, K1, K2 = s[k] / S, s[k + 3] / S, s[k + 6] / S
    s[P + i] += K0 * y
    s[V + i] += K1 * y
    s[BA + i] += K2 * y
    r0 = (s[k], s[k + 1], s[k + 2])  # row 0 of P before the update
    Kv = (K0, K1, K2)
    A = np.empty(9)
    for a_ in range(3):
        for b_ in range(3):
            A[3 * a_ + b_] = s[k + 3 * a_ + b_] - Kv[a_] * r0[b_]
    for a_ in range(3):
        for b_ in range(a_, 3):
            v1 = A[3 * a_ + b_] - A[3 * a_] * Kv[b_] + Kv[a_] * Kv[b_] * r2
            v2 = A[3 * b_ + a_] - A[3 * b_] * Kv[a_] + Kv[b_] * Kv[a_] * r2
            v = 0.5 * (v1 + v2)
            s[k + 3 * a_ + b_] = v
            s[k + 3 * b_ + a_] = v
    return y * y / S


@njit(cache=True)
def tip_seed(s, c, x, y, z):
    s[P], s[P + 1], s[P + 2] = x, y, z
    s[T_TIP] = s[T_LAST]
    for i in range(3):
        s[VS + i] = 0.0
    for i in range(3):
        s[V + i] = 0.0
        s[BA + i] = 0.0
        k = PP + 9 * i
        for j in range(9):
            s[k + j] = 0.0
        s[k] = (2.0 * c[C_VIS_POS]) ** 2
        s[k + 4] = c[C_TIP_V0] ** 2
        s[k + 8] = c[C_TIP_B0] ** 2
    s[POS_INIT] = 1.0


# ---- health HMM (X1) ------------------------------------------------------------------------


@njit(cache=True, inline="always")
def hmm_step(s, k, stay, symbol):
    """π ← normalise(B[:, o] ⊙ Aᵀ π), A = stay on the diagonal, (1 − stay)/2 elsewhere."""
    off = 0.5 * (1.0 - stay)
    p0, p1, p2 = s[k], s[k + 1], s[k + 2]
    a0 = stay * p0 + off * (p1 + p2)
    a1 = stay * p1 + off * (p0 + p2)
    a2 = stay * p2 + off * (p0 + p1)
    a0 *= _EMIT[0, symbol]
    a1 *= _EMIT[1, symbol]
    a2 *= _EMIT[2, symbol]
    n = a0 + a1 + a2
    s[k], s[k + 1], s[k + 2] = a0 / n, a1 / n, a2 / n


# ---- one IMU sample ---------------------------------------------------------------------------


@njit(cache=True)
def imu_step(s, c, t, gx, gy, gz, ax, ay, az, row):
    """Process one IMU sample (S frame, raw) at time t; fills ``row`` (layout R_*)."""
    flags = 0
    wx, wy, wz = _rot(c, C_R_TS, gx, gy, gz)  # raw rate in T
    fx, fy, fz = _rot(c, C_R_TS, ax, ay, az)  # specific force in T
    first = not math.isfinite(s[T_LAST])
    dt = 0.0 if first else t - s[T_LAST]
    if dt < 0.0 or dt > 1.0:
        dt = 0.0
    s[T_LAST] = t
    nis_g = math.nan
    # the rate at the sample's instant t_k: an interval mean ω̄_k sits at t_k − Δt/2, so
    # ω(t_k) ≈ ω̄_k + (ω̄_k − ω̄_{k−1})/2; an instantaneous sample is its own
    if c[C_GYRO_INTERVAL] != 0.0 and not first:
        wix, wiy, wiz = 1.5 * wx - 0.5 * s[WPREV], 1.5 * wy - 0.5 * s[WPREV + 1], 1.5 * wz - 0.5 * s[WPREV + 2]
    else:
        wix, wiy, wiz = wx, wy, wz
    s[WPREV], s[WPREV + 1], s[WPREV + 2] = wx, wy, wz
    if s[INIT] == 0.0:
        init_attitude(s, c, fx, fy, fz)
        s[T_GRAV] = t
        s[W_GRAV], s[W_GRAV + 1], s[W_GRAV + 2] = wix, wiy, wiz
        for i in range(3):
            s[CENT_SUM + i] = 0.0
        for i in range(8):
            s[RS_CUR + i] = 0.0
        for i in range(9):
            s[RS_PREV + i] = 0.0
        s[RS_N] = 0.0
        s[RS_T0] = t
    # bias-corrected rate
    ox, oy, oz = wx - s[BG], wy - s[BG + 1], wz - s[BG + 2]
    if dt > 0.0:
        # gyro propagation over [t_{k-1}, t_k]: sample k is the mean rate of the interval
        # ending at t_k (the convention of the simulator and of IMUs that average
        # internally), or, with gyro_interval_mean = 0, an instantaneous rate, for which
        # the trapezoid (ω_{k-1} + ω_k)/2 is the interval's mean
        if c[C_GYRO_INTERVAL] != 0.0:
            att_propagate(s, c, ox, oy, oz, dt)
        else:
            att_propagate(s, c, 0.5 * (s[OMEGA] + ox), 0.5 * (s[OMEGA + 1] + oy), 0.5 * (s[OMEGA + 2] + oz), dt)
        if s[POS_INIT] == 1.0:
            if t - s[T_TIP] <= c[C_TIP_HOLD]:
                # the accelerometer's tip acceleration R_WT (f_T − α × r − ω × (ω × r)) − g e_z
                # is NOT fed in: a tilt error δ leaks g·δ (0.17 m/s² per degree), which
                # integrates into mm/s within a tenth of a second, far above the 0.3 mm/s
                # the travel speed needs (measured: feeding it made the speed RMSE 2-3x
                # worse).  The tip is a vision-driven kinematic model (a = −β, β a slowly
                # walking acceleration); the IMU serves the attitude.
                tip_propagate(s, c, 0.0, 0.0, 0.0, dt)
                a_s = min(1.0, dt / 0.5)
                for i in range(3):
                    s[VS + i] += a_s * (s[V + i] - s[VS + i])
            else:
                # vision tip lost for a while: the double-integrated accelerometer would
                # run away (bias, tilt leaking gravity), so coast at the velocity smoothed
                # over the last 0.5 s (the instantaneous one carries the hand's tremor)
                # along the joint (x); height and aim held (the welder's job is to keep them)
                if t - dt - s[T_TIP] <= c[C_TIP_HOLD]:
                    s[V] = s[VS]
                    s[V + 1] = 0.0
                    s[V + 2] = 0.0
                tip_propagate(s, c, s[BA], s[BA + 1], s[BA + 2], dt)
    s[OMEGA], s[OMEGA + 1], s[OMEGA + 2] = ox, oy, oz
    # rest detector: the mean and variance of ω and f over the block of rest_window_s / 2
    # being summed and the complete one before it (so over the last W/2 … W):
    #     x̄ = Σx / n,   var = Σ|x|² / n − |x̄|²,   rest: var_ω < σ_ω², var_f < σ_f², | |f̄| − g | < acc_reject
    # A motion leaves this window W after it stops (an exponential average of the squares kept
    # a 5 °/s swing above a 0.6 °/s threshold for over a second: the still torch after the pass
    # went unseen).  No rest before the first block is complete.
    if t - s[RS_T0] >= 0.5 * c[C_REST_TAU]:
        for i in range(8):
            s[RS_PREV + i] = s[RS_CUR + i]
            s[RS_CUR + i] = 0.0
        s[RS_PREV + 8] = s[RS_N]
        s[RS_N] = 0.0
        s[RS_T0] = t
    s[RS_CUR] += wx
    s[RS_CUR + 1] += wy
    s[RS_CUR + 2] += wz
    s[RS_CUR + 3] += wx * wx + wy * wy + wz * wz
    s[RS_CUR + 4] += fx
    s[RS_CUR + 5] += fy
    s[RS_CUR + 6] += fz
    s[RS_CUR + 7] += fx * fx + fy * fy + fz * fz
    s[RS_N] += 1.0
    rest = False
    n_w = s[RS_N] + s[RS_PREV + 8]
    if s[RS_PREV + 8] > 0.0:
        mgx = (s[RS_CUR] + s[RS_PREV]) / n_w
        mgy = (s[RS_CUR + 1] + s[RS_PREV + 1]) / n_w
        mgz = (s[RS_CUR + 2] + s[RS_PREV + 2]) / n_w
        mfx = (s[RS_CUR + 4] + s[RS_PREV + 4]) / n_w
        mfy = (s[RS_CUR + 5] + s[RS_PREV + 5]) / n_w
        mfz = (s[RS_CUR + 6] + s[RS_PREV + 6]) / n_w
        var_g = (s[RS_CUR + 3] + s[RS_PREV + 3]) / n_w - (mgx * mgx + mgy * mgy + mgz * mgz)
        var_a = (s[RS_CUR + 7] + s[RS_PREV + 7]) / n_w - (mfx * mfx + mfy * mfy + mfz * mfz)
        amn = math.sqrt(mfx * mfx + mfy * mfy + mfz * mfz)
        # ... and the mean rate that of a still torch given the bias estimate: a smooth turn's
        # rate hardly varies over a quarter second (5 °/s near a swing's peak: std 0.3 °/s)
        #     |ω̄ − b̂|² < σ_ω² + 9 tr(P_bb)
        dgx, dgy, dgz = mgx - s[BG], mgy - s[BG + 1], mgz - s[BG + 2]
        p_bb = s[PA + NE * 3 + 3] + s[PA + NE * 4 + 4] + s[PA + NE * 5 + 5]
        still = dgx * dgx + dgy * dgy + dgz * dgz < c[C_REST_GYR] ** 2 + 9.0 * p_bb
        rest = still and var_g < c[C_REST_GYR] ** 2 and var_a < c[C_REST_ACC] ** 2 and abs(amn - c[C_G]) < c[C_ACC_REJ]
    if rest:
        flags |= F_REST
    # accumulate for the decimated gravity / zero-rate updates
    s[ACC_SUM] += fx
    s[ACC_SUM + 1] += fy
    s[ACC_SUM + 2] += fz
    s[GYR_SUM] += wx
    s[GYR_SUM + 1] += wy
    s[GYR_SUM + 2] += wz
    s[N_ACC] += 1.0
    if c[C_LEVER] != 0.0:
        # centripetal ω × (ω × r) of the lever r = t_TS, bias-corrected ω
        rx, ry, rz = c[C_T_TS], c[C_T_TS + 1], c[C_T_TS + 2]
        ux, uy, uz = oy * rz - oz * ry, oz * rx - ox * rz, ox * ry - oy * rx
        s[CENT_SUM] += oy * uz - oz * uy
        s[CENT_SUM + 1] += oz * ux - ox * uz
        s[CENT_SUM + 2] += ox * uy - oy * ux
    acc_rej = False
    # due when the interval has elapsed, to within 1 µs: stamps computed in different ways
    # (t_ns/1e9 vs t_ns*1e-9) differ by an ulp and must not move the update to the next sample
    if t - s[T_GRAV] >= c[C_GRAV_DT] - 1e-6:
        n = s[N_ACC]
        gfx, gfy, gfz = s[ACC_SUM] / n, s[ACC_SUM + 1] / n, s[ACC_SUM + 2] / n
        tw = t - s[T_GRAV]
        if c[C_LEVER] != 0.0 and tw > 0.0 and math.isfinite(tw):
            # f̄ − (ᾱ × r + c̄): the gravity (and the tip's slow acceleration) alone
            lx, ly, lz = lever_acceleration(c, s[W_GRAV], s[W_GRAV + 1], s[W_GRAV + 2], wix, wiy, wiz, tw,
                                            s[CENT_SUM] / n, s[CENT_SUM + 1] / n, s[CENT_SUM + 2] / n)
            gfx, gfy, gfz = gfx - lx, gfy - ly, gfz - lz
        nis = gravity_update(s, c, gfx, gfy, gfz)
        symbol = 0
        if nis < 0.0:
            acc_rej = True
            symbol = 1
        else:
            nis_g = nis
            if nis > c[C_CHI2]:
                symbol = 1
        sat = max(abs(gx), abs(gy), abs(gz)) >= c[C_GYR_RANGE] or max(abs(ax), abs(ay), abs(az)) >= c[C_ACC_RANGE]
        # bias drifting faster than any thermal drift: the gyro (or its model) is off
        dtg = t - s[T_GRAV]
        if dtg > 0.0 and math.isfinite(dtg):
            dr = math.sqrt((s[BG] - s[BPREV]) ** 2 + (s[BG + 1] - s[BPREV + 1]) ** 2 + (s[BG + 2] - s[BPREV + 2]) ** 2) / dtg
            if dr > c[C_DRIFT_MAX] and symbol == 0:
                symbol = 1
        if sat:
            symbol = 2
        hmm_step(s, HI, c[C_HSTAY], symbol)
        if rest:
            zero_rate_update(s, c, s[GYR_SUM] / n, s[GYR_SUM + 1] / n, s[GYR_SUM + 2] / n)
        for i in range(3):
            s[ACC_SUM + i] = 0.0
            s[GYR_SUM + i] = 0.0
            s[CENT_SUM + i] = 0.0
        s[N_ACC] = 0.0
        s[T_GRAV] = t
        s[W_GRAV], s[W_GRAV + 1], s[W_GRAV + 2] = wix, wiy, wiz
        for i in range(3):
            s[BPREV + i] = s[BG + i]
        s[NIS_G] = nis_g
    if acc_rej:
        flags |= F_ACC_REJ
    flags |= F_INIT
    # vision staleness: frames stopped arriving altogether -> lost
    if c[C_USE_VIS] != 0.0 and math.isfinite(s[T_FRAME]) and t - s[T_FRAME] > 0.5:
        s[HV], s[HV + 1], s[HV + 2] = 0.0, 0.0, 1.0
    if c[C_USE_VIS] != 0.0 and s[HV + 2] < 0.5 and t - s[T_VIS] < c[C_RECOVER]:
        flags |= F_VIS_OK
    if s[HI + 2] < 0.5:
        flags |= F_IMU_OK
    if t - s[T_VIS] > c[C_RECOVER]:
        flags |= F_RECOVER
    prev = int(s[FLAGS])
    flags |= prev & (F_VIS_USED | F_VIS_REJ)  # vision events since the previous sample
    s[FLAGS] = 0.0
    _write_row(s, c, row, flags, nis_g)
    return flags


@njit(cache=True, inline="always")
def _write_row(s, c, row, flags, nis_g):
    for i in range(4):
        row[R_Q + i] = s[Q + i]
    # the tip is output while it has a vision tip within tip_coast_max_s (coasting longer,
    # it is the last velocity carried on, not a measurement: NaN, the angles go on)
    # (both comparisons evaluated, no short-circuit: this runs at the IMU rate, and numba's
    # branching `and` here cost 40 ns a sample, more than the rest of the row)
    coasting = (c[C_TIP_COAST_MAX] > 0.0) & (s[T_LAST] - s[T_TIP] > c[C_TIP_COAST_MAX])
    if (s[POS_INIT] == 1.0) & (not coasting):
        row[R_TIP] = s[P]
        row[R_TIP + 1] = s[P + 1]
        row[R_TIP + 2] = s[P + 2]
        for i in range(3):
            row[R_VTIP + i] = s[V + i]
            row[R_PPDIAG + i] = s[PP + 9 * i]
    else:
        for i in range(3):
            row[R_TIP + i] = math.nan
            row[R_VTIP + i] = math.nan
            row[R_PPDIAG + i] = math.nan
    for i in range(3):
        row[R_BG + i] = s[BG + i]
    for i in range(3):
        row[R_BD + i] = s[BD + i]
    for i in range(NE):
        row[R_PDIAG + i] = s[PA + (NE + 1) * i]
    for blk in range(2):
        o = 3 * blk
        row[R_POFF + 3 * blk] = s[PA + NE * o + o + 1]
        row[R_POFF + 3 * blk + 1] = s[PA + NE * o + o + 2]
        row[R_POFF + 3 * blk + 2] = s[PA + NE * (o + 1) + o + 2]
    row[R_INIT] = s[INIT]
    row[R_FLAGS] = flags
    row[R_NISG] = nis_g
    row[R_HV] = s[HV]
    row[R_HI] = s[HI]


# ---- one vision observation -------------------------------------------------------------------


@njit(cache=True)
def _heading_scan(s, c, alpha, tx, ty, tz):
    """Fix the heading once from the first good silhouette angle.

    Rotate q about world Z by ψ in 1° steps; among the headings whose predicted angle
    matches α within 3°, take the one nearest the current (assumed) heading.
    """
    best = 1e9
    best_psi = 0.0
    for k in range(360):
        psi = (k - 180) * math.pi / 180.0
        e = exp_s(0.0, 0.0, 0.5 * psi)
        w, x, y, z = mul_s(e[0], e[1], e[2], e[3], s[Q], s[Q + 1], s[Q + 2], s[Q + 3])
        err = abs(_wrap(alpha - predict_angle(c, w, x, y, z, tx, ty, tz)))
        cost = abs(psi) if err < 0.05 else 1e3 + err
        if cost < best:
            best = cost
            best_psi = psi
    e = exp_s(0.0, 0.0, 0.5 * best_psi)
    w, x, y, z = mul_s(e[0], e[1], e[2], e[3], s[Q], s[Q + 1], s[Q + 2], s[Q + 3])
    s[Q], s[Q + 1], s[Q + 2], s[Q + 3] = normalize_s(w, x, y, z)
    s[INIT] = 2.0


@njit(cache=True)
def vision_step(s, c, o, d):
    """Process one frame's observation row ``o`` (layout O_*); diagnostics into ``d``."""
    for i in range(N_DIAG):
        d[i] = math.nan
    d[D_USED] = 0.0
    t = o[O_T]
    s[T_FRAME] = t
    kind = int(o[O_KIND])
    qual = o[O_QUAL]
    if c[C_USE_VIS] == 0.0 or s[INIT] == 0.0:
        return 0
    # a marker frame flagged ambiguous (its two IPPE solutions fit the corners about equally
    # well) carrying both and the marker's origin: once the orientation is fixed, the
    # prediction may tell them apart (marker_branch below); it then counts with the quality it
    # has apart from the ambiguity
    resolvable = (kind == 2 and c[C_RESOLVE_AMB] != 0.0 and s[INIT] == 2.0 and math.isfinite(o[O_QWT2])
                  and math.isfinite(o[O_PM]) and o[O_QRES] >= c[C_MIN_Q])
    if kind == 0 or not (qual >= c[C_MIN_Q] or resolvable):
        d[D_SYMBOL] = 2.0
        hmm_step(s, HV, c[C_HSTAY], 2)
        return 0
    if resolvable:
        qual = o[O_QRES]
    recovering = t - s[T_VIS] > c[C_RECOVER]
    qf = max(qual, 0.05)
    # orientation extrapolated from the last IMU sample to the frame's capture time
    dtx = t - s[T_LAST]
    if not math.isfinite(dtx) or abs(dtx) > 0.1:
        dtx = 0.0
    e = exp_s(0.5 * dtx * s[OMEGA], 0.5 * dtx * s[OMEGA + 1], 0.5 * dtx * s[OMEGA + 2])
    qw, qx, qy, qz = mul_s(s[Q], s[Q + 1], s[Q + 2], s[Q + 3], e[0], e[1], e[2], e[3])
    used = False
    nis = math.nan
    if kind == 1:
        if c[C_HAS_CAM] == 0.0:
            return 0
        tx, ty, tz = o[O_TIP], o[O_TIP + 1], o[O_TIP + 2]
        if not math.isfinite(tx):
            if s[POS_INIT] != 1.0:
                return 0
            tx, ty, tz = s[P], s[P + 1], s[P + 2]
        alpha = o[O_ANGLE]
        if s[INIT] == 1.0 and c[C_HEADING_SCAN] != 0.0:
            _heading_scan(s, c, alpha, tx, ty, tz)
            qw, qx, qy, qz = mul_s(s[Q], s[Q + 1], s[Q + 2], s[Q + 3], e[0], e[1], e[2], e[3])
        # the axis: by its plane through the camera centre (the measurement is h = 0), else by
        # the in-image angle α of the chord tail -> tip (the measurement is α)
        nx, ny, nz = o[O_PLANE], o[O_PLANE + 1], o[O_PLANE + 2]
        plane = c[C_AXIS_PLANE] != 0.0 and math.isfinite(nx)
        if plane:
            h0 = predict_plane(c, qw, qx, qy, qz, nx, ny, nz, tx, ty, tz)
            plane = math.isfinite(h0)
        if not plane:
            h0 = predict_angle(c, qw, qx, qy, qz, tx, ty, tz)
        H = np.zeros((1, NE))
        eps = 1e-6
        for j in range(3):
            v0 = 0.5 * eps if j == 0 else 0.0
            v1 = 0.5 * eps if j == 1 else 0.0
            v2 = 0.5 * eps if j == 2 else 0.0
            de = exp_s(v0, v1, v2)
            w2, x2, y2, z2 = mul_s(qw, qx, qy, qz, de[0], de[1], de[2], de[3])
            if plane:
                H[0, j] = (predict_plane(c, w2, x2, y2, z2, nx, ny, nz, tx, ty, tz) - h0) / eps
            else:
                H[0, j] = _wrap(predict_angle(c, w2, x2, y2, z2, tx, ty, tz) - h0) / eps
        if c[C_RAY_ONLY] != 0.0:
            # the in-image angle measures the rotation about the viewing ray d; the
            # other two directions only through perspective, which an unmodelled aim
            # (tip off the plane y = 0) or a guessed tip corrupts: keep H's part along d
            #     H ← (H d) dᵀ,  d = R_WTᵀ (p − C_W) / |p − C_W|,  C_W = −R_CWᵀ t_CW (C_CAM_C)
            dx_, dy_, dz_ = rotate_s(qw, -qx, -qy, -qz, tx - c[C_CAM_C], ty - c[C_CAM_C + 1], tz - c[C_CAM_C + 2])
            dn = math.sqrt(dx_ * dx_ + dy_ * dy_ + dz_ * dz_)
            if dn > 0.0:
                dx_, dy_, dz_ = dx_ / dn, dy_ / dn, dz_ / dn
                hd = H[0, 0] * dx_ + H[0, 1] * dy_ + H[0, 2] * dz_
                H[0, 0], H[0, 1], H[0, 2] = hd * dx_, hd * dy_, hd * dz_
        y = np.array([-h0 if plane else _wrap(alpha - h0)])
        sig = c[C_VIS_ANGLE] / qf
        if s[HV + 1] > 0.5:  # degraded: trust it less
            sig *= 2.0
        R = np.eye(1) * sig * sig
        gate = c[C_CHI1]
        if s[HV + 2] >= 0.5 and not recovering:
            gate = c[C_CHI1] * 0.25  # HMM says lost: only unmistakable frames re-open it
        nis = att_update(s, H, y, R, gate)
        used = nis <= gate
        d[D_INNOV] = y[0]
    else:
        # marker: y = 2 log(q̂* ⊗ q_meas), H = [I, 0, 0]
        mw, mx, my, mz = o[O_QWT], o[O_QWT + 1], o[O_QWT + 2], o[O_QWT + 3]
        if s[INIT] == 1.0:
            # pose gives the full orientation: adopt it (extrapolated back to now)
            w2, x2, y2, z2 = mul_s(mw, mx, my, mz, e[0], -e[1], -e[2], -e[3])
            s[Q], s[Q + 1], s[Q + 2], s[Q + 3] = normalize_s(w2, x2, y2, z2)
            for i in range(3):
                for j in range(3):
                    s[PA + NE * i + j] = (c[C_VIS_ROT] / qf) ** 2 * (1.0 if i == j else 0.0)
            s[INIT] = 2.0
            qw, qx, qy, qz = mul_s(s[Q], s[Q + 1], s[Q + 2], s[Q + 3], e[0], e[1], e[2], e[3])
        y = rot_innovation(qw, qx, qy, qz, mw, mx, my, mz)
        H = np.zeros((3, NE))
        H[0, 0] = 1.0
        H[1, 1] = 1.0
        H[2, 2] = 1.0
        R = _marker_rot_noise(s, c, o, O_SROT, O_SROTC, qf)
        gate = c[C_CHI3]
        if s[HV + 2] >= 0.5 and not recovering:
            gate = c[C_CHI3] * 0.25
        if resolvable:
            # an ambiguous frame: the branch the prediction supports (marker_branch) vouches
            # for the frame, whose marker origin then corrects the tip; its rotation does not
            # correct the attitude — ambiguity means a near head-on view, whose tilt is the
            # least determined of all (0.9 m: the fused work angle 0.9 -> 1.5° when it did)
            y_b = rot_innovation(qw, qx, qy, qz, o[O_QWT2], o[O_QWT2 + 1], o[O_QWT2 + 2], o[O_QWT2 + 3])
            pick, na, nb = marker_branch(s, H, y, R, y_b, _marker_rot_noise(s, c, o, O_SROT2, O_SROTC2, qf), gate)
            d[D_BRANCH] = float(pick)
            if pick == 1:
                y = y_b
            nis = na if pick == 0 else (nb if pick == 1 else min(na, nb))
            used = pick >= 0
        else:
            nis = att_update(s, H, y, R, gate)
            used = nis <= gate
        d[D_INNOV] = y[0]
        d[D_INNOV + 1] = y[1]
        d[D_INNOV + 2] = y[2]
    d[D_NIS] = nis
    # health symbol: good-looking, doubtful, outlier
    symbol = 0
    if not used:
        symbol = 2
    elif qual < 0.5 or nis > 0.25 * (c[C_CHI1] if kind == 1 else c[C_CHI3]):
        symbol = 1
    d[D_SYMBOL] = symbol
    hmm_step(s, HV, c[C_HSTAY], symbol)
    if used:
        s[T_VIS] = t
        d[D_USED] = 1.0
        s[FLAGS] = float(int(s[FLAGS]) | F_VIS_USED)
        _tip_from_vision(s, c, o, kind, qf, d)
    else:
        s[FLAGS] = float(int(s[FLAGS]) | F_VIS_REJ)
    return 1 if used else 0


@njit(cache=True)
def rot_innovation(qw, qx, qy, qz, mw, mx, my, mz):
    """The marker's rotation innovation y = 2 log(q̂* ⊗ q_meas) (a rotation vector in T)."""
    rw, rx_, ry_, rz_ = mul_s(qw, -qx, -qy, -qz, mw, mx, my, mz)
    if rw < 0.0:
        rw, rx_, ry_, rz_ = -rw, -rx_, -ry_, -rz_
    sn = math.sqrt(rx_ * rx_ + ry_ * ry_ + rz_ * rz_)
    f = 2.0 if sn < 1e-12 else 2.0 * math.atan2(sn, rw) / sn
    return np.array([rx_ * f, ry_ * f, rz_ * f])


@njit(cache=True)
def _marker_rot_noise(s, c, o, col, col_off, qf):
    """R = C / q² from the pose's rotation covariance C in T: stds in columns col..col+2 (the
    setting's σ where not given, then diagonal), off-diagonals [01, 02, 12] in col_off.. where
    given; ×4 while the health model calls vision degraded.

    The full C, not its diagonal: a small marker's rotation is known well about the line of
    sight and poorly in tilt, along directions that are no torch axis (at 0.7 m correlations
    of ±0.9, principal stds 0.09°, 1.3° and 12°, diagonal stds 12°, 0.25° and 2.8°).  The
    diagonal alone keeps each axis's variance but not which combinations are known: along
    the weak direction it claimed ~20× the information there is, and in the medium one too
    little.  (A gmaw-marker pass at 0.7 m: fused work angle 1.28 → 0.89°, speed 0.37 → 0.23
    mm/s; at the scenario's distance the speed 0.08–0.13 mm/s gains up to 11 %.)  A C that is
    not positive definite (round-off) falls back to its diagonal.
    """
    R = np.zeros((3, 3))
    full = True
    for i in range(3):
        sr = o[col + i]
        if not (math.isfinite(sr) and sr > 0.0):
            sr = c[C_VIS_ROT]
            full = False
        R[i, i] = (sr / qf) ** 2
    if full and math.isfinite(o[col_off]) and math.isfinite(o[col_off + 1]) and math.isfinite(o[col_off + 2]):
        q2 = qf * qf
        r01, r02, r12 = o[col_off] / q2, o[col_off + 1] / q2, o[col_off + 2] / q2
        # positive definite (Sylvester: the leading minors), else the diagonal alone
        m2 = R[0, 0] * R[1, 1] - r01 * r01
        det = m2 * R[2, 2] - R[0, 0] * r12 * r12 - R[1, 1] * r02 * r02 + 2.0 * r01 * r02 * r12
        if m2 > 1e-12 * R[0, 0] * R[1, 1] and det > 1e-12 * R[0, 0] * R[1, 1] * R[2, 2]:
            R[0, 1] = R[1, 0] = r01
            R[0, 2] = R[2, 0] = r02
            R[1, 2] = R[2, 1] = r12
    if s[HV + 1] > 0.5:
        R *= 4.0
    return R


@njit(cache=True)
def marker_branch(s, H, ya, Ra, yb, Rb, gate):
    r"""Which of an ambiguous marker frame's two poses the prediction supports.

    Each candidate k (a: the tracker's first IPPE solution, b: the other, its mirror tilt
    about the line of sight) has its innovation y_k and noise R_k; against the predicted
    attitude

        NIS_k = y_kᵀ (H P Hᵀ + R_k)⁻¹ y_k,

    and the frame is resolved to the candidate that alone passes the gate χ²:
    a if NIS_a ≤ χ² < NIS_b, b if NIS_b ≤ χ² < NIS_a, else unresolved (−1: both pass — the
    prediction is too vague to choose —, or neither — an outlier).  Returns
    (pick, NIS_a, NIS_b).
    """
    na = att_nis(s, H, ya, Ra)
    nb = att_nis(s, H, yb, Rb)
    if na <= gate < nb:
        return 0, na, nb
    if nb <= gate < na:
        return 1, na, nb
    return -1, na, nb


@njit(cache=True)
def tip_noise_xz(r2, s_al, s_ac, ax, az):
    r"""Variances of a silhouette tip's x and z on the side plane (m²).

    The tracker places the tip along the torch's image axis with std s_al and across it
    with s_ac (the fitted midline: far smaller); on the side plane the axis runs along
    d = (a_x, a_z) / |(a_x, a_z)| (a = R_WT e_z) and across along n = (−d_z, d_x), so

        Σ = r² I + s_al² d dᵀ + s_ac² n nᵀ,   R_x = Σ_xx = r² + s_al² d_x² + s_ac² d_z²,
                                               R_z = Σ_zz = r² + s_al² d_z² + s_ac² d_x²

    (r² the position floor).  The tip filter updates x and z apart, each with its own
    marginal variance (the x–z correlation (s_al² − s_ac²) d_x d_z is not used; each
    axis's update stays consistent on its own).  A torch seen end-on (|(a_x, a_z)| <
    0.1) gives no direction: both take s_al.
    """
    nn = math.hypot(ax, az)
    if not nn > 0.1:
        return r2 + s_al * s_al, r2 + s_al * s_al
    dx, dz = ax / nn, az / nn
    return r2 + s_al * s_al * dx * dx + s_ac * s_ac * dz * dz, r2 + s_al * s_al * dz * dz + s_ac * s_ac * dx * dx


@njit(cache=True)
def _depth(c, x, y, z):
    """Z_C of a point in W: its depth in front of the camera, m (row 3 of R_CW, t_CW)."""
    return c[C_R_CW + 6] * x + c[C_R_CW + 7] * y + c[C_R_CW + 8] * z + c[C_T_CW + 2]


@njit(cache=True)
def silhouette_tip_noise(c, o, r2, sp, tq, zc, ax, az):
    r"""x and z variances (m²) of a silhouette tip: the tracker's σ along the axis sp (px)
    and across it (O_TSIG_AC), as metres at the tip's depth Z_C, the along one scaled by the
    tip quality tq as the frame quality scales the floor r², split by :func:`tip_noise_xz`:

        σ_al = sp Z_C / (f_x min(1, tq)),   σ_ac = min(σ_al, σ_ac,px Z_C / f_x)
    """
    scale = abs(zc) / c[C_FX]
    sm = sp * scale
    if math.isfinite(tq) and tq > 0.0:
        sm /= min(1.0, tq)
    sa = sm
    if math.isfinite(o[O_TSIG_AC]) and o[O_TSIG_AC] > 0.0:
        sa = min(sm, o[O_TSIG_AC] * scale)
    return tip_noise_xz(r2, sm, sa, ax, az)


@njit(cache=True)
def rigid_distance(b0, b1, b2, a0, a1, a2, r0, r1, r2):
    r"""The rigid torch's distance D from its body end to the tip, from one frame.

    The tip T (measured: the electrode's end seen) lies on the side plane, the body's end E
    = T − D a on the ray C + l r through its pixel (a = R_WT e_z the torch axis, r the
    unit ray, C the camera centre).  Least squares over (D, l) of |T − D a − C − l r|²,
    with b = T − C and k = a·r (a, r unit):

        D = (a·b − k r·b) / (1 − k²)

    NaN when the axis lies along the ray (|k| > 0.999: seen end-on).
    """
    k = a0 * r0 + a1 * r1 + a2 * r2
    if abs(k) > 0.999:
        return math.nan
    ab = a0 * b0 + a1 * b1 + a2 * b2
    rb = r0 * b0 + r1 * b1 + r2 * b2
    return (ab - k * rb) / (1.0 - k * k)


@njit(cache=True)
def rigid_place(cw0, cw1, cw2, r0, r1, r2, a0, a1, a2, D):
    r"""The tip of the rigid torch from its body end's ray and the learned distance D.

    The body's end E = C + λ r on its ray, the tip T = E + D a on the side plane y = 0:

        λ = −(C_y + D a_y) / r_y,   T = C + λ r + D a

    Returns (T_x, T_y, T_z), NaN when the ray runs along the plane (|r_y| < 1e-6) or the
    end would lie behind the camera (λ ≤ 0).
    """
    if abs(r1) < 1e-6:
        return math.nan, math.nan, math.nan
    lam = -(cw1 + D * a1) / r1
    if lam <= 0.0:
        return math.nan, math.nan, math.nan
    return cw0 + lam * r0 + D * a0, 0.0, cw2 + lam * r2 + D * a2


@njit(cache=True)
def _rigid_learn(s, t, D, var, tau):
    """Add one frame's D (var, m²) to the sums at RIG, after forgetting them by e^{−Δt/τ}."""
    f = 1.0
    if s[RIG + RD_N] > 0.0:
        f = math.exp(-max(0.0, t - s[RIG + RD_T]) / tau)
    w = 1.0 / var
    s[RIG + RD_N] = f * s[RIG + RD_N] + 1.0
    s[RIG + RD_W] = f * s[RIG + RD_W] + w
    s[RIG + RD_SUM] = f * s[RIG + RD_SUM] + w * D
    s[RIG + RD_VAR] = f * s[RIG + RD_VAR] + w * var
    s[RIG + RD_T] = t


@njit(cache=True)
def rigid_sightings(s, c):
    """The distance the frames that saw the electrode give, from the sums at RIG:
    (D_s = Σw D / Σw, σ_s² = Σw σ² / Σw) in m, m², or NaNs with fewer than C_RIGID_MIN_N."""
    if s[RIG + RD_N] >= c[C_RIGID_MIN_N] and s[RIG + RD_W] > 0.0:
        return s[RIG + RD_SUM] / s[RIG + RD_W], s[RIG + RD_VAR] / s[RIG + RD_W]
    return math.nan, math.nan


@njit(cache=True)
def rigid_statement_agrees(s, c):
    """1 when the stated distance agrees with the sightings' (within 3 √(σ_s² + σ₀²), see
    :func:`rigid_estimate`), 0 when it does not, −1 when there is no statement or too few
    sightings to judge it by."""
    ds, vs = rigid_sightings(s, c)
    if not (math.isfinite(c[C_RIGID_D0]) and math.isfinite(ds)):
        return -1
    return 1 if (ds - c[C_RIGID_D0]) ** 2 <= 9.0 * (vs + c[C_RIGID_D0_VAR]) else 0


@njit(cache=True)
def rigid_estimate(s, c):
    r"""The rigid torch's distance D̂ and its σ̂² (m, m²) from the sightings
    (:func:`rigid_sightings`: D_s, σ_s²) and the distance stated for the torch (D₀ =
    C_RIGID_D0, σ₀² = C_RIGID_D0_VAR).  The sightings' errors share the electrode end's
    bias, so together they are worth one frame of σ_s, not n of them; the two estimates
    combine by their variances,

        D̂ = (D_s / σ_s² + D₀ / σ₀²) / (1 / σ_s² + 1 / σ₀²),   σ̂² = 1 / (1 / σ_s² + 1 / σ₀²)

    unless they disagree by more than 3 √(σ_s² + σ₀²) (:func:`rigid_statement_agrees`):
    then the statement is not what the camera sees (another torch, a new stick-out) and
    D_s alone is used.  Either alone where the other is missing; NaNs without both.
    """
    ds, vs = rigid_sightings(s, c)
    d0, v0 = c[C_RIGID_D0], c[C_RIGID_D0_VAR]
    if not math.isfinite(d0):
        return ds, vs
    if not math.isfinite(ds):
        return d0, v0
    if rigid_statement_agrees(s, c) == 0:
        return ds, vs
    return (ds / vs + d0 / v0) / (1.0 / vs + 1.0 / v0), 1.0 / (1.0 / vs + 1.0 / v0)


@njit(cache=True)
def _tip_measured(o):
    """The frame's tip is its own measured electrode end (the tracker's O_TMEAS; without it,
    tip quality >= 0.6)."""
    if math.isfinite(o[O_TMEAS]):
        return o[O_TMEAS] == 1.0
    return math.isfinite(o[O_TQ]) and o[O_TQ] >= 0.6


@njit(cache=True)
def _rigid_tip(s, c, o, z0, z1, z2, zc):
    r"""Learn the rigid torch's distance from a measured tip, or place a tip from it.

    A silhouette frame with the body's end (O_END, its ray; O_END_SIG its σ_e in px) and
    a tip the tracker measured (O_TMEAS: this frame's electrode end seen; without the flag,
    tip quality ≥ 0.6) adds
    D_j = :func:`rigid_distance` with weight w_j = 1 / σ_j², σ_j² = (σ_tip² + σ_e²)
    (Z_C / f_x)² (px -> m at the tip's depth), to sums forgotten with time constant τ
    (:func:`_rigid_learn`):

        S ← S e^{−Δt/τ} for S in (n, Σw, Σw D, Σw σ²),   then n += 1, Σw += w_j, ...
        D̂ = Σw D / Σw,   σ̂² = Σw σ² / Σw

    (σ̂ is a typical measured tip's σ, not divided by n: their errors share the electrode
    end's bias; a distance stated for the torch is combined with them by
    :func:`rigid_estimate`).  A frame whose tip the tracker only placed (the arc's glare
    hides the electrode, only the cup's end is seen, or its own track's distance placed
    it) gets T = :func:`rigid_place` with

        σ_T² = σ̂² + (σ_e Z_C / f_x)² + D̂² σ_θ²

    (σ_θ² the larger attitude variance about the axes across the torch: a tilt δθ moves
    the tip by D̂ δθ) — if at least C_RIGID_MIN_N frames or a stated distance are behind
    D̂, σ_T is below the placed tip's own (σ_px / quality, as the filter would weigh it), and the two agree
    along the axis within 3 σ of their difference (else the body's end is not what it
    was).  Tips placed on the body's end alone (the stick-out placed mid-way) teach the
    causal filter nothing: carrying an early placement through the glare repeats its
    error (offline, a pass without a measured tip pools all its placements instead, see
    :func:`_placed_distance`).  Returns
    (T_x, T_y, T_z, σ_w in px at the depth) or NaNs (nothing placed), with the frame's own
    part of the error as the measurement's:

        σ_w² = σ_T² − σ̂² = (σ_e Z_C / f_x)² + D̂² σ_θ²

    σ̂² is the error of the one distance every placed frame uses: the same offset along the
    axis in all of them, which no averaging over frames removes.  Counted as each frame's
    own, it made the tip's smoother discount placed tips that follow the torch to 0.05–0.1 mm
    (their scatter about the truth) as if each were ±1 mm off: the travel speed lagged
    (17 passes: 0.26 → 0.245 mm/s mean with it left out, CTWD 1.10 → 1.09 mm).
    """
    nan = math.nan
    if c[C_RIGID] == 0.0 or not math.isfinite(o[O_END]) or s[INIT] < 2.0:
        return nan, nan, nan, nan
    tq = o[O_TQ]
    sp = o[O_TSIG]
    if not (math.isfinite(sp) and sp > 0.0 and math.isfinite(tq) and tq > 0.0):
        return nan, nan, nan, nan
    r0, r1, r2 = o[O_END], o[O_END + 1], o[O_END + 2]
    a0, a1, a2 = rotate_s(s[Q], s[Q + 1], s[Q + 2], s[Q + 3], 0.0, 0.0, 1.0)
    cw0, cw1, cw2 = c[C_CAM_C], c[C_CAM_C + 1], c[C_CAM_C + 2]
    scale = abs(zc) / c[C_FX]  # m per px at the tip's depth
    se = o[O_END_SIG] if math.isfinite(o[O_END_SIG]) else 0.0
    if _tip_measured(o):
        D = rigid_distance(z0 - cw0, z1 - cw1, z2 - cw2, a0, a1, a2, r0, r1, r2)
        if math.isfinite(D) and D > 0.0:
            _rigid_learn(s, o[O_T], D, (sp * sp + se * se) * scale * scale, c[C_RIGID_TAU])
        return nan, nan, nan, nan
    D, var_D = rigid_estimate(s, c)
    if not math.isfinite(D):
        return nan, nan, nan, nan
    return _rigid_placement(c, o, z0, z1, z2, zc, a0, a1, a2, D, var_D, max(s[PA], s[PA + NE + 1]))


@njit(cache=True)
def _rigid_placement(c, o, z0, z1, z2, zc, a0, a1, a2, D, var_D, p_th):
    """The placement of :func:`_rigid_tip` with a given distance D (variance var_D, m²), axis
    a and tilt variance p_th: (T_x, T_y, T_z, σ_T px) or NaNs where a guard refuses it."""
    nan = math.nan
    tq = o[O_TQ]
    sp = o[O_TSIG]
    scale = abs(zc) / c[C_FX]
    se = o[O_END_SIG] if math.isfinite(o[O_END_SIG]) else 0.0
    t0, t1, t2 = rigid_place(c[C_CAM_C], c[C_CAM_C + 1], c[C_CAM_C + 2], o[O_END], o[O_END + 1], o[O_END + 2],
                             a0, a1, a2, D)
    if not math.isfinite(t0):
        return nan, nan, nan, nan
    own = (se * scale) ** 2 + D * D * p_th  # this frame's own part (σ_w²)
    var = var_D + own
    placed = (sp / min(1.0, tq)) * scale
    if var >= placed * placed:
        return nan, nan, nan, nan
    # the two placements must agree along the axis within 3 σ of their difference
    along = (t0 - z0) * a0 + (t1 - z1) * a1 + (t2 - z2) * a2
    if along * along > 9.0 * (var + (sp * scale) ** 2):
        return nan, nan, nan, nan
    return t0, t1, t2, math.sqrt(own) / scale


@njit(cache=True)
def _rigid_candidate(o, d):
    """A silhouette frame with the body's end whose tip the causal filter accepted (its
    diagnostics row ``d`` has D_TIP_Z), with a usable tip σ and quality."""
    if o[O_KIND] != 1.0 or not math.isfinite(o[O_END]) or not math.isfinite(d[D_TIP_Z]):
        return False
    sp, tq = o[O_TSIG], o[O_TQ]
    return math.isfinite(sp) and sp > 0.0 and math.isfinite(tq) and tq > 0.0


@njit(cache=True)
def _placed_distance(c, obs, q, diag):
    r"""The rigid torch's distance from tips the tracker only placed, over the whole pass:
    (D̂, σ̂²) in m, m², or NaNs with fewer than C_RIGID_MIN_N such frames.

    Where no frame of the pass saw the electrode, every tip was placed (the arc's glare;
    the cup's end with the stick-out taken mid-way) and each placement carries its own
    error along the axis, which changes when the placement does (arc on, arc off).  They
    all place the same rigid distance D from the body's end, so its weighted mean over the
    frames the filter accepted, as in :func:`_rigid_tip`,

        D̂ = Σ w_j D_j / Σ w_j,   σ̂² = Σ w_j σ_j² / Σ w_j,   w_j = 1 / σ_j²,

    placed through every frame's body end keeps the torch's length fixed: the tip no
    longer jumps by the placements' difference when they change, and follows the body
    end's small σ rather than each placement's scatter.  Its error along the axis is the
    placements' mean one (σ̂, shared by every frame).
    """
    sw = 0.0
    swd = 0.0
    swv = 0.0
    n = 0
    for j in range(obs.shape[0]):
        o = obs[j]
        if not _rigid_candidate(o, diag[j]) or not math.isfinite(o[O_TIP]):
            continue
        sp = o[O_TSIG]
        z0, z1, z2 = o[O_TIP], o[O_TIP + 1], o[O_TIP + 2]
        a0, a1, a2 = rotate_s(q[j, 0], q[j, 1], q[j, 2], q[j, 3], 0.0, 0.0, 1.0)
        D = rigid_distance(z0 - c[C_CAM_C], z1 - c[C_CAM_C + 1], z2 - c[C_CAM_C + 2], a0, a1, a2,
                           o[O_END], o[O_END + 1], o[O_END + 2])
        if not (math.isfinite(D) and D > 0.0):
            continue
        scale = abs(_depth(c, z0, z1, z2)) / c[C_FX]
        se = o[O_END_SIG] if math.isfinite(o[O_END_SIG]) else 0.0
        var = (sp * sp + se * se) * scale * scale
        sw += 1.0 / var
        swd += D / var
        swv += 1.0
        n += 1
    if n < c[C_RIGID_MIN_N] or not sw > 0.0:
        return math.nan, math.nan
    return swd / sw, swv / sw


@njit(cache=True)
def rigid_replace_batch(s_end, c, obs, q, p_th, diag):
    r"""Offline: the placed tips the causal filter used, placed again with the distance
    learned over the whole pass (the final state's D̂, σ̂) — frames before D̂ was ready, or
    while it rested on a few early sightings, get the pass's best distance, as the
    fixed-interval smoother uses the frames after each instant.  ``q`` (M, 4) and ``p_th``
    (M,) are the filter's attitude and tilt variance at each frame; ``diag`` (M, N_DIAG)
    is updated in place: D_TIP_Z / D_TIP_R of x and z (what the smoother reads) and
    D_RIGID.  Only frames whose tip the filter accepted (D_TIP_Z finite) are touched.
    D̂ is :func:`rigid_estimate`'s (the measured frames and the stated distance); with
    neither, the one every placement of the pass agrees on (:func:`_placed_distance`).
    Returns (frames placed, D̂ in m or NaN, 1.0 when D̂ came from placed tips, else 0.0).
    """
    if c[C_RIGID] == 0.0:
        return 0, math.nan, 0.0
    pooled = 0.0
    D, var_D = rigid_estimate(s_end, c)
    if not math.isfinite(D):
        D, var_D = _placed_distance(c, obs, q, diag)
        pooled = 1.0
        if not math.isfinite(D):
            return 0, math.nan, pooled
    n = 0
    for j in range(obs.shape[0]):
        o = obs[j]
        if not _rigid_candidate(o, diag[j]) or _tip_measured(o):
            continue
        z0, z1, z2 = o[O_TIP], o[O_TIP + 1], o[O_TIP + 2]
        a0, a1, a2 = rotate_s(q[j, 0], q[j, 1], q[j, 2], q[j, 3], 0.0, 0.0, 1.0)
        t0, t1, t2, sr = _rigid_placement(c, o, z0, z1, z2, _depth(c, z0, z1, z2), a0, a1, a2, D, var_D, p_th[j])
        if not math.isfinite(t0):
            continue
        # the measurement noise _tip_from_vision gives a rigid tip (tip quality 1)
        r = c[C_VIS_POS] / max(o[O_QUAL], 0.05)
        r2x, r2z = silhouette_tip_noise(c, o, r * r, sr, 1.0, _depth(c, t0, t1, t2), a0, a2)
        diag[j, D_TIP_Z], diag[j, D_TIP_Z + 2] = t0, t2
        diag[j, D_TIP_R], diag[j, D_TIP_R + 2] = r2x, r2z
        diag[j, D_RIGID] = 1.0
        n += 1
    return n, D, pooled


@njit(cache=True)
def marker_tip(s, o):
    r"""The tip from a marker pose's origin and the filter's attitude: (z, variances), m, m².

    The pose's own tip p_M − R_meas t (t the marker's origin in T) carries the marker's
    rotation error times the lever |t| — white, per frame, several times the origin's own
    error.  The filter's attitude R̂ = R(q̂) is far steadier, so

        z = p_M − R̂ t,   δz = R̂ [t]× δθ  (δθ the attitude error in T, q = q̂ ⊗ exp(δθ/2)),
        var(z_i) = σ_M,i² + (M P_θθ Mᵀ)_ii,   M = R̂ [t]×

    with σ_M the origin's std (per W axis) and P_θθ the filter's attitude covariance.
    """
    tx, ty, tz = o[O_TM], o[O_TM + 1], o[O_TM + 2]
    vx, vy, vz = rotate_s(s[Q], s[Q + 1], s[Q + 2], s[Q + 3], tx, ty, tz)
    # M = R̂ [t]×: column j of [t]× is t × e_j
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = matrix_s(s[Q], s[Q + 1], s[Q + 2], s[Q + 3])
    R = ((r00, r01, r02), (r10, r11, r12), (r20, r21, r22))
    Kx = ((0.0, -tz, ty), (tz, 0.0, -tx), (-ty, tx, 0.0))
    # M = R̂ [t]×, then (M P Mᵀ)_ii = Σ_jl M_ij P_jl M_il (scalar loops: no BLAS on 3x3)
    M = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            M[i, j] = R[i][0] * Kx[0][j] + R[i][1] * Kx[1][j] + R[i][2] * Kx[2][j]
    var = np.empty(3)
    for i in range(3):
        acc = 0.0
        for j in range(3):
            for l_ in range(3):
                acc += M[i, j] * s[PA + NE * j + l_] * M[i, l_]
        var[i] = o[O_SPM + i] ** 2 + acc
    return o[O_PM] - vx, o[O_PM + 1] - vy, o[O_PM + 2] - vz, var[0], var[1], var[2]


@njit(cache=True)
def _tip_from_vision(s, c, o, kind, qf, d):
    if kind == 1:
        z0, z1, z2 = o[O_TIP], o[O_TIP + 1], o[O_TIP + 2]
    else:
        z0, z1, z2 = o[O_PWT], o[O_PWT + 1], o[O_PWT + 2]
    if not math.isfinite(z0):
        return
    sp = o[O_TSIG]
    tq = o[O_TQ]
    if kind == 1 and c[C_HAS_CAM] != 0.0:
        # the rigid torch: a tip the tracker only placed (the arc's glare) replaced by the
        # body's end plus the distance learned from measured tips (_rigid_tip)
        t0, t1, t2, sr = _rigid_tip(s, c, o, z0, z1, z2, _depth(c, z0, z1, z2))
        d[D_RIGID] = 0.0
        if math.isfinite(t0):
            z0, z1, z2, sp, tq = t0, t1, t2, sr, 1.0
            d[D_RIGID] = 1.0
    # a silhouette tip the tracker could only place within tip_max_sigma_px or worse (the
    # electrode not seen, the arc's glare hiding it) says less about the tip height than
    # the procedure's CTWD band: it neither seeds nor corrects the tip
    if kind == 1 and c[C_TIP_SIG_PX] != 0.0 and math.isfinite(sp) and sp > c[C_TIP_MAX_SIG]:
        return
    if s[POS_INIT] != 1.0:
        tip_seed(s, c, z0, z1 if kind == 2 else 0.0, z2)
        for i in range(3):
            if kind == 2 or i != 1:
                d[D_TIP_Z + i] = o[O_PWT + i] if kind == 2 else o[O_TIP + i]
                d[D_TIP_R + i] = s[PP + 9 * i]
        return
    z = (z0, z1, z2)
    r = c[C_VIS_POS] / qf
    if kind == 1:
        # the tracker's own tip std (a tip placed under the arc's glare is a guess,
        # several px off along the axis, while its axis angle stays good): σ_m = σ_px ·
        # Z_C / f_x at the tip's depth Z_C, added in quadrature; the tip quality scales it
        # as the frame quality does.  Across the axis the tracker's own, smaller std
        # (tip_noise_xz: x and z each get their share of both).  Tip updates are then
        # gated per axis (NIS ≤ χ²₁).
        r2 = r * r
        r2x = r2
        r2z = r2
        gate = 0.0
        if c[C_TIP_SIG_PX] != 0.0:
            if math.isfinite(sp) and sp > 0.0:
                ax, ay, az = rotate_s(s[Q], s[Q + 1], s[Q + 2], s[Q + 3], 0.0, 0.0, 1.0)
                r2x, r2z = silhouette_tip_noise(c, o, r2, sp, tq, _depth(c, z0, z1, z2), ax, az)
            gate = c[C_CHI1]
        # silhouette: x and z measured on the side plane; y = 0 as a soft prior (aim unobservable)
        nx = tip_nis(s, 0, z[0], r2x)
        nz = tip_nis(s, 2, z[2], r2z)
        if gate > 0.0 and (nx > gate or nz > gate):
            d[D_POS_INNOV] = nx
            d[D_POS_INNOV + 2] = nz
            return
        s[T_TIP] = o[O_T]
        d[D_POS_INNOV] = tip_update_axis(s, 0, z[0], r2x)
        d[D_POS_INNOV + 2] = tip_update_axis(s, 2, z[2], r2z)
        d[D_TIP_Z], d[D_TIP_Z + 2] = z[0], z[2]
        d[D_TIP_R], d[D_TIP_R + 2] = r2x, r2z
        d[D_POS_INNOV + 1] = tip_update_axis(s, 1, 0.0, c[C_AIM_PRIOR] ** 2)
    else:
        s[T_TIP] = o[O_T]
        if math.isfinite(o[O_PM]) and math.isfinite(o[O_TM]):
            # the marker's origin with the filter's attitude (see marker_tip)
            z0, z1, z2, v0, v1, v2 = marker_tip(s, o)
            for i, (z_i, v_i) in enumerate(((z0, v0), (z1, v1), (z2, v2))):
                rr2 = v_i / (qf * qf) if (math.isfinite(v_i) and v_i > 0.0) else r * r
                d[D_POS_INNOV + i] = tip_update_axis(s, i, z_i, rr2)
                d[D_TIP_Z + i] = z_i
                d[D_TIP_R + i] = rr2
            return
        for i in range(3):
            sp = o[O_SPOS + i]
            rr = sp / qf if (math.isfinite(sp) and sp > 0.0) else r
            d[D_POS_INNOV + i] = tip_update_axis(s, i, z[i], rr * rr)
            d[D_TIP_Z + i] = z[i]
            d[D_TIP_R + i] = rr * rr


# ---- the batch loop ----------------------------------------------------------------------------


@njit(cache=True)
def run_batch(s, c, t, gyr, acc, obs, stride, out, diag):
    """All IMU samples and vision rows in time order, through imu_step / vision_step.

    A vision row is processed after the last IMU sample at or before its capture
    time.  ``out[k]`` receives the row of IMU sample k*stride; ``diag[j]`` frame j's
    diagnostics.  Returns the number of vision updates used.
    """
    n = t.shape[0]
    m = obs.shape[0]
    j = 0
    used = 0
    row = np.empty(N_ROW)
    for k in range(n):
        imu_step(s, c, t[k], gyr[k, 0], gyr[k, 1], gyr[k, 2], acc[k, 0], acc[k, 1], acc[k, 2], row)
        if k % stride == 0:
            out[k // stride, :] = row
        tn = t[k + 1] if k + 1 < n else math.inf
        while j < m and obs[j, O_T] < tn:
            used += vision_step(s, c, obs[j], diag[j])
            j += 1
    return used
