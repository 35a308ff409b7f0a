"""IMU sensor model and calibration (METHODS.md I3-I5).

Sensor model (I3), per axis of the sensor frame S:

    ω_meas = S_w ω + b_w + v_w,        a_meas = S_a a + b_a + v_a

The calibration inverts it:  ω = G (ω_meas − b_w),  a = C (a_meas − b_a)  with
G = S_w⁻¹ (gyro scale, identity unless a known rotation was recorded) and
C = S_a⁻¹ (accelerometer scale and misalignment).  From static data alone C is
known only up to a rotation (|R C x| = |C x|), so C is solved as an upper
triangular matrix (scale factors on the diagonal, non-orthogonality above it) and
then given as the symmetric positive-definite factor P of its polar decomposition
C = U P (the same |C x|): the calibrated axes are where the sensor's three axes are
on average, not on its x axis and in its xy plane as the triangle has them.  On five
simulated units the calibrated frame was 0.09–0.20° from the true one this way,
0.14–0.24° as the triangle.

* rest detection — moving-window deviation of gyro and accelerometer
  (:func:`detect_rest`, :func:`rest_segments`);
* static gyro bias — the mean gyro at rest (:func:`static_gyro_bias`);
* multi-position accelerometer calibration — one mean specific force per rest
  segment; nonlinear least squares on |C (a_i − b)| = g
  (:func:`calibrate_accelerometer`; ≥ 12 orientations for the full model, 6-11 fit
  bias and diagonal scale only: 9 orientations for its 9 unknowns fit any of several
  roots exactly, with no residual to tell a wrong one);
* gyro scale from known rotations (:func:`gyro_scale_from_rotations`).

:class:`ImuCalibration` holds the result, applies it (``apply(gyr, acc)``) and
saves/loads it as YAML.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import CalibrationError, ConfigError

G_STANDARD = 9.80665
#: the largest |C / s − I| entry a calibration may find (s the mean scale): 10 % (a consumer
#: MEMS accelerometer's scale error is below ~3 %, its cross-axis sensitivity below ~2 %)
MAX_DEVIATION = 0.10
#: orientations the full model (bias, scale and misalignment: 9 unknowns) needs by default
FULL_MIN_POSITIONS = 12
#: where a pass recorded live keeps the calibration its samples were corrected with (in its folder)
PASS_CALIBRATION_FILE = "imu_calibration.yaml"


@dataclass
class RestSettings:
    """Rest detection.

    window_s: moving-window length (s).
    th_gyr_dps: max RMS deviation of the gyro from its window mean (°/s), summed over axes.
    th_acc: max RMS deviation of the accelerometer from its window mean (m/s²).
    min_duration_s: shorter rest runs are dropped (s).
    trim_s: each rest segment is shrunk by this at both ends (s), away from the motion.
    """

    window_s: float = 0.5
    th_gyr_dps: float = 1.0
    th_acc: float = 0.1
    min_duration_s: float = 1.0
    trim_s: float = 0.25

    def __post_init__(self):
        for k in ("window_s", "th_gyr_dps", "th_acc", "min_duration_s"):
            if not getattr(self, k) > 0:
                raise ConfigError(f"rest settings: {k} must be positive, got {getattr(self, k)!r}")
        if not self.trim_s >= 0:
            raise ConfigError(f"rest settings: trim_s must be >= 0, got {self.trim_s!r}")


def _moving_deviation(x, w):
    """RMS deviation of x (N, 3) from its centred moving mean over w samples: √Σ_axes var."""
    n = len(x)
    c1 = np.vstack([np.zeros((1, 3)), np.cumsum(x, axis=0)])
    c2 = np.vstack([np.zeros((1, 3)), np.cumsum(x * x, axis=0)])
    half = w // 2
    lo = np.clip(np.arange(n) - half, 0, n)
    hi = np.clip(np.arange(n) + (w - half), 0, n)
    cnt = (hi - lo)[:, None]
    mean = (c1[hi] - c1[lo]) / cnt
    var = np.maximum((c2[hi] - c2[lo]) / cnt - mean * mean, 0.0)
    return np.sqrt(var.sum(axis=1))


def detect_rest(gyr, acc, rate_hz, settings: RestSettings | None = None) -> np.ndarray:
    """Boolean mask (N,): the sensor is at rest.

    Rest where, in a centred window of ``window_s``, the gyro's RMS deviation from its
    window mean is below th_gyr and the accelerometer's below th_acc, for at least
    ``min_duration_s`` in a row.  (The deviation, not the gyro norm, so an unknown
    bias does not hide rest.)
    """
    s = settings or RestSettings()
    gyr = np.asarray(gyr, dtype=float)
    acc = np.asarray(acc, dtype=float)
    if gyr.ndim != 2 or gyr.shape[1] != 3 or acc.shape != gyr.shape:
        raise ValueError(f"gyr and acc must both be (N, 3); got {gyr.shape} and {acc.shape}")
    w = max(2, int(round(s.window_s * rate_hz)))
    still = (_moving_deviation(gyr, w) < np.deg2rad(s.th_gyr_dps)) & (
        _moving_deviation(acc, w) < s.th_acc
    )
    out = np.zeros(len(gyr), dtype=bool)
    for a, b in _runs(still):
        if (b - a) / rate_hz >= s.min_duration_s:
            out[a:b] = True
    return out


def _runs(mask):
    """(start, stop) of each run of True."""
    m = np.concatenate([[False], np.asarray(mask, bool), [False]])
    d = np.diff(m.astype(np.int8))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1), strict=True))


def rest_segments(mask, rate_hz=None, trim_s=0.0):
    """List of (start, stop) index pairs of rest runs, each shrunk by ``trim_s`` at both ends."""
    k = int(round(trim_s * rate_hz)) if rate_hz else 0
    return [(a + k, b - k) for a, b in _runs(mask) if b - a > 2 * k + 1]


def static_gyro_bias(gyr, mask=None) -> np.ndarray:
    """b_w = mean of the gyro over the rest samples (all samples if mask is None)."""
    gyr = np.asarray(gyr, dtype=float)
    sel = gyr if mask is None else gyr[np.asarray(mask, bool)]
    if len(sel) == 0:
        raise CalibrationError(
            "static gyro bias: no rest samples (hold the IMU still for a few seconds)"
        )
    return sel.mean(axis=0)


def _upper(p):
    C = np.zeros((3, 3))
    C[np.triu_indices(3)] = p
    return C


def calibrate_accelerometer(means, g=G_STANDARD, full=None):
    """Bias b and C with |C (a_i − b)| = g for the mean specific forces a_i (K, 3): C solved upper
    triangular, returned as the symmetric factor of its polar decomposition (module docstring).

    Solved by ``scipy.optimize.least_squares`` (residuals |C (a_i − b)| − g, in m/s²)
    from b = 0, C = I / (mean |a_i| / g).  ``full``: fit the off-diagonal terms too
    (default: when K >= 12; 6-11 positions fit bias and diagonal scale).  The full model
    has 9 unknowns: from 9 orientations the equations are solved exactly by more than one
    (b, C) — a simulated unit's 9 holds gave C₀₁ = 0.74 at zero residual — so it needs
    more orientations than unknowns, and a fit that is not a sensor's (a scale factor or a
    misalignment beyond ``MAX_DEVIATION`` of the nominal) is refused.
    Returns (b (3,), C (3, 3), residual RMS m/s²).
    """
    from scipy.optimize import least_squares

    a = np.asarray(means, dtype=float).reshape(-1, 3)
    k = len(a)
    if full is None:
        full = k >= FULL_MIN_POSITIONS
    need = FULL_MIN_POSITIONS if full else 6
    if k < need:
        raise CalibrationError(
            f"accelerometer calibration: {k} static orientations found, need at least {need} "
            f"({'full' if full else 'bias + scale'} model); hold the IMU still in more orientations"
        )
    # the orientations must span the sphere, or bias and scale are not separable
    u = a / np.linalg.norm(a, axis=1, keepdims=True)
    if np.linalg.svd(u - 0 * u.mean(0), compute_uv=False)[-1] < 0.3 * np.sqrt(k / 3):
        raise CalibrationError(
            "accelerometer calibration: the static orientations do not cover all axes "
            "(each axis must point up and down at least once)"
        )
    s0 = g / np.mean(np.linalg.norm(a, axis=1))
    diag_idx = [0, 3, 5]  # positions of C00, C11, C22 in the upper-triangle vector

    def unpack(p):
        b = p[:3]
        if full:
            C = _upper(p[3:])
        else:
            C = np.diag(p[3:6])
        return b, C

    def resid(p):
        b, C = unpack(p)
        return np.linalg.norm((a - b) @ C.T, axis=1) - g

    if full:
        c0 = np.zeros(6)
        c0[diag_idx] = s0
    else:
        c0 = np.full(3, s0)
    sol = least_squares(
        resid, np.concatenate([np.zeros(3), c0]), method="lm", xtol=1e-14, ftol=1e-14
    )
    b, C = unpack(sol.x)
    if np.any(np.diag(C) <= 0):  # the sign of each row is free; fix it positive
        C = np.diag(np.sign(np.diag(C))) @ C
    if full:
        from scipy.linalg import polar

        # C = U P: the rotation U is the static data's blind spot; P puts no axis first
        C = polar(C)[1]
    rms = float(np.sqrt(np.mean(sol.fun**2)))
    # a MEMS accelerometer is within a few % of its nominal scale and a few mrad of
    # orthogonal: a fit far outside that is one of the equations' other roots
    dev = np.abs(C / s0 - np.eye(3)).max()
    if not dev < MAX_DEVIATION:
        raise CalibrationError(
            f"accelerometer calibration: the fit is not a sensor's (scale or misalignment "
            f"{100 * dev:.0f} % off nominal, residual {1000 * rms:.1f} mm/s²): the {k} orientations "
            f"do not pin it down; hold the IMU still in more, and more varied, orientations"
        )
    return b, C, rms


def gyro_scale_from_rotations(gyr, rate_hz, rotations, bias=None):
    """Diagonal gyro scale G from recorded rotations of known size.

    rotations: list of (start, stop, rotvec_true) — sample range and the true
    rotation vector (rad, sensor axes) between the two.  The measured rotation
    vector φ_meas is the bias-corrected gyro integrated with the quaternion
    strapdown; per axis, the least-squares scale is
        g_i = Σ φ_true,i φ_meas,i / Σ φ_meas,i².
    An axis never rotated keeps scale 1.
    """
    from ..geometry import quaternion as quat

    gyr = np.asarray(gyr, dtype=float)
    b = np.zeros(3) if bias is None else np.asarray(bias, dtype=float)
    num = np.zeros(3)
    den = np.zeros(3)
    for start, stop, rv in rotations:
        q = quat.integrate_gyro(quat.IDENTITY, gyr[start:stop] - b, 1.0 / rate_hz)[-1]
        meas = quat.to_rotvec(q)
        num += np.asarray(rv, dtype=float) * meas
        den += meas * meas
    scale = np.where(den > 1e-6, num / np.where(den > 1e-6, den, 1.0), 1.0)
    return np.diag(scale)


@dataclass
class ImuCalibration:
    """Calibration of one IMU: ω = G (ω_meas − b_w), a = C (a_meas − b_a) (SI).

    gyro_bias (3,) rad/s, acc_bias (3,) m/s², acc_matrix C (3, 3), gyro_scale G (3, 3).
    ``info`` carries diagnostics (residual, number of positions, rest time).
    """

    gyro_bias: np.ndarray = field(default_factory=lambda: np.zeros(3))
    acc_bias: np.ndarray = field(default_factory=lambda: np.zeros(3))
    acc_matrix: np.ndarray = field(default_factory=lambda: np.eye(3))
    gyro_scale: np.ndarray = field(default_factory=lambda: np.eye(3))
    info: dict = field(default_factory=dict)

    def __post_init__(self):
        self.gyro_bias = np.asarray(self.gyro_bias, dtype=float).reshape(3)
        self.acc_bias = np.asarray(self.acc_bias, dtype=float).reshape(3)
        self.acc_matrix = np.asarray(self.acc_matrix, dtype=float).reshape(3, 3)
        self.gyro_scale = np.asarray(self.gyro_scale, dtype=float).reshape(3, 3)

    def apply(self, gyr, acc):
        """Raw (N, 3) or (3,) gyro and accelerometer -> calibrated (gyr, acc)."""
        gyr = np.asarray(gyr, dtype=float)
        acc = np.asarray(acc, dtype=float)
        return (gyr - self.gyro_bias) @ self.gyro_scale.T, (acc - self.acc_bias) @ self.acc_matrix.T

    # -- YAML -------------------------------------------------------------------------
    def to_dict(self) -> dict:
        r = lambda a: np.asarray(a, dtype=float).tolist()  # noqa: E731
        return {
            "gyro_bias_rad_s": r(self.gyro_bias),
            "acc_bias_m_s2": r(self.acc_bias),
            "acc_matrix": r(self.acc_matrix),
            "gyro_scale": r(self.gyro_scale),
            "info": _plain(self.info),
        }

    @classmethod
    def from_dict(cls, d: dict, where: str = "IMU calibration") -> ImuCalibration:
        if not isinstance(d, dict):
            raise ConfigError(
                f"{where}: expected a mapping with gyro_bias_rad_s, acc_bias_m_s2, ..."
            )
        shapes = {
            "gyro_bias_rad_s": (3,),
            "acc_bias_m_s2": (3,),
            "acc_matrix": (3, 3),
            "gyro_scale": (3, 3),
        }
        known = set(shapes) | {"info"}
        for k in d:
            if k not in known:
                raise ConfigError(f"{where}: unknown key {k!r} (known: {', '.join(sorted(known))})")
        vals = {}
        for k, shp in shapes.items():
            if k not in d:
                vals[k] = np.zeros(3) if shp == (3,) else np.eye(3)
                continue
            try:
                v = np.asarray(d[k], dtype=float)
            except (TypeError, ValueError) as exc:
                raise ConfigError(f"{where}: {k} must be numbers, got {d[k]!r}") from exc
            if v.shape != shp or not np.all(np.isfinite(v)):
                raise ConfigError(
                    f"{where}: {k} must be {'3 numbers' if shp == (3,) else 'a 3x3 matrix'}, got {d[k]!r}"
                )
            vals[k] = v
        return cls(
            vals["gyro_bias_rad_s"],
            vals["acc_bias_m_s2"],
            vals["acc_matrix"],
            vals["gyro_scale"],
            dict(d.get("info") or {}),
        )

    def save(self, path) -> Path:
        import yaml

        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(
            "# weldsense IMU calibration: w = G (w_meas - b_w), a = C (a_meas - b_a)\n"
            + yaml.safe_dump(self.to_dict(), sort_keys=False)
        )
        return p

    @classmethod
    def load(cls, path) -> ImuCalibration:
        import yaml

        p = Path(path)
        if not p.is_file():
            raise ConfigError(f"{p}: IMU calibration file not found")
        try:
            d = yaml.safe_load(p.read_text())
        except yaml.YAMLError as exc:
            raise ConfigError(f"{p}: not valid YAML ({exc})") from exc
        return cls.from_dict(d, where=str(p))


def load_imu_calibration(path) -> ImuCalibration:
    """Read an IMU calibration YAML written by ``weldsense calibrate-imu``."""
    return ImuCalibration.load(path)


def as_imu_calibration(calib) -> ImuCalibration:
    """``calib`` itself when it is an :class:`ImuCalibration`, else the one its YAML path holds."""
    return calib if isinstance(calib, ImuCalibration) else load_imu_calibration(calib)


def _plain(x):
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    return x


def calibrate_imu(
    gyr, acc, rate_hz, g=G_STANDARD, rest: RestSettings | None = None, rotations=None, full=None
) -> ImuCalibration:
    """Whole static calibration from one recording held still in several orientations.

    Rest segments are found automatically (:func:`detect_rest`); the gyro bias is the
    mean gyro over all of them, the accelerometer is solved from each segment's mean
    (:func:`calibrate_accelerometer`), and ``rotations`` (see
    :func:`gyro_scale_from_rotations`) add a gyro scale when given.
    """
    rest = rest or RestSettings()
    gyr = np.asarray(gyr, dtype=float)
    acc = np.asarray(acc, dtype=float)
    mask = detect_rest(gyr, acc, rate_hz, rest)
    segs = rest_segments(mask, rate_hz, rest.trim_s)
    if not segs:
        raise CalibrationError(
            "IMU calibration: no rest found (hold the IMU still, then turn it, several times)"
        )
    sel = np.zeros(len(gyr), dtype=bool)
    for a, b in segs:
        sel[a:b] = True
    b_w = static_gyro_bias(gyr, sel)
    means = _distinct(np.array([acc[a:b].mean(axis=0) for a, b in segs]))
    b_a, C, rms = calibrate_accelerometer(means, g=g, full=full)
    G = np.eye(3) if not rotations else gyro_scale_from_rotations(gyr, rate_hz, rotations, bias=b_w)
    info = {
        "positions": len(means),
        "rest_s": float(sel.sum() / rate_hz),
        "residual_rms_m_s2": rms,
        "gravity_m_s2": float(g),
        "model": "full" if (full if full is not None else len(means) >= FULL_MIN_POSITIONS) else "bias+scale",
    }
    return ImuCalibration(b_w, b_a, C, G, info)


def _distinct(means, min_angle_deg=5.0):
    """Merge rest segments in the same orientation (a pause split in two) by averaging them."""
    out = []
    cnt = []
    for m in means:
        u = m / np.linalg.norm(m)
        for i, o in enumerate(out):
            if np.dot(u, o / np.linalg.norm(o)) > np.cos(np.deg2rad(min_angle_deg)):
                out[i] = (o * cnt[i] + m) / (cnt[i] + 1)
                cnt[i] += 1
                break
        else:
            out.append(m.copy())
            cnt.append(1)
    return np.array(out)
