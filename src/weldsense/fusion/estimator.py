"""The fusion estimator: one object for live (per sample) and batch use.

``FusionEstimator`` wraps the compiled equations of :mod:`.kernels`:

* live: ``update_imu(t, gyr, acc) -> row`` and ``update_vision(obs, t_capture)``,
* batch: ``run(t, gyr, acc, observations) -> FusionOutput`` — a numba loop over the
  same ``imu_step`` / ``vision_step`` functions, so both give the same numbers.

``get_state()`` / ``set_state()`` copy the whole filter (one float array), so a
run split in two equals an unsplit run.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..geometry import quaternion as quat
from . import layout as L
from .kernels import imu_step, run_batch, vision_step
from .settings import FLAG_NAMES, FusionSettings


@dataclass
class Geometry:
    """What the estimator needs to know about the rig.

    R_TS: mounting rotation (S -> T); t_TS: IMU position in T (m); torch_length_m:
    tip to tail; camera: a CameraModel with T_WC, or None; marker: vision gives poses;
    body_end_to_tip_m: the distance along the axis from the front of the torch's dark
    body to the tip, as measured on the torch (None: learned from the frames only).
    """

    R_TS: np.ndarray = field(default_factory=lambda: np.eye(3))
    t_TS: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, -0.2]))
    torch_length_m: float = 0.20
    camera: object | None = None
    marker: bool = False
    body_end_to_tip_m: float | None = None  # weld.yaml torch.body_end_to_tip_m (the rigid tip's stated distance)


def pack_coefficients(settings: FusionSettings, geometry: Geometry, use_vision: bool = True) -> np.ndarray:
    """Settings + geometry -> the flat coefficient array ``c`` of the kernels (computed once)."""
    from scipy.stats import chi2

    s = settings
    c = np.zeros(L.N_COEF)
    c[L.C_GYRO_NOISE] = s.gyro_noise
    c[L.C_BIAS_WALK] = s.gyro_bias_walk
    # the bias-rate state only where it is observable (settings.bias_rate_pose_only)
    rate_on = use_vision and (bool(geometry.marker) or not s.bias_rate_pose_only)
    c[L.C_BIAS_RATE_WALK] = s.gyro_bias_rate_walk if rate_on else 0.0
    c[L.C_INIT_BIAS_RATE] = s.init_bias_rate_std
    c[L.C_LEVER] = 1.0 if s.gravity_lever_arm else 0.0
    c[L.C_INIT_TILT] = s.init_tilt_std
    c[L.C_INIT_HEADING] = s.init_heading_std
    c[L.C_INIT_BIAS] = s.init_bias_std
    c[L.C_G] = s.gravity
    c[L.C_GRAV_DT] = 1.0 / s.gravity_rate_hz if s.gravity_rate_hz > 0 else np.inf
    c[L.C_ACC_DIR] = s.acc_dir_noise
    c[L.C_ACC_REJ] = s.acc_reject
    c[L.C_VIS_ANGLE] = s.vision_angle_noise
    c[L.C_VIS_ROT] = s.vision_pose_rot_noise
    c[L.C_VIS_POS] = s.vision_pos_noise
    c[L.C_MIN_Q] = s.min_quality
    c[L.C_RECOVER] = s.recover_s
    c[L.C_REST_GYR] = s.rest_gyr_std
    c[L.C_REST_ACC] = s.rest_acc_std
    c[L.C_REST_TAU] = max(s.rest_window_s, 1e-6)
    c[L.C_ZR_NOISE] = s.zero_rate_noise
    c[L.C_TIP_ACC] = s.tip_acc_noise
    c[L.C_TIP_BIAS] = s.tip_acc_bias_walk
    c[L.C_TIP_V0] = s.tip_init_vel_std
    c[L.C_TIP_B0] = s.tip_init_bias_std
    c[L.C_AIM_PRIOR] = s.aim_prior_noise
    c[L.C_RIGID] = 1.0 if s.rigid_tip else 0.0
    c[L.C_RIGID_TAU] = max(s.rigid_tip_memory_s, 1e-3)
    c[L.C_RIGID_MIN_N] = s.rigid_tip_min_frames
    d0 = geometry.body_end_to_tip_m
    c[L.C_RIGID_D0] = float(d0) if d0 is not None and d0 > 0 else np.nan
    c[L.C_RIGID_D0_VAR] = max(s.rigid_tip_stated_sigma_m, 1e-6) ** 2
    c[L.C_RESOLVE_AMB] = float(s.marker_resolve_ambiguity)
    c[L.C_TIP_HOLD] = s.tip_hold_s
    c[L.C_TIP_COAST_MAX] = s.tip_coast_max_s
    c[L.C_HEADING_SCAN] = 1.0 if s.heading_scan else 0.0
    c[L.C_RAY_ONLY] = 1.0 if s.angle_ray_only else 0.0
    c[L.C_AXIS_PLANE] = 1.0 if s.vision_axis_plane else 0.0
    c[L.C_TIP_SIG_PX] = 1.0 if s.tip_sigma_from_tracker else 0.0
    c[L.C_TIP_MAX_SIG] = s.tip_max_sigma_px if s.tip_max_sigma_px > 0 else np.inf
    c[L.C_GYRO_INTERVAL] = 1.0 if s.gyro_interval_mean else 0.0
    c[L.C_DECOUPLE_HEADING] = 1.0 if s.decouple_heading else 0.0
    c[L.C_DRIFT_MAX] = s.bias_drift_max
    c[L.C_HSTAY] = s.health_stay
    c[L.C_HOK] = s.health_ok
    c[L.C_CHI1] = chi2.ppf(s.gate_prob, 1)
    c[L.C_CHI2] = chi2.ppf(s.gate_prob, 2)
    c[L.C_CHI3] = chi2.ppf(s.gate_prob, 3)
    c[L.C_GYR_RANGE] = s.gyro_range
    c[L.C_ACC_RANGE] = s.acc_range
    c[L.C_R_TS : L.C_R_TS + 9] = np.asarray(geometry.R_TS, float).reshape(9)
    c[L.C_T_TS : L.C_T_TS + 3] = np.asarray(geometry.t_TS, float).reshape(3)
    c[L.C_LEN] = geometry.torch_length_m
    cam = geometry.camera
    if cam is not None and getattr(cam, "T_WC", None) is not None:
        c[L.C_HAS_CAM] = 1.0
        c[L.C_FX], c[L.C_FY], c[L.C_CX], c[L.C_CY] = cam.fx, cam.fy, cam.cx, cam.cy
        c[L.C_DIST : L.C_DIST + 5] = cam.dist[:5]
        T_CW = cam.T_CW
        c[L.C_R_CW : L.C_R_CW + 9] = T_CW[:3, :3].reshape(9)
        c[L.C_T_CW : L.C_T_CW + 3] = T_CW[:3, 3]
        c[L.C_CAM_C : L.C_CAM_C + 3] = np.asarray(cam.T_WC, float)[:3, 3]
    c[L.C_MARKER] = 1.0 if geometry.marker else 0.0
    c[L.C_USE_VIS] = 1.0 if use_vision else 0.0
    return c


def new_state() -> np.ndarray:
    s = np.zeros(L.N_STATE)
    s[L.Q] = 1.0
    s[L.T_LAST] = np.nan
    s[L.T_VIS] = -np.inf
    s[L.T_FRAME] = np.nan
    s[L.T_GRAV] = -np.inf
    s[L.HV : L.HV + 3] = [0.05, 0.15, 0.80]  # vision: not seen yet
    s[L.HI : L.HI + 3] = [0.90, 0.08, 0.02]
    s[L.NIS_G] = np.nan
    s[L.T_TIP] = -np.inf
    return s


def _rotation_cov_T(r, col_std, col_off, C):
    """A marker pose's rotation covariance C (in T, rad²) into a row: its stds and its
    off-diagonals [01, 02, 12] (a far marker's is far from diagonal: correlations of ±0.9,
    principal stds 0.09°, 1.3° and 12° at 0.7 m, whose weak direction the diagonal alone
    would have claimed ~20× better known than it is)."""
    r[col_std : col_std + 3] = np.sqrt(np.clip(np.diag(C), 0, None))
    r[col_off : col_off + 3] = C[0, 1], C[0, 2], C[1, 2]


def observations_to_rows(observations, time_offset_s: float = 0.0, noise_only: bool = False) -> np.ndarray:
    """Observation list (None = frame without result, or (t, None) pairs) -> (M, N_OBS) rows.

    ``observations`` items are Observation objects, or (t, Observation|None) pairs when
    frames the tracker could not use must still count (for the health model).
    Row times are capture times on the IMU clock: stamp − time_offset_s.  Sorted by time.
    ``noise_only``: a marker pose's covariance without its constant part (``pose_cov_noise``
    in the diagnostics: a clipped edge's unknown offset), for the time-offset search.
    """
    rows = []
    for item in observations:
        if isinstance(item, tuple):
            t_frame, ob = item
        else:
            t_frame, ob = (item.t if item is not None else None), item
        if t_frame is None:
            continue
        rows.append(observation_row(ob, float(t_frame) - time_offset_s, noise_only))
    if not rows:
        return np.zeros((0, L.N_OBS))
    out = np.array(rows)
    return out[np.argsort(out[:, L.O_T], kind="stable")]


def observation_row(ob, t_capture: float, noise_only: bool = False) -> np.ndarray:
    r = np.full(L.N_OBS, np.nan)
    r[L.O_T] = t_capture
    r[L.O_KIND] = 0.0
    r[L.O_QUAL] = 0.0
    if ob is None:
        return r
    r[L.O_QUAL] = float(ob.quality)
    r[L.O_ANGLE] = float(ob.angle_rad) if ob.angle_rad is not None else np.nan
    if ob.tip_W is not None:
        r[L.O_TIP : L.O_TIP + 3] = np.asarray(ob.tip_W, float).reshape(3)
    dg = getattr(ob, "diagnostics", None) or {}
    for key, col in (("tip_sigma_px", L.O_TSIG), ("tip_quality", L.O_TQ), ("tip_sigma_across_px", L.O_TSIG_AC),
                     ("body_end_sigma_px", L.O_END_SIG)):
        v = dg.get(key)
        if v is not None and np.isfinite(float(v)):
            r[col] = float(v)
    if "tip_measured" in dg:
        r[L.O_TMEAS] = 1.0 if dg["tip_measured"] else 0.0
    ray = dg.get("body_end_ray_W")
    if ray is not None:
        r[L.O_END : L.O_END + 3] = np.asarray(ray, float).reshape(3)
    plane = dg.get("axis_plane_W")
    if plane is not None:
        r[L.O_PLANE : L.O_PLANE + 3] = np.asarray(plane, float).reshape(3)
    if ob.pose_WT is not None:
        T = np.asarray(ob.pose_WT, float)
        r[L.O_KIND] = 2.0
        r[L.O_QWT : L.O_QWT + 4] = quat.from_matrix(T[:3, :3])
        r[L.O_PWT : L.O_PWT + 3] = T[:3, 3]
        if ob.pose_cov is not None:
            cov = np.asarray(ob.pose_cov, float)
            noise = dg.get("pose_cov_noise")
            noise = cov if noise is None else np.asarray(noise, float)
            if noise_only:
                cov = noise
            # pose_cov rotation block is in W; the filter's δθ is in T: rotate it
            R = T[:3, :3]
            _rotation_cov_T(r, L.O_SROT, L.O_SROTC, R.T @ cov[:3, :3] @ R)
            # the position's noise (a constant offset of it does not average out, and the
            # speed does not see it)
            r[L.O_SPOS : L.O_SPOS + 3] = np.sqrt(np.clip(np.diag(noise[3:, 3:]), 0, None))
        alt = dg.get("pose_WT_alt")
        if alt is not None and dg.get("quality_resolved") is not None:
            # an ambiguous frame's other IPPE solution (the filter's prediction may choose it)
            Ta = np.asarray(alt, float)
            r[L.O_QWT2 : L.O_QWT2 + 4] = quat.from_matrix(Ta[:3, :3])
            r[L.O_QRES] = float(dg["quality_resolved"])
            ca = dg.get("pose_cov_alt")
            if ca is not None:
                Ra = Ta[:3, :3]
                _rotation_cov_T(r, L.O_SROT2, L.O_SROTC2, Ra.T @ np.asarray(ca, float)[:3, :3] @ Ra)
        pm, cm, tm = (dg.get(k) for k in ("marker_origin_W", "marker_origin_cov_W", "marker_origin_T"))
        if pm is not None and cm is not None and tm is not None:
            r[L.O_PM : L.O_PM + 3] = np.asarray(pm, float).reshape(3)
            r[L.O_SPM : L.O_SPM + 3] = np.sqrt(np.clip(np.diag(np.asarray(cm, float)), 0, None))
            r[L.O_TM : L.O_TM + 3] = np.asarray(tm, float).reshape(3)
    elif np.isfinite(r[L.O_ANGLE]):
        r[L.O_KIND] = 1.0
    return r


@dataclass
class FusionOutput:
    """Batch result: per output IMU sample (rows at ``stride``) and per frame."""

    t: np.ndarray  # (N,) s
    q_WT: np.ndarray  # (N,4)
    tip_W: np.ndarray  # (N,3) m, NaN until vision seeded the tip
    vel_W: np.ndarray  # (N,3) m/s
    gyro_bias_S: np.ndarray  # (N,3) rad/s
    flags: np.ndarray  # (N,) int bits of settings.FLAG_NAMES
    p_diag: np.ndarray  # (N,9) attitude covariance diagonal [δθ, δb, δḃ] (T), rad², (rad/s)², (rad/s²)²
    pos_var: np.ndarray  # (N,3)
    nis_gravity: np.ndarray  # (N,)
    p_vision_good: np.ndarray  # (N,)
    p_imu_good: np.ndarray  # (N,)
    frame_t: np.ndarray  # (M,) capture time of each vision row
    frame_diag: np.ndarray  # (M, N_DIAG)
    n_vision_used: int = 0
    gyro_bias_rate_S: np.ndarray | None = None  # (N,3) rad/s², estimated ḃ (0 without the rate state)
    rows: np.ndarray | None = None  # (N, N_ROW) the output rows every field above is read from (layout R_*)

    def flag(self, name: str) -> np.ndarray:
        return (self.flags >> FLAG_NAMES.index(name) & 1).astype(bool)


class FusionEstimator:
    """Error-state Kalman filter over q_WT, the gyro bias and its rate, plus the tip filter.

    Equations: see :mod:`weldsense.fusion.kernels`.
    """

    def __init__(self, settings: FusionSettings | None = None, geometry: Geometry | None = None, use_vision: bool = True):
        self.settings = settings or FusionSettings()
        self.geometry = geometry or Geometry()
        self.c = pack_coefficients(self.settings, self.geometry, use_vision)
        self.s = new_state()
        self._row = np.empty(L.N_ROW)
        self._diag = np.empty(L.N_DIAG)
        self.R_ST = np.asarray(self.geometry.R_TS, float).T

    # -- live -------------------------------------------------------------------------------
    def update_imu(self, t: float, gyr, acc) -> np.ndarray:
        """One IMU sample (S frame, raw) at time t (s); returns the output row (layout R_*)."""
        g = np.asarray(gyr, float)
        a = np.asarray(acc, float)
        imu_step(self.s, self.c, float(t), g[0], g[1], g[2], a[0], a[1], a[2], self._row)
        return self._row.copy()

    def update_vision(self, obs, t_capture: float | None = None) -> bool:
        """One frame's observation (or None) at capture time t_capture (IMU clock, s)."""
        if t_capture is None:
            t_capture = obs.t
        o = observation_row(obs, float(t_capture))
        return bool(vision_step(self.s, self.c, o, self._diag))

    @property
    def last_vision_diag(self) -> np.ndarray:
        return self._diag.copy()

    # -- state --------------------------------------------------------------------------------
    def get_state(self) -> np.ndarray:
        return self.s.copy()

    def set_state(self, state) -> None:
        state = np.asarray(state, float)
        if state.shape != (L.N_STATE,):
            raise ValueError(f"fusion state must have shape ({L.N_STATE},), got {state.shape}")
        self.s = state.copy()

    @property
    def q_WT(self) -> np.ndarray:
        return self.s[L.Q : L.Q + 4].copy()

    @property
    def gyro_bias_S(self) -> np.ndarray:
        return self.R_ST @ self.s[L.BG : L.BG + 3]

    @property
    def gyro_bias_rate_S(self) -> np.ndarray:
        """Estimated rate of change of the gyro bias in S, rad/s² (0 without the rate state)."""
        return self.R_ST @ self.s[L.BD : L.BD + 3]

    # -- batch -----------------------------------------------------------------------------------
    def run(self, t, gyr, acc, obs_rows=None, stride: int = 1) -> FusionOutput:
        """Batch over IMU arrays and observation rows (see observations_to_rows)."""
        t = np.ascontiguousarray(t, dtype=float)
        gyr = np.ascontiguousarray(gyr, dtype=float)
        acc = np.ascontiguousarray(acc, dtype=float)
        obs = np.zeros((0, L.N_OBS)) if obs_rows is None else np.ascontiguousarray(obs_rows, dtype=float)
        stride = max(1, int(stride))
        n_out = (len(t) + stride - 1) // stride
        out = np.empty((n_out, L.N_ROW))  # every row is written by run_batch
        diag = np.full((len(obs), L.N_DIAG), np.nan)
        used = run_batch(self.s, self.c, t, gyr, acc, obs, stride, out, diag)
        return self._to_output(t[::stride], out, obs, diag, used)

    def _to_output(self, t, out, obs, diag, used) -> FusionOutput:
        return FusionOutput(
            t=t,
            q_WT=out[:, L.R_Q : L.R_Q + 4],
            tip_W=out[:, L.R_TIP : L.R_TIP + 3],
            vel_W=out[:, L.R_VTIP : L.R_VTIP + 3],
            gyro_bias_S=out[:, L.R_BG : L.R_BG + 3] @ self.R_ST.T,
            flags=out[:, L.R_FLAGS].astype(np.int64),
            p_diag=out[:, L.R_PDIAG : L.R_PDIAG + L.NE],
            pos_var=out[:, L.R_PPDIAG : L.R_PPDIAG + 3],
            nis_gravity=out[:, L.R_NISG],
            p_vision_good=out[:, L.R_HV],
            p_imu_good=out[:, L.R_HI],
            frame_t=obs[:, L.O_T].copy() if len(obs) else np.zeros(0),
            frame_diag=diag,
            n_vision_used=int(used),
            gyro_bias_rate_S=out[:, L.R_BD : L.R_BD + 3] @ self.R_ST.T,
            rows=out,
        )

    @staticmethod
    def rows_to_output(estimator, t, rows, obs=None, diag=None) -> FusionOutput:
        obs = np.zeros((0, L.N_OBS)) if obs is None else obs
        diag = np.zeros((0, L.N_DIAG)) if diag is None else diag
        return estimator._to_output(np.asarray(t, float), np.asarray(rows), obs, diag, int(np.nansum(diag[:, L.D_USED])) if len(diag) else 0)
