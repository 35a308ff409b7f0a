"""IMU attitude filter: gyro strapdown with gravity tilt correction and gyro bias estimation.

The design (ours; the idea of low-pass filtering the accelerometer in an almost
inertial frame comes from VQF, Laidig & Seel 2023):

1. **Strapdown** (METHODS.md I1).  The bias-corrected gyro is integrated into
   q_IS, the orientation of the sensor in an *almost inertial* frame I that only
   drifts by the residual bias error:

       q_IS ← q_IS ⊗ exp(Ts/2 · (ω − b̂))

2. **Gravity in I.**  Gravity is fixed in an inertial frame, and the motion part of
   the specific force integrates to a bounded velocity change, so a low-pass
   filter over a_I = q_IS ⊗ a ⊗ q_IS* keeps gravity and removes motion and taps
   (a tap is a velocity change of millimetres per second).  Second-order
   Butterworth, cutoff 1/(2π τ_acc); the first τ_acc seconds use the running mean
   (the best estimate of a constant) and hand over to the filter in steady state.

3. **Tilt.**  q_EI is the rotation from I to the earth frame E (Z up).  Each
   sample, the filtered gravity is rotated into E and the shortest rotation that
   makes it vertical is applied in full:

       v = q_EI ⊗ â_I ⊗ q_EI*,  q_acc = normalise([1 + v_z, v_y, −v_x, 0]),
       q_EI ← q_acc ⊗ q_EI

   It has no vertical component, so it never changes the heading.  The output is
   q_ES = q_EI ⊗ q_IS.

4. **Bias** — a Kalman filter over b (3 states, covariance P):
   * prediction: P ← P + Q·Ts, Q = σ_init² / T_forget (each diagonal element capped
     at σ_init²: no information is never worse than the initial guess);
   * in motion: the tilt correction's rate r = 2·vec(q_acc)_xy / Ts is how fast a
     bias error makes the frame I drift, r = −[R_ES (b − b̂)]_xy, seen through the
     gravity low-pass.  R_ES and R_ES b̂ go through the same low-pass LP, so
         z = LP(R_ES b̂)_xy − r ≈ LP(R_ES)_xy b,   H = LP(R_ES)[0:2, :]
     and the measurement's lag matches its model's (a plain error-state update
     with the instantaneous R_ES overshoots and diverges);
   * at rest: z = low-passed gyro (the bias itself), H = I.
   Measurement noise is given per second of data: the per-sample variance is
   σ² · (1 s) / Ts, so the gain does not depend on the sampling rate.  Bias
   components are clipped to ±bias_max.

5. **Rest detection.**  First-order low-pass (τ_rest) of gyro and accelerometer;
   rest when |ω − ω̄| < th_gyr, |a − ā| < th_acc and |ω̄| < th_rest_rate hold
   together for rest_min_t seconds.

6. **Accelerometer rejection.**  Every sample enters the gravity low-pass (short
   accelerations and taps average out there; leaving samples out would bias the
   integral).  While the *filtered* specific force is not gravity,
   |‖ā_I‖ − g| > acc_reject_th (a sustained acceleration, or a bad scale), the tilt
   is not corrected (flag ACC_REJECTED); after acc_reject_max_s of that the
   filter trusts it again (flag RECOVERING) instead of coasting on the gyro.

7. **Magnetometer** (optional, off by default).  The field is rotated into E; its
   horizontal direction, compared with the reference heading (north = +Y), gives a
   heading error δψ that a first-order correction (time constant τ_mag) removes by
   a rotation about the vertical.  Disturbance rejection: samples whose norm
   differs from the reference norm by more than mag_norm_th (relative) or whose
   dip differs by more than mag_dip_th are ignored; the reference norm and dip are
   low-passed (τ_mag_ref) over accepted samples; after mag_reject_max_s of
   rejection the current field becomes the new reference.

Everything is SI (s, rad, rad/s, m/s², µT for the field only as ratios);
``*_deg`` / ``*_dps`` settings are converted once into the coefficient vector.
The per-sample step is one function, ``_step``: numba-compiled for ``update`` and
``update_batch``, and run as plain Python (``_step.py_func``) by the reference
path the tests compare against.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import numpy as np
from numba import njit

from ..errors import ConfigError
from ..geometry.quaternion_nb import exp_s, matrix_s, mul_s, normalize_s, rotate_s
from ..geometry.sym3_nb import inv_sym3_s

# --- flags --------------------------------------------------------------------------
ACC_REJECTED = 1  # the accelerometer sample was not used for the tilt
AT_REST = 2  # rest detected (rest bias estimation active)
RECOVERING = 4  # start-up averaging, or the accelerometer accepted again after a long rejection
MAG_REJECTED = 8  # magnetometer sample ignored as disturbed
MAG_USED = 16  # magnetometer sample used for heading


@dataclass
class AttitudeSettings:
    """Parameters of the attitude filter (units in the names and below).

    tau_acc_s: time constant of the gravity low-pass in the almost inertial frame
        (cutoff 1/(2π τ)); longer rejects more motion, shorter follows bias drift.
    motion_bias: estimate the gyro bias from the tilt correction while moving.
    rest_bias: estimate the gyro bias from the gyro itself at rest.
    bias_sigma_init_dps: initial bias uncertainty (1σ), also the cap of the covariance.
    bias_forgetting_s: time in which the bias covariance grows from 0 to σ_init².
    bias_sigma_motion_dps: measurement noise (1σ of one second of data) of the in-motion update.
    bias_sigma_rest_dps: measurement noise (1σ of one second of data) of the at-rest update.
    bias_max_dps: bias estimates are clipped to ±this per axis.
    rest_tau_s: low-pass time constant of the rest detector.
    rest_th_gyr_dps: max gyro deviation from its low-passed mean at rest.
    rest_th_acc: max accelerometer deviation from its low-passed mean at rest (m/s²).
    rest_th_rate_dps: max low-passed gyro norm at rest (a slow steady turn is not rest).
    rest_min_t_s: the rest conditions must hold this long.
    acc_reject_th: no tilt correction while the low-passed |‖ā‖ − g| is above this (m/s²).
    acc_reject_max_s: after this long rejecting, accept again (recovery).
    gravity: local gravity (m/s²), only used by the rejection test.
    mag: use the magnetometer for heading (off by default).
    tau_mag_s: time constant of the heading correction.
    mag_norm_th: relative norm deviation that marks the field as disturbed.
    mag_dip_th_deg: dip deviation that marks the field as disturbed.
    tau_mag_ref_s: low-pass time constant of the reference norm and dip.
    mag_reject_max_s: after this long rejecting, the current field becomes the reference.
    gyro_forward: which step a gyro sample covers.  False (default): the step ending at
        t_k, so output k includes ω_k (BROAD and most IMUs, which average over the last
        interval).  True: the step starting at t_k, the indexing of METHODS.md I1's
        q_{k+1} = q_k ⊗ exp(Ts/2 ω_k) and of the simulator; ω_k is then integrated at
        sample k+1 and output k is the orientation at t_k exactly.
    """

    tau_acc_s: float = 3.0
    motion_bias: bool = True
    rest_bias: bool = True
    bias_sigma_init_dps: float = 0.5
    bias_forgetting_s: float = 100.0
    bias_sigma_motion_dps: float = 0.1
    bias_sigma_rest_dps: float = 0.03
    bias_max_dps: float = 5.0
    rest_tau_s: float = 0.5
    rest_th_gyr_dps: float = 2.0
    rest_th_acc: float = 0.5
    rest_th_rate_dps: float = 5.0
    rest_min_t_s: float = 1.0
    acc_reject_th: float = 1.0
    acc_reject_max_s: float = 2.0
    gravity: float = 9.81
    mag: bool = False
    tau_mag_s: float = 9.0
    mag_norm_th: float = 0.1
    mag_dip_th_deg: float = 10.0
    tau_mag_ref_s: float = 20.0
    mag_reject_max_s: float = 60.0
    gyro_forward: bool = False

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or f.type in ("bool", bool):
                continue
            if not (v > 0):  # also refuses NaN; inf is allowed (a switched-off threshold)
                raise ConfigError(
                    f"attitude settings: {f.name} must be a positive number, got {v!r}"
                )

    def coefficients(self) -> np.ndarray:
        """The constant coefficient vector the compiled step reads (SI units)."""
        d = np.deg2rad
        c = np.zeros(_NC)
        c[C_TAU_ACC] = self.tau_acc_s
        c[C_MOTION_BIAS] = float(self.motion_bias)
        c[C_REST_BIAS] = float(self.rest_bias)
        c[C_VAR_INIT] = d(self.bias_sigma_init_dps) ** 2
        c[C_Q_BIAS] = d(self.bias_sigma_init_dps) ** 2 / self.bias_forgetting_s
        c[C_VAR_MOTION] = d(self.bias_sigma_motion_dps) ** 2
        c[C_VAR_REST] = d(self.bias_sigma_rest_dps) ** 2
        c[C_BIAS_MAX] = d(self.bias_max_dps)
        c[C_REST_TAU] = self.rest_tau_s
        c[C_REST_GYR] = d(self.rest_th_gyr_dps)
        c[C_REST_ACC] = self.rest_th_acc
        c[C_REST_RATE] = d(self.rest_th_rate_dps)
        c[C_REST_MIN_T] = self.rest_min_t_s
        c[C_ACC_REJ] = self.acc_reject_th
        c[C_ACC_REJ_MAX] = self.acc_reject_max_s
        c[C_G] = self.gravity
        c[C_MAG] = float(self.mag)
        c[C_TAU_MAG] = self.tau_mag_s
        c[C_MAG_NORM_TH] = self.mag_norm_th
        c[C_MAG_DIP_TH] = d(self.mag_dip_th_deg)
        c[C_TAU_MAG_REF] = self.tau_mag_ref_s
        c[C_MAG_REJ_MAX] = self.mag_reject_max_s
        c[C_GYRO_FWD] = float(self.gyro_forward)
        return c


# coefficient indices
(
    C_TAU_ACC,
    C_MOTION_BIAS,
    C_REST_BIAS,
    C_VAR_INIT,
    C_Q_BIAS,
    C_VAR_MOTION,
    C_VAR_REST,
    C_BIAS_MAX,
    C_REST_TAU,
    C_REST_GYR,
    C_REST_ACC,
    C_REST_RATE,
    C_REST_MIN_T,
    C_ACC_REJ,
    C_ACC_REJ_MAX,
    C_G,
    C_MAG,
    C_TAU_MAG,
    C_MAG_NORM_TH,
    C_MAG_DIP_TH,
    C_TAU_MAG_REF,
    C_MAG_REJ_MAX,
    C_GYRO_FWD,
) = range(23)
_NC = 23

# state indices (one flat float64 vector, so saving/restoring is a copy)
S_QG = 0  # q_IS, 4
S_QC = 4  # q_EI, 4
S_B = 8  # bias, 3
S_P = 11  # bias covariance: xx, xy, xz, yy, yz, zz
S_Z1 = 17  # Butterworth state z1 (3)
S_Z2 = 20  # Butterworth state z2 (3)
S_AF = 23  # filtered gravity in I (3)
S_T = 26  # elapsed time (s)
S_SUM = 27  # start-up running sum of a_I (3)
S_NSUM = 30  # start-up sample count
S_GLP = 31  # low-passed gyro (3)
S_ALP = 34  # low-passed acc (3)
S_REST_T = 37  # time the rest conditions have held
S_DT = 38  # step the derived coefficients were computed for
S_BW = 39  # b0, b1, b2, a1, a2
S_ALPHA_REST = 44
S_FLAGS = 45
S_REJ_T = 46  # time the accelerometer has been rejected
S_MAG_NORM = 47  # reference field norm
S_MAG_DIP = 48  # reference dip (rad)
S_MAG_REJ_T = 49
S_MAG_INIT = 50  # 0: no reference yet
S_K_MAG = 51
S_ALPHA_MAG_REF = 52
S_INNOV = 53  # tilt-correction rate r_E x, y (rad/s); slot 55 unused
S_HEAD = 56  # last heading error (rad)
S_N = 57
S_RLP = 58  # Butterworth states (z1, z2) of R_ES rows 0-1 (6 channels)
S_BLP = 70  # Butterworth states (z1, z2) of [R_ES b̂]_xy (2 channels)
S_GPREV = 74  # previous gyro sample (3) and its step, for gyro_forward
_NS = 78


def initial_state() -> np.ndarray:
    s = np.zeros(_NS)
    s[S_QG] = 1.0
    s[S_QC] = 1.0
    return s


@njit(cache=True)
def _bias_update_2(s, h00, h01, h02, h10, h11, h12, z0, z1, var):
    """Kalman update of b̂ with a 2-D measurement z = H b + v, H = [[h00 h01 h02], [h10 h11 h12]], R = var·I.

    S = H P Hᵀ + R;  K = P Hᵀ S⁻¹;  b̂ += K (z − H b̂);  P ← P − K H P.
    """
    pxx, pxy, pxz, pyy, pyz, pzz = (
        s[S_P],
        s[S_P + 1],
        s[S_P + 2],
        s[S_P + 3],
        s[S_P + 4],
        s[S_P + 5],
    )
    # PHᵀ (3x2)
    a0 = pxx * h00 + pxy * h01 + pxz * h02
    a1 = pxy * h00 + pyy * h01 + pyz * h02
    a2 = pxz * h00 + pyz * h01 + pzz * h02
    c0 = pxx * h10 + pxy * h11 + pxz * h12
    c1 = pxy * h10 + pyy * h11 + pyz * h12
    c2 = pxz * h10 + pyz * h11 + pzz * h12
    s00 = h00 * a0 + h01 * a1 + h02 * a2 + var
    s01 = h00 * c0 + h01 * c1 + h02 * c2
    s11 = h10 * c0 + h11 * c1 + h12 * c2 + var
    det = s00 * s11 - s01 * s01
    i00, i01, i11 = s11 / det, -s01 / det, s00 / det
    # K = PHᵀ S⁻¹ (3x2)
    k00, k01 = a0 * i00 + c0 * i01, a0 * i01 + c0 * i11
    k10, k11 = a1 * i00 + c1 * i01, a1 * i01 + c1 * i11
    k20, k21 = a2 * i00 + c2 * i01, a2 * i01 + c2 * i11
    e0 = z0 - (h00 * s[S_B] + h01 * s[S_B + 1] + h02 * s[S_B + 2])
    e1 = z1 - (h10 * s[S_B] + h11 * s[S_B + 1] + h12 * s[S_B + 2])
    s[S_B] += k00 * e0 + k01 * e1
    s[S_B + 1] += k10 * e0 + k11 * e1
    s[S_B + 2] += k20 * e0 + k21 * e1
    # P ← P − K (PHᵀ)ᵀ   (K H P = K (PHᵀ)ᵀ since P is symmetric)
    s[S_P] = pxx - (k00 * a0 + k01 * c0)
    s[S_P + 1] = pxy - (k00 * a1 + k01 * c1)
    s[S_P + 2] = pxz - (k00 * a2 + k01 * c2)
    s[S_P + 3] = pyy - (k10 * a1 + k11 * c1)
    s[S_P + 4] = pyz - (k10 * a2 + k11 * c2)
    s[S_P + 5] = pzz - (k20 * a2 + k21 * c2)


@njit(cache=True)
def _bias_update_rest(s, z0, z1, z2, var):
    """Kalman update with z = b + v (H = I, R = var·I): K = P (P + R)⁻¹, b̂ += K (z − b̂), P ← P − K P."""
    pxx, pxy, pxz, pyy, pyz, pzz = (
        s[S_P],
        s[S_P + 1],
        s[S_P + 2],
        s[S_P + 3],
        s[S_P + 4],
        s[S_P + 5],
    )
    # S = P + R (symmetric 3x3) and its inverse by cofactors
    axx, axy, axz, ayy, ayz, azz = pxx + var, pxy, pxz, pyy + var, pyz, pzz + var
    ixx, ixy, ixz, iyy, iyz, izz = inv_sym3_s(axx, axy, axz, ayy, ayz, azz)
    # K = P S⁻¹
    kxx = pxx * ixx + pxy * ixy + pxz * ixz
    kxy = pxx * ixy + pxy * iyy + pxz * iyz
    kxz = pxx * ixz + pxy * iyz + pxz * izz
    kyx = pxy * ixx + pyy * ixy + pyz * ixz
    kyy = pxy * ixy + pyy * iyy + pyz * iyz
    kyz = pxy * ixz + pyy * iyz + pyz * izz
    kzx = pxz * ixx + pyz * ixy + pzz * ixz
    kzy = pxz * ixy + pyz * iyy + pzz * iyz
    kzz = pxz * ixz + pyz * iyz + pzz * izz
    e0, e1, e2 = z0 - s[S_B], z1 - s[S_B + 1], z2 - s[S_B + 2]
    s[S_B] += kxx * e0 + kxy * e1 + kxz * e2
    s[S_B + 1] += kyx * e0 + kyy * e1 + kyz * e2
    s[S_B + 2] += kzx * e0 + kzy * e1 + kzz * e2
    s[S_P] = pxx - (kxx * pxx + kxy * pxy + kxz * pxz)
    s[S_P + 1] = pxy - (kxx * pxy + kxy * pyy + kxz * pyz)
    s[S_P + 2] = pxz - (kxx * pxz + kxy * pyz + kxz * pzz)
    s[S_P + 3] = pyy - (kyx * pxy + kyy * pyy + kyz * pyz)
    s[S_P + 4] = pyz - (kyx * pxz + kyy * pyz + kyz * pzz)
    s[S_P + 5] = pzz - (kzx * pxz + kzy * pyz + kzz * pzz)


@njit(cache=True)
def _bw(s, i, u, b0, b1, b2, a1, a2):
    """One Butterworth step on the channel whose (z1, z2) live at s[i], s[i+1].

    Transposed direct form II: y = b0 u + z1; z1 ← b1 u − a1 y + z2; z2 ← b2 u − a2 y.
    Before the first use (n = 0) and during start-up the state is set to the steady
    state of u, so the channel starts without a transient.
    """
    y = b0 * u + s[i]
    s[i] = b1 * u - a1 * y + s[i + 1]
    s[i + 1] = b2 * u - a2 * y
    return y


@njit(cache=True)
def _bw_steady(s, i, u, b0, b1, b2, a1, a2):
    """Set a channel to the steady state of a constant input u: z2 = (b2 − a2) u, z1 = (b1 − a1) u + z2."""
    s[i + 1] = (b2 - a2) * u
    s[i] = (b1 - a1) * u + s[i + 1]
    return u


@njit(cache=True)
def _lp(s, i, u, b0, b1, b2, a1, a2, startup):
    if startup:
        return _bw_steady(s, i, u, b0, b1, b2, a1, a2)
    return _bw(s, i, u, b0, b1, b2, a1, a2)


@njit(cache=True)
def _coeffs_for_dt(s, c, dt):
    """Derived coefficients for a step dt, recomputed only when dt changes."""
    # Butterworth, 2nd order, bilinear transform with prewarping:
    # K = tan(π fc Ts), fc = 1/(2π τ);  b = K²/D·[1, 2, 1];  a1 = 2(K² − 1)/D;  a2 = (1 − √2K + K²)/D
    k = math.tan(0.5 * dt / c[C_TAU_ACC])
    dn = 1.0 + math.sqrt(2.0) * k + k * k
    b0 = k * k / dn
    s[S_BW] = b0
    s[S_BW + 1] = 2.0 * b0
    s[S_BW + 2] = b0
    s[S_BW + 3] = 2.0 * (k * k - 1.0) / dn
    s[S_BW + 4] = (1.0 - math.sqrt(2.0) * k + k * k) / dn
    # first-order low-passes: α = 1 − exp(−Ts/τ)
    s[S_ALPHA_REST] = 1.0 - math.exp(-dt / c[C_REST_TAU])
    s[S_K_MAG] = 1.0 - math.exp(-dt / c[C_TAU_MAG])
    s[S_ALPHA_MAG_REF] = 1.0 - math.exp(-dt / c[C_TAU_MAG_REF])
    s[S_DT] = dt


@njit(cache=True)
def _step(s, c, gx, gy, gz, ax, ay, az, mx, my, mz, dt):
    """One sample of the filter (module docstring, steps 1-7); updates s in place, returns flags.

    mx is NaN when there is no magnetometer sample.
    """
    if dt != s[S_DT]:
        _coeffs_for_dt(s, c, dt)
    flags = 0
    first = s[S_N] == 0.0
    # a missing (NaN) sample: no gyro -> no rotation over the step; no accelerometer ->
    # the gravity filter holds its value (substituted below) and nothing is corrected
    if math.isnan(gx + gy + gz):
        gx, gy, gz = s[S_B], s[S_B + 1], s[S_B + 2]
    acc_missing = math.isnan(ax + ay + az)
    if acc_missing:
        if first:
            return ACC_REJECTED  # nothing to start from yet: the state stays untouched
        ax, ay, az = s[S_ALP], s[S_ALP + 1], s[S_ALP + 2]

    # 5. rest detection: first-order low-passes ȳ += α (y − ȳ) of gyro and acc
    if first:
        s[S_GLP], s[S_GLP + 1], s[S_GLP + 2] = gx, gy, gz
        s[S_ALP], s[S_ALP + 1], s[S_ALP + 2] = ax, ay, az
    else:
        al = s[S_ALPHA_REST]
        s[S_GLP] += al * (gx - s[S_GLP])
        s[S_GLP + 1] += al * (gy - s[S_GLP + 1])
        s[S_GLP + 2] += al * (gz - s[S_GLP + 2])
        s[S_ALP] += al * (ax - s[S_ALP])
        s[S_ALP + 1] += al * (ay - s[S_ALP + 1])
        s[S_ALP + 2] += al * (az - s[S_ALP + 2])
    dgx, dgy, dgz = gx - s[S_GLP], gy - s[S_GLP + 1], gz - s[S_GLP + 2]
    dax, day, daz = ax - s[S_ALP], ay - s[S_ALP + 1], az - s[S_ALP + 2]
    glp2 = s[S_GLP] ** 2 + s[S_GLP + 1] ** 2 + s[S_GLP + 2] ** 2
    if (
        dgx * dgx + dgy * dgy + dgz * dgz < c[C_REST_GYR] ** 2
        and dax * dax + day * day + daz * daz < c[C_REST_ACC] ** 2
        and glp2 < c[C_REST_RATE] ** 2
    ):
        s[S_REST_T] += dt
    else:
        s[S_REST_T] = 0.0
    rest = s[S_REST_T] >= c[C_REST_MIN_T]
    if rest:
        flags |= AT_REST

    # 4a. bias prediction: P ← P + Q Ts on the diagonal, each capped at σ_init²
    qd = c[C_Q_BIAS] * dt
    vmax = c[C_VAR_INIT]
    s[S_P] = min(s[S_P] + qd, vmax)
    s[S_P + 3] = min(s[S_P + 3] + qd, vmax)
    s[S_P + 5] = min(s[S_P + 5] + qd, vmax)

    # 4b. rest update: z = ω̄ (the bias itself)
    if rest and c[C_REST_BIAS] != 0.0:
        _bias_update_rest(s, s[S_GLP], s[S_GLP + 1], s[S_GLP + 2], c[C_VAR_REST] / dt)

    # 1. strapdown: q_IS ← q_IS ⊗ exp(Ts/2 (ω − b̂)), ω the sample covering the step to t_k
    if c[C_GYRO_FWD] != 0.0:
        if first:
            ux, uy, uz, udt = 0.0, 0.0, 0.0, dt
        else:
            ux, uy, uz, udt = s[S_GPREV], s[S_GPREV + 1], s[S_GPREV + 2], s[S_GPREV + 3]
        s[S_GPREV], s[S_GPREV + 1], s[S_GPREV + 2], s[S_GPREV + 3] = gx, gy, gz, dt
        if first:  # nothing to integrate before the first sample
            ux, uy, uz = s[S_B], s[S_B + 1], s[S_B + 2]
    else:
        ux, uy, uz, udt = gx, gy, gz, dt
    e = exp_s(
        0.5 * udt * (ux - s[S_B]), 0.5 * udt * (uy - s[S_B + 1]), 0.5 * udt * (uz - s[S_B + 2])
    )
    w, x, y, z = mul_s(s[S_QG], s[S_QG + 1], s[S_QG + 2], s[S_QG + 3], e[0], e[1], e[2], e[3])
    w, x, y, z = normalize_s(w, x, y, z)
    s[S_QG], s[S_QG + 1], s[S_QG + 2], s[S_QG + 3] = w, x, y, z

    # 2. gravity in I: a_I = q_IS ⊗ a ⊗ q_IS*, low-passed
    if acc_missing:
        aix, aiy, aiz = s[S_AF], s[S_AF + 1], s[S_AF + 2]
    else:
        aix, aiy, aiz = rotate_s(w, x, y, z, ax, ay, az)
    s[S_T] += dt
    b0, b1, b2, a1, a2 = s[S_BW], s[S_BW + 1], s[S_BW + 2], s[S_BW + 3], s[S_BW + 4]
    startup = s[S_T] <= c[C_TAU_ACC]
    if startup:
        # start-up: running mean, the filter then starts in steady state on it
        flags |= RECOVERING
        s[S_NSUM] += 1.0
        s[S_SUM] += aix
        s[S_SUM + 1] += aiy
        s[S_SUM + 2] += aiz
        fx, fy, fz = s[S_SUM] / s[S_NSUM], s[S_SUM + 1] / s[S_NSUM], s[S_SUM + 2] / s[S_NSUM]
        # steady state of the transposed direct form II for a constant input u:
        # z2 = (b2 − a2) u, z1 = (b1 − a1) u + z2
        g2 = b2 - a2
        g1 = b1 - a1 + g2
        s[S_Z1], s[S_Z1 + 1], s[S_Z1 + 2] = g1 * fx, g1 * fy, g1 * fz
        s[S_Z2], s[S_Z2 + 1], s[S_Z2 + 2] = g2 * fx, g2 * fy, g2 * fz
    else:
        # transposed direct form II: y = b0 u + z1; z1 ← b1 u − a1 y + z2; z2 ← b2 u − a2 y
        fx = b0 * aix + s[S_Z1]
        fy = b0 * aiy + s[S_Z1 + 1]
        fz = b0 * aiz + s[S_Z1 + 2]
        s[S_Z1] = b1 * aix - a1 * fx + s[S_Z2]
        s[S_Z1 + 1] = b1 * aiy - a1 * fy + s[S_Z2 + 1]
        s[S_Z1 + 2] = b1 * aiz - a1 * fz + s[S_Z2 + 2]
        s[S_Z2] = b2 * aix - a2 * fx
        s[S_Z2 + 1] = b2 * aiy - a2 * fy
        s[S_Z2 + 2] = b2 * aiz - a2 * fz
    s[S_AF], s[S_AF + 1], s[S_AF + 2] = fx, fy, fz

    # 6. rejection: every sample enters the low-pass (a tap's velocity change is tiny, and
    # leaving samples out would bias the integral); but while the *filtered* specific force
    # is not gravity, |‖ā_I‖ − g| > th (sustained acceleration), the tilt is not corrected.
    use_acc = not acc_missing
    if acc_missing:
        flags |= ACC_REJECTED
    prev_rejected = (int(s[S_FLAGS]) & ACC_REJECTED) != 0
    if abs(math.sqrt(fx * fx + fy * fy + fz * fz) - c[C_G]) > c[C_ACC_REJ] and not startup:
        s[S_REJ_T] += dt
        if s[S_REJ_T] <= c[C_ACC_REJ_MAX]:
            use_acc = False
            flags |= ACC_REJECTED
        else:
            flags |= RECOVERING  # too long without a tilt reference: trust it again
    else:
        s[S_REJ_T] = 0.0

    # 3. tilt: v = q_EI ⊗ â_I ⊗ q_EI*; q_acc = normalise([1 + v̂z, v̂y, −v̂x, 0]); q_EI ← q_acc ⊗ q_EI
    cw, cx, cy, cz = s[S_QC], s[S_QC + 1], s[S_QC + 2], s[S_QC + 3]
    vx, vy, vz = rotate_s(cw, cx, cy, cz, fx, fy, fz)
    vn = math.sqrt(vx * vx + vy * vy + vz * vz)
    r0, r1 = 0.0, 0.0
    s[S_INNOV], s[S_INNOV + 1] = 0.0, 0.0
    if vn > 0.0 and use_acc:
        vx, vy, vz = vx / vn, vy / vn, vz / vn
        if 1.0 + vz > 1e-9:
            rw, rx, ry, _ = normalize_s(1.0 + vz, vy, -vx, 0.0)
        else:  # upside down: 180° about X
            rw, rx, ry = 0.0, 1.0, 0.0
        cw, cx, cy, cz = mul_s(rw, rx, ry, 0.0, cw, cx, cy, cz)
        cw, cx, cy, cz = normalize_s(cw, cx, cy, cz)
        s[S_QC], s[S_QC + 1], s[S_QC + 2], s[S_QC + 3] = cw, cx, cy, cz
        # correction rate (rad/s) in E and the correction angle
        r0 = 2.0 * rx / (rw * dt) if rw > 0.0 else 0.0
        r1 = 2.0 * ry / (rw * dt) if rw > 0.0 else 0.0
        s[S_INNOV], s[S_INNOV + 1] = r0, r1

    # 4c. motion update.  A bias error drifts I at r = −[R_ES (b − b̂)]_xy, seen through
    # the gravity low-pass.  Passing R_ES and R_ES b̂ through the same low-pass makes
    #     z = LP(R_ES b̂)_xy − r ≈ LP(R_ES)_xy b  ⇒  z = H b + v,  H = LP(R_ES)[0:2, :],
    # so the lag of the measurement matches the lag of its model.
    qw, qx, qy, qz = mul_s(cw, cx, cy, cz, w, x, y, z)  # q_ES
    r00, r01, r02, r10, r11, r12, _, _, _ = matrix_s(qw, qx, qy, qz)
    rb0 = r00 * s[S_B] + r01 * s[S_B + 1] + r02 * s[S_B + 2]
    rb1 = r10 * s[S_B] + r11 * s[S_B + 1] + r12 * s[S_B + 2]
    h00 = _lp(s, S_RLP, r00, b0, b1, b2, a1, a2, startup)
    h01 = _lp(s, S_RLP + 2, r01, b0, b1, b2, a1, a2, startup)
    h02 = _lp(s, S_RLP + 4, r02, b0, b1, b2, a1, a2, startup)
    h10 = _lp(s, S_RLP + 6, r10, b0, b1, b2, a1, a2, startup)
    h11 = _lp(s, S_RLP + 8, r11, b0, b1, b2, a1, a2, startup)
    h12 = _lp(s, S_RLP + 10, r12, b0, b1, b2, a1, a2, startup)
    z0 = _lp(s, S_BLP, rb0, b0, b1, b2, a1, a2, startup) - r0
    z1 = _lp(s, S_BLP + 2, rb1, b0, b1, b2, a1, a2, startup) - r1
    if (
        c[C_MOTION_BIAS] != 0.0
        and not rest
        and not (flags & RECOVERING)
        and use_acc
        and not prev_rejected
    ):
        # per-sample variance of a measurement whose 1 s average has σ_motion
        _bias_update_2(s, h00, h01, h02, h10, h11, h12, z0, z1, c[C_VAR_MOTION] / dt)
    bm = c[C_BIAS_MAX]
    s[S_B] = min(max(s[S_B], -bm), bm)
    s[S_B + 1] = min(max(s[S_B + 1], -bm), bm)
    s[S_B + 2] = min(max(s[S_B + 2], -bm), bm)

    # 7. magnetometer (optional)
    if c[C_MAG] != 0.0 and not math.isnan(mx):
        qw, qx, qy, qz = mul_s(cw, cx, cy, cz, w, x, y, z)  # q_ES
        ex, ey, ez = rotate_s(qw, qx, qy, qz, mx, my, mz)
        mn = math.sqrt(ex * ex + ey * ey + ez * ez)
        hn = math.sqrt(ex * ex + ey * ey)
        if mn > 0.0 and hn > 0.0:
            dip = math.atan2(-ez, hn)
            if s[S_MAG_INIT] == 0.0:
                s[S_MAG_NORM], s[S_MAG_DIP], s[S_MAG_INIT] = mn, dip, 1.0
                accept, kk = True, 1.0  # first sample sets the heading fully
            else:
                ok = (
                    abs(mn - s[S_MAG_NORM]) < c[C_MAG_NORM_TH] * s[S_MAG_NORM]
                    and abs(dip - s[S_MAG_DIP]) < c[C_MAG_DIP_TH]
                )
                if ok:
                    s[S_MAG_REJ_T] = 0.0
                else:
                    s[S_MAG_REJ_T] += dt
                    if s[S_MAG_REJ_T] > c[C_MAG_REJ_MAX]:
                        # a new, lasting field: take it as the reference
                        s[S_MAG_NORM], s[S_MAG_DIP], s[S_MAG_REJ_T] = mn, dip, 0.0
                        ok = True
                accept, kk = ok, s[S_K_MAG]
                if ok:
                    am = s[S_ALPHA_MAG_REF]
                    s[S_MAG_NORM] += am * (mn - s[S_MAG_NORM])
                    s[S_MAG_DIP] += am * (dip - s[S_MAG_DIP])
            if accept:
                flags |= MAG_USED
                # heading error: horizontal field direction vs north (+Y): δψ = atan2(e_x, e_y)
                dpsi = math.atan2(ex, ey)
                s[S_HEAD] = dpsi
                # q_EI ← exp([0, 0, kδψ/2]) ⊗ q_EI   (rotate about the vertical)
                hw, hz = math.cos(0.5 * kk * dpsi), math.sin(0.5 * kk * dpsi)
                cw, cx, cy, cz = mul_s(hw, 0.0, 0.0, hz, cw, cx, cy, cz)
                cw, cx, cy, cz = normalize_s(cw, cx, cy, cz)
                s[S_QC], s[S_QC + 1], s[S_QC + 2], s[S_QC + 3] = cw, cx, cy, cz
            else:
                flags |= MAG_REJECTED
    s[S_N] += 1.0
    s[S_FLAGS] = flags
    return flags


@njit(cache=True)
def _orientation(s):
    """q_ES = q_EI ⊗ q_IS."""
    return mul_s(
        s[S_QC],
        s[S_QC + 1],
        s[S_QC + 2],
        s[S_QC + 3],
        s[S_QG],
        s[S_QG + 1],
        s[S_QG + 2],
        s[S_QG + 3],
    )


def _batch_loop(step, s, c, gyr, acc, mag, dt, q, bias, flags, innov):
    """The batch loop, written once; compiled by numba as ``_batch_nb``, run as Python by the reference."""
    n = gyr.shape[0]
    for k in range(n):
        f = step(
            s,
            c,
            gyr[k, 0],
            gyr[k, 1],
            gyr[k, 2],
            acc[k, 0],
            acc[k, 1],
            acc[k, 2],
            mag[k, 0],
            mag[k, 1],
            mag[k, 2],
            dt[k],
        )
        qw, qx, qy, qz = _orientation(s)  # q_ES = q_EI ⊗ q_IS
        q[k, 0], q[k, 1], q[k, 2], q[k, 3] = qw, qx, qy, qz
        bias[k, 0], bias[k, 1], bias[k, 2] = s[S_B], s[S_B + 1], s[S_B + 2]
        flags[k] = f
        innov[k, 0], innov[k, 1] = s[S_INNOV], s[S_INNOV + 1]


# the same loop compiled: numba takes the compiled step as a first-class function argument
_batch_nb = njit(cache=True)(_batch_loop)


@dataclass
class AttitudeState:
    """Everything the filter remembers; ``AttitudeFilter.set_state`` continues exactly from it."""

    vector: np.ndarray

    def copy(self) -> AttitudeState:
        return AttitudeState(self.vector.copy())

    @property
    def q_ES(self) -> np.ndarray:
        return np.array(_orientation(self.vector))

    @property
    def bias(self) -> np.ndarray:
        return self.vector[S_B : S_B + 3].copy()

    @property
    def bias_sigma(self) -> float:
        """Largest 1σ of the bias covariance (rad/s)."""
        v = self.vector
        P = np.array(
            [
                [v[S_P], v[S_P + 1], v[S_P + 2]],
                [v[S_P + 1], v[S_P + 3], v[S_P + 4]],
                [v[S_P + 2], v[S_P + 4], v[S_P + 5]],
            ]
        )
        return float(np.sqrt(max(np.linalg.eigvalsh(P).max(), 0.0)))


@dataclass
class BatchResult:
    """Per-sample outputs of ``update_batch``: q_ES (N,4), bias (N,3) rad/s, flags (N,) and
    innovations (N,3): tilt-correction rate in E (x, y; rad/s) and the correction angle (rad)."""

    q: np.ndarray
    bias: np.ndarray
    flags: np.ndarray
    innovation: np.ndarray

    @property
    def rest(self) -> np.ndarray:
        return (self.flags & AT_REST) != 0

    @property
    def acc_rejected(self) -> np.ndarray:
        return (self.flags & ACC_REJECTED) != 0


class AttitudeFilter:
    """Per-sample and batch attitude estimation (module docstring).

    >>> f = AttitudeFilter(AttitudeSettings())
    >>> q = f.update(gyr, acc, dt)         # one sample -> q_ES [w, x, y, z]
    >>> res = f.update_batch(gyr, acc, dt) # (N, 3) arrays -> BatchResult
    """

    def __init__(self, settings: AttitudeSettings | None = None):
        self.settings = settings or AttitudeSettings()
        self._c = self.settings.coefficients()
        self._s = initial_state()
        self.flags = 0

    # -- state ------------------------------------------------------------------------
    def get_state(self) -> AttitudeState:
        return AttitudeState(self._s.copy())

    def set_state(self, state: AttitudeState) -> None:
        v = np.asarray(state.vector, dtype=float)
        if v.shape != (_NS,):
            raise ConfigError(
                f"attitude state: expected a vector of {_NS} numbers, got shape {v.shape}"
            )
        self._s = v.copy()

    def reset(self) -> None:
        self._s = initial_state()

    @property
    def q(self) -> np.ndarray:
        """Current q_ES [w, x, y, z]."""
        return np.array(_orientation(self._s))

    @property
    def bias(self) -> np.ndarray:
        return self._s[S_B : S_B + 3].copy()

    def set_bias(self, bias, sigma_dps: float | None = None) -> None:
        """Start from a known bias (rad/s), optionally with its 1σ (°/s)."""
        self._s[S_B : S_B + 3] = np.asarray(bias, dtype=float)
        if sigma_dps is not None:
            v = np.deg2rad(sigma_dps) ** 2
            self._s[S_P : S_P + 6] = [v, 0, 0, v, 0, v]

    # -- per sample -------------------------------------------------------------------
    def update(self, gyr, acc, dt, mag=None) -> np.ndarray:
        """One sample: gyro (rad/s), accelerometer (m/s²), step (s), optional field -> q_ES."""
        m = (np.nan, np.nan, np.nan) if mag is None else mag
        self.flags = int(
            _step(
                self._s,
                self._c,
                float(gyr[0]),
                float(gyr[1]),
                float(gyr[2]),
                float(acc[0]),
                float(acc[1]),
                float(acc[2]),
                float(m[0]),
                float(m[1]),
                float(m[2]),
                float(dt),
            )
        )
        return self.q

    # -- batch ------------------------------------------------------------------------
    def update_batch(self, gyr, acc, dt, mag=None, reference: bool = False) -> BatchResult:
        """Run N samples (compiled loop; ``reference=True`` runs the same step as plain Python)."""
        gyr, acc, mag, dts = _prepare(gyr, acc, dt, mag)
        n = len(gyr)
        q = np.empty((n, 4))
        bias = np.empty((n, 3))
        flags = np.empty(n, dtype=np.int64)
        innov = np.empty((n, 3))
        if reference:
            _batch_loop(_step.py_func, self._s, self._c, gyr, acc, mag, dts, q, bias, flags, innov)
        else:
            _batch_nb(_step, self._s, self._c, gyr, acc, mag, dts, q, bias, flags, innov)
        # the correction angle of each sample, |r| Ts (small-angle), outside the hot loop
        innov[:, 2] = np.hypot(innov[:, 0], innov[:, 1]) * dts
        if n:
            self.flags = int(flags[-1])
        return BatchResult(q, bias, flags, innov)


def _prepare(gyr, acc, dt, mag):
    gyr = np.ascontiguousarray(gyr, dtype=float)
    acc = np.ascontiguousarray(acc, dtype=float)
    if gyr.ndim != 2 or gyr.shape[1] != 3 or acc.shape != gyr.shape:
        raise ValueError(f"gyr and acc must both be (N, 3); got {gyr.shape} and {acc.shape}")
    n = len(gyr)
    if mag is None:
        mag = np.full((n, 3), np.nan)
    else:
        mag = np.ascontiguousarray(mag, dtype=float)
        if mag.shape != gyr.shape:
            raise ValueError(f"mag must be (N, 3) like gyr; got {mag.shape}")
    dts = np.ascontiguousarray(np.broadcast_to(np.asarray(dt, dtype=float), (n,)))
    if n and not np.all(dts > 0):
        raise ValueError("dt must be positive")
    return gyr, acc, mag, dts


def estimate_orientation(gyr, acc, rate_hz, mag=None, settings: AttitudeSettings | None = None):
    """IMU-only orientation, batch: (N, 4) q_WS [w, x, y, z], world Z up, heading arbitrary.

    gyr (N, 3) rad/s, acc (N, 3) m/s², rate_hz the sampling rate; mag (N, 3) µT is
    used only if given *and* ``settings.mag`` is on (or settings is None, in which
    case a given mag switches it on).  NaN rows in mag are skipped.
    """
    if settings is None:
        settings = AttitudeSettings(mag=mag is not None)
    if not rate_hz or rate_hz <= 0:
        raise ValueError(f"rate_hz must be positive, got {rate_hz!r}")
    f = AttitudeFilter(settings)
    return f.update_batch(gyr, acc, 1.0 / float(rate_hz), mag=mag).q


def settings_from_dict(d: dict) -> AttitudeSettings:
    """AttitudeSettings from a mapping, naming any unknown key."""
    known = {f.name for f in fields(AttitudeSettings)}
    for k in d:
        if k not in known:
            raise ConfigError(
                f"attitude settings: unknown key {k!r} (known: {', '.join(sorted(known))})"
            )
    return AttitudeSettings(**d)


def settings_to_dict(s: AttitudeSettings) -> dict:
    return asdict(s)
