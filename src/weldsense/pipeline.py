"""``ws.process()``: session -> vision -> fusion -> welding quantities -> Result.

Modes (``sensors``, ``method``):

* ``("imu", "vision")``, ``"fusion"`` — the error-state Kalman filter of
  :mod:`weldsense.fusion` with the camera–IMU time offset and (if sensor.yaml lacks
  T_BS) the mounting estimated from the data.  One row per IMU sample.
* ``("imu",)`` — the same filter with vision off: tilt from gravity, gyro
  integration.  The heading is unobservable; :func:`weldsense.fusion.kernels.init_attitude`
  fixes it so that the horizontal part of the torch's pointing direction is along +X_W
  at the first sample (no assumption on how the torch or IMU is rolled).  So IMU-only
  travel/work angles are relative to the start direction: the work angle starts at 90°,
  the travel angle at the full tilt from vertical, and both follow the gyro from there
  (heading drift included).  Position columns NaN.
* ``("vision",)`` — camera only, one row per frame: marker poses as they are;
  silhouette: the torch assumed in the side plane (tail ray ∩ plane y = 0, the
  thesis's 2-D view), NaN where vision is lost.
* ``method="thesis"`` — the thesis's own pipeline (:mod:`weldsense.fusion.thesis`):
  sweep-line angle, switching RLS, gyro integration, no Kalman filter.

``LiveProcessor`` runs the same per-sample estimator for the live dashboard.
"""

from __future__ import annotations

import json
import logging
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from .errors import ConfigError, SessionError
from .fusion import layout as L
from .fusion.estimator import FusionEstimator, Geometry, observation_row, observations_to_rows
from .fusion.settings import FLAG_NAMES, Flags, FusionSettings
from .geometry import quantities as wq
from .geometry import quaternion as quat

log = logging.getLogger(__name__)

COLUMNS = [
    "t_ns", "q_w", "q_x", "q_y", "q_z", "tip_x_mm", "tip_y_mm", "tip_z_mm", "work_angle_deg",
    "travel_angle_deg", "travel_speed_mm_s", "ctwd_mm", "aim_mm", "vision_ok", "imu_ok",
]  # fmt: skip
SENSORS = ("imu", "vision")
METHODS = ("fusion", "thesis")


@dataclass
class Result:
    """What ``process`` returns: the estimates table, the summary and diagnostics."""

    estimates: pd.DataFrame
    summary: dict
    diagnostics: dict = field(default_factory=dict)

    def write(self, out_dir) -> Path:
        """estimates.csv, summary.json (and report.html if the report package is there)."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        self.estimates.to_csv(out / "estimates.csv", index=False, float_format="%.6g")
        (out / "summary.json").write_text(json.dumps(_jsonable(self.summary), indent=2, allow_nan=False) + "\n")
        try:
            from .report.html import write_report
        except ImportError:
            write_report = None
        if write_report is not None:
            try:
                write_report(out)
            except Exception as exc:  # the report must never lose the estimates
                log.warning("report.html not written: %s", exc)
        return out


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not np.isfinite(x):
        return None
    return x


# ---- mounting and geometry ---------------------------------------------------------------------


def _geometry(session, R_TS, t_TS, use_marker) -> Geometry:
    return Geometry(
        R_TS=R_TS,
        t_TS=t_TS,
        torch_length_m=float(session.rig.torch_length_m),
        camera=session.camera,
        marker=use_marker,
    )


def _given_mounting(session):
    T = session.imu_sensor.T_BS if session.imu_sensor is not None else None
    if T is None:
        return None
    T = np.asarray(T, float)
    return T[:3, :3].copy(), T[:3, 3].copy()


# ---- the main entry ---------------------------------------------------------------------------


def process(session, sensors=("imu", "vision"), method="fusion", settings=None, imu_calibration=None, progress=False, rate_hz=None, observations=None) -> Result:
    """Process a loaded session; see the module docstring for the modes.

    ``rate_hz``: output rate (default: every IMU sample).  ``observations``: vision
    observations already computed (list of Observation, or (stamp, Observation|None)
    pairs); by default every frame goes through ``weldsense.vision.track_session``.
    """
    sensors = tuple(sensors)
    bad = [s for s in sensors if s not in SENSORS]
    if bad or not sensors:
        raise ConfigError(f"sensors: expected some of {', '.join(SENSORS)}, got {', '.join(sensors) or 'nothing'}")
    if method not in METHODS:
        raise ConfigError(f"method: expected one of {', '.join(METHODS)}, got {method!r}")
    settings = settings or FusionSettings()
    if isinstance(settings, dict):
        settings = FusionSettings.from_dict(settings)
    imu = session.imu
    if imu is None or len(imu.t) < 2:
        raise SessionError(f"{session.path}: mav0/imu0/data.csv: expected at least 2 IMU samples")
    gyr, acc = np.asarray(imu.gyr, float), np.asarray(imu.acc, float)
    calib_info = None
    if imu_calibration is not None:
        gyr, acc, calib_info = _apply_calibration(imu_calibration, gyr, acc)
    t = np.asarray(imu.t, float)
    use_vision = "vision" in sensors and session.camera is not None and (session.n_frames > 0 or bool(observations))
    if "vision" in sensors and not use_vision and sensors == ("vision",):
        raise SessionError(f"{session.path}: --sensors vision needs a camera (mav0/cam0/sensor.yaml and frames)")
    if observations is None:
        observations = _track(session, progress) if use_vision else []
    elif not use_vision:
        observations = []
    marker = use_vision and session.rig.vision_mode == "marker"
    diagnostics: dict = {}
    summary: dict = {"sensors": list(sensors), "method": method}
    if calib_info:
        summary["imu_calibration"] = calib_info

    if sensors == ("vision",):
        df, diag = _vision_only(session, observations)
        diagnostics.update(diag)
        summary.update(_summary_common(session, df, t))
        summary["time_offset_s"] = None
        return _finish(session, df, summary, diagnostics)

    # time offset (camera stamps are late) -------------------------------------------------
    from .fusion.time_offset import estimate_time_offset

    time_offset = 0.0
    if use_vision:
        to = estimate_time_offset(t, gyr, _frames_with_obs(session, observations), max_offset_s=settings.max_time_offset_s)
        time_offset = to.offset_s
        diagnostics["time_offset_curve"] = to.cost_curve
        summary["time_offset_quality"] = to.quality
        summary["time_offset_ambiguous"] = to.ambiguous
    # mounting -----------------------------------------------------------------------------------
    given = _given_mounting(session)
    L_torch = float(session.rig.torch_length_m)
    if given is not None:
        R_TS, t_TS = given
        mounting = {"source": "imu0/sensor.yaml T_BS", "estimated": False}
    else:
        from .fusion.mounting import estimate_mounting

        m = estimate_mounting(t, gyr, acc, _frames_with_obs(session, observations), time_offset, session.camera, L_torch) if use_vision else None
        if m is None:
            R_TS, t_TS = np.eye(3), np.array([0.0, 0.0, -L_torch])
            mounting = {"source": "assumed identity (no T_BS, no usable vision)", "estimated": False}
        else:
            R_TS, t_TS = m.R_TS, np.array([0.0, 0.0, -L_torch])
            mounting = {"source": m.method, "estimated": True, "residual_rad": m.residual_rad}
    mounting["q_TS"] = quat.from_matrix(R_TS).tolist()
    mounting["R_TS"] = R_TS.tolist()
    mounting["t_TS_m"] = np.asarray(t_TS).tolist()
    summary["mounting"] = mounting
    if use_vision:
        from .fusion.time_offset import refine_time_offset_filter

        geo = _geometry(session, R_TS, t_TS, marker)
        # frames arrive late, never early: τ ∈ [0, max_time_offset_s]
        tau, curve = refine_time_offset_filter(
            lambda: FusionEstimator(settings, geo, use_vision=True),
            t, gyr, acc, _frames_with_obs(session, observations), 0.0, settings.max_time_offset_s,
        )
        diagnostics["time_offset_filter_curve"] = curve
        summary["time_offset_crosscorr_s"] = time_offset
        # the filter curve is trusted when the filter used most frames near its optimum;
        # with vision mostly lost its innovations are recovery transients, not timing
        used = float(curve[int(np.nanargmin(curve[:, 1])), 2]) if tau is not None else 0.0
        summary["time_offset_filter_used_fraction"] = used
        cc_ok = summary.get("time_offset_quality", 0.0) >= 0.3
        summary["time_offset_confident"] = True
        if tau is not None and used >= 0.5:
            time_offset = tau
            summary["time_offset_method"] = "filter innovations"
        elif cc_ok and not to.ambiguous:
            summary["time_offset_method"] = "cross-correlation"
        elif cc_ok:
            summary["time_offset_method"] = "cross-correlation (ambiguous: several minima)"
            summary["time_offset_confident"] = False
        elif tau is not None:
            time_offset = tau
            summary["time_offset_method"] = "filter innovations (few frames used: uncertain)"
            summary["time_offset_confident"] = False
        else:
            time_offset = 0.0  # no information in the data: say so rather than guess
            summary["time_offset_method"] = "none (too few good frames with motion)"
            summary["time_offset_confident"] = False
        if mounting["estimated"]:  # once more with the refined offset
            from .fusion.mounting import estimate_mounting

            m = estimate_mounting(t, gyr, acc, _frames_with_obs(session, observations), time_offset, session.camera, L_torch)
            if m is not None:
                R_TS = m.R_TS
                mounting.update(residual_rad=m.residual_rad, q_TS=quat.from_matrix(R_TS).tolist(), R_TS=R_TS.tolist())

    if method == "thesis":
        from .fusion.thesis import run_thesis

        out = run_thesis(t, gyr, acc, observations, time_offset, _geometry(session, R_TS, t_TS, marker), settings, use_vision)
        df = _table(session, out.t, out.q_WT, out.tip_W, out.vision_ok, out.imu_ok, settings, extra={})
        diagnostics.update(out.diagnostics)
    else:
        est = FusionEstimator(settings, _geometry(session, R_TS, t_TS, marker), use_vision=use_vision)
        rows = observations_to_rows(_frames_with_obs(session, observations), time_offset) if use_vision else None
        stride = 1
        if rate_hz:
            stride = max(1, int(round(imu.rate_hz / float(rate_hz))))
        fo = est.run(t, gyr, acc, rows, stride=stride)
        tip = fo.tip_W if use_vision else np.full_like(fo.tip_W, np.nan)
        vision_ok = fo.flag("vision_ok") if use_vision else np.zeros(len(fo.t), bool)
        extra = {name: fo.flag(name).astype(np.int8) for name in FLAG_NAMES if name not in ("vision_ok", "imu_ok")}
        extra["p_vision_good"] = fo.p_vision_good
        extra["p_imu_good"] = fo.p_imu_good
        for i, ax in enumerate("xyz"):
            extra[f"gyro_bias_{ax}_rad_s"] = fo.gyro_bias_S[:, i]
        df = _table(session, fo.t, fo.q_WT, tip, vision_ok, fo.flag("imu_ok"), settings, extra, vel=fo.vel_W if use_vision else None)
        diagnostics.update(
            t=fo.t,
            gyro_bias_S=fo.gyro_bias_S,
            p_diag=fo.p_diag,
            pos_var=fo.pos_var,
            nis_gravity=fo.nis_gravity,
            flags=fo.flags,
            frame_t=fo.frame_t,
            frame_innovation=fo.frame_diag[:, L.D_INNOV : L.D_INNOV + 3],
            frame_nis=fo.frame_diag[:, L.D_NIS],
            frame_used=fo.frame_diag[:, L.D_USED],
            frame_health_symbol=fo.frame_diag[:, L.D_SYMBOL],
            frame_tip_nis=fo.frame_diag[:, L.D_POS_INNOV : L.D_POS_INNOV + 3],
        )
        summary["gyro_bias_rad_s"] = fo.gyro_bias_S[-1].tolist()
        summary["gyro_bias_deg_s"] = np.degrees(fo.gyro_bias_S[-1]).tolist()
        summary["vision_frames_used"] = fo.n_vision_used
        summary["vision_frames"] = int(session.n_frames) if use_vision else 0
    summary["time_offset_s"] = time_offset if use_vision else None
    summary.update(_summary_common(session, df, t))
    return _finish(session, df, summary, diagnostics)


def _finish(session, df, summary, diagnostics) -> Result:
    summary["quantities"] = _quantity_stats(df)
    try:
        from .weld import scoring
    except ImportError:
        scoring = None
    if scoring is not None:
        try:
            sc = scoring.score(df, session.rig.procedure)
            summary["score"] = sc.get("score")
            summary["scoring"] = sc
            _merge_band(summary["quantities"], sc.get("quantities", {}))
        except Exception as exc:  # scoring is an extra: never lose the estimates for it
            log.warning("scoring failed: %s", exc)
    return Result(estimates=df, summary=summary, diagnostics=diagnostics)


def _merge_band(qstats, scored):
    """Copy each scored quantity's band and percent in band next to our mean/std."""
    from .weld.procedures import QUANTITIES

    for q, st in scored.items():
        col = QUANTITIES[q][0] if q in QUANTITIES else q
        if col in qstats:
            qstats[col].update(band=[st.get("low"), st.get("high")], percent_in_band=st.get("pct_in_tolerance"))


def _quantity_stats(df) -> dict:
    from .weld.procedures import LABELS, QUANTITIES

    labels = {}
    try:
        labels = {spec[0]: LABELS[k] for k, spec in QUANTITIES.items()}
    except Exception:  # noqa: BLE001 - labels are cosmetic
        labels = {}
    out = {}
    for col in ("travel_angle_deg", "work_angle_deg", "travel_speed_mm_s", "ctwd_mm", "aim_mm", "tip_z_mm"):
        x = df[col].to_numpy(dtype=float) if col in df else np.zeros(0)
        ok = np.isfinite(x)
        st = {"mean": float(x[ok].mean()) if ok.any() else None, "std": float(x[ok].std()) if ok.any() else None, "percent_known": float(100 * ok.mean()) if len(x) else 0.0}
        if col in labels:
            st["label"] = labels[col]
        out[col] = st
    return out


def _summary_common(session, df, t) -> dict:
    vis = df["vision_ok"].to_numpy(dtype=float) if len(df) else np.zeros(0)
    imu = df["imu_ok"].to_numpy(dtype=float) if len(df) else np.zeros(0)
    return {
        "duration_s": float(t[-1] - t[0]),
        "samples": int(len(df)),
        "sensor_health": {
            "vision": float(100 * np.nanmean(vis)) if len(vis) else 0.0,
            "imu": float(100 * np.nanmean(imu)) if len(imu) else 0.0,
        },
        "session": str(session.path),
    }


def _apply_calibration(calib, gyr, acc):
    if isinstance(calib, str | Path):
        from .imu.calibration import load_imu_calibration

        calib = load_imu_calibration(calib)
    g, a = calib.apply(gyr, acc)
    return np.asarray(g, float), np.asarray(a, float), {"applied": True}


# ---- vision ------------------------------------------------------------------------------------------


def _track(session, progress):
    try:
        from .vision import track_session
    except ImportError as exc:
        log.warning("vision package unavailable (%s): IMU only", exc)
        return []
    return track_session(session, progress=progress)


def _frames_with_obs(session, observations):
    """(stamp, obs|None) for every frame: frames the tracker gave nothing for count as lost."""
    if observations and isinstance(observations[0], tuple):
        return list(observations)
    by_t = {round(float(o.t), 6): o for o in observations}
    ft = session.frame_t
    if len(ft) == 0:
        return [(o.t, o) for o in observations]
    return [(float(tf), by_t.get(round(float(tf), 6))) for tf in ft]


def _vision_only(session, observations):
    pairs = _frames_with_obs(session, observations)
    n = len(pairs)
    tf = np.array([p[0] for p in pairs]) if n else np.zeros(0)
    q = np.full((n, 4), np.nan)
    tip = np.full((n, 3), np.nan)
    ok = np.zeros(n, bool)
    cam = session.camera
    Lt = float(session.rig.torch_length_m)
    for i, (_, ob) in enumerate(pairs):
        if ob is None or not ob.is_good:
            continue
        if ob.pose_WT is not None:
            T = np.asarray(ob.pose_WT, float)
            q[i] = quat.from_matrix(T[:3, :3])
            tip[i] = T[:3, 3]
            ok[i] = True
        elif ob.tip_W is not None and cam is not None and cam.T_WC is not None:
            ray, c0 = cam.ray_world(np.asarray(ob.tail_uv, float)[None])
            if abs(ray[0, 1]) < 1e-9:
                continue
            tail = c0 + (-c0[1] / ray[0, 1]) * ray[0]
            a = np.asarray(ob.tip_W, float) - tail
            if np.linalg.norm(a) < 0.2 * Lt:
                continue
            a /= np.linalg.norm(a)
            tau, om = np.arcsin(np.clip(a[0], -1, 1)), np.arctan2(-a[2], -a[1])
            q[i] = wq.torch_from_angles(tau, om)
            tip[i] = ob.tip_W
            ok[i] = True
    df = _table(session, tf, q, tip, ok, np.zeros(n, bool), FusionSettings(), extra={})
    return df, {"frame_t": tf}


# ---- the estimates table --------------------------------------------------------------------------


def _causal_mean(t, x, window_s):
    """Mean of x over (t − window_s, t] at every sample (NaN-aware), by prefix sums."""
    ok = np.isfinite(x)
    cs = np.concatenate([[0.0], np.cumsum(np.where(ok, x, 0.0))])
    cn = np.concatenate([[0], np.cumsum(ok)])
    lo = np.searchsorted(t, t - window_s, side="right")
    hi = np.arange(1, len(t) + 1)
    n = cn[hi] - cn[lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, (cs[hi] - cs[lo]) / np.maximum(n, 1), np.nan)


def _table(session, t, q, tip, vision_ok, imu_ok, settings, extra, vel=None) -> pd.DataFrame:
    t = np.asarray(t, float)
    q = np.asarray(q, float)
    tip = np.asarray(tip, float)
    t_ns = np.asarray(np.round(t * 1e9), dtype=np.int64) + int(session.t0_ns)
    travel = np.degrees(wq.travel_angle(q))
    work = np.degrees(wq.work_angle(q))
    ctwd = wq.ctwd(q, tip) * 1000.0
    have_tip = np.isfinite(tip).all(axis=1)
    speed = np.full(len(t), np.nan)
    win = min(settings.speed_window_s, 0.5)
    if vel is not None and have_tip.any():
        # the filter's tip velocity (IMU rate), averaged over a causal window <= 0.5 s
        speed = _causal_mean(t, vel[:, 0], win) * 1000.0
        speed[~have_tip] = np.nan
    elif have_tip.sum() >= 2:
        speed = wq.travel_speed(t, np.where(have_tip, tip[:, 0], np.nan), window_s=win) * 1000.0
        speed[~have_tip] = np.nan
    aim = tip[:, 1] * 1000.0
    marker = session.rig.vision_mode == "marker"
    if not marker:
        aim = np.full(len(t), np.nan)  # silhouette: the side view does not see p_y
    cols = {
        "t_ns": t_ns,
        "q_w": q[:, 0],
        "q_x": q[:, 1],
        "q_y": q[:, 2],
        "q_z": q[:, 3],
        "tip_x_mm": tip[:, 0] * 1000.0,
        "tip_y_mm": tip[:, 1] * 1000.0,
        "tip_z_mm": tip[:, 2] * 1000.0,
        "work_angle_deg": work,
        "travel_angle_deg": travel,
        "travel_speed_mm_s": speed,
        "ctwd_mm": ctwd,
        "aim_mm": aim,
        "vision_ok": np.asarray(vision_ok, bool).astype(np.int8),
        "imu_ok": np.asarray(imu_ok, bool).astype(np.int8),
    }
    cols.update(extra)
    return pd.DataFrame(cols)


# ---- live -----------------------------------------------------------------------------------------------


class LiveProcessor:
    """The batch estimator, one sample at a time, for the live dashboard.

    ``push_imu(t, gyr, acc) -> dict`` (latest estimate row: the estimates.csv columns
    plus the flags), ``push_frame(t, image) -> Observation | None``, ``latest()``,
    ``get_state()`` / ``set_state()``.  Frames arrive late (their stamps are later than
    the capture): a frame is applied at its capture time stamp − τ by restoring the
    saved state of the IMU sample just before it and replaying the IMU samples since
    (exactly what the batch loop does in time order).  τ is estimated from the data
    (:func:`weldsense.fusion.time_offset.estimate_time_offset`) once enough frames
    have been seen, and re-estimated every ``offset_every_s``.
    """

    def __init__(self, camera, rig, imu_sensor, sensors=("imu", "vision"), settings=None, t0_ns=0, time_offset_s=None, offset_every_s=10.0):
        self.settings = settings or FusionSettings()
        self.camera = camera
        self.rig = rig
        self.sensors = tuple(sensors)
        self.use_vision = "vision" in self.sensors and camera is not None
        T = getattr(imu_sensor, "T_BS", None) if imu_sensor is not None else None
        Lt = float(getattr(rig, "torch_length_m", 0.2))
        if T is not None:
            T = np.asarray(T, float)
            R_TS, t_TS = T[:3, :3], T[:3, 3]
        else:
            R_TS, t_TS = np.eye(3), np.array([0.0, 0.0, -Lt])
        self.marker = self.use_vision and getattr(rig, "vision_mode", "silhouette") == "marker"
        geo = Geometry(R_TS=R_TS, t_TS=t_TS, torch_length_m=Lt, camera=camera, marker=self.marker)
        self.estimator = FusionEstimator(self.settings, geo, use_vision=self.use_vision)
        self.t0_ns = int(t0_ns)
        self.tracker = None
        if self.use_vision:
            from .vision import TorchTracker

            self.tracker = TorchTracker(camera, mode="marker" if self.marker else "silhouette", rig=rig)
        self.fixed_offset = time_offset_s
        self.time_offset_s = 0.0 if time_offset_s is None else float(time_offset_s)
        self.offset_every_s = offset_every_s
        self._t_offset_done = -np.inf
        self._hist = deque()  # (t, gyr, acc, state after the sample)
        self._imu_log_t: deque = deque(maxlen=200_000)
        self._imu_log_g: deque = deque(maxlen=200_000)
        self._obs_log: deque = deque(maxlen=3000)
        self._speed_buf: deque = deque()
        self._latest: dict = {}
        self._pending: list = []  # (capture time, obs) not yet reached by the IMU

    # -- samples ---------------------------------------------------------------------------------
    def push_imu(self, t, gyr, acc) -> dict:
        t = float(t)
        # frames captured after the previous sample and before this one (batch order)
        while self._pending and self._pending[0][0] < t:
            tc, obs = self._pending.pop(0)
            self.estimator.update_vision(obs, tc)
        row = self.estimator.update_imu(t, gyr, acc)
        self._hist.append((t, np.asarray(gyr, float).copy(), np.asarray(acc, float).copy(), self.estimator.get_state()))
        horizon = self.settings.max_time_offset_s + 0.1
        while self._hist and self._hist[0][0] < t - horizon:
            self._hist.popleft()
        if self.use_vision and self.fixed_offset is None:
            self._imu_log_t.append(t)
            self._imu_log_g.append(np.asarray(gyr, float).copy())
        self._latest = self._row_dict(t, row)
        return dict(self._latest)

    def push_frame(self, t, image):
        if self.tracker is None:
            return None
        obs = self.tracker.update(image, float(t))
        self.push_observation(float(t), obs)
        return obs

    def push_observation(self, t, obs) -> None:
        """A frame's observation (or None) with its stamp t: applied at t − τ, replaying the IMU since."""
        if self.fixed_offset is None:
            self._obs_log.append((t, obs))
            self._maybe_estimate_offset(t)
        tc = t - self.time_offset_s
        hist = self._hist
        if not hist or tc >= hist[-1][0]:
            # captured after the newest IMU sample: apply it when the IMU passes tc
            self._pending.append((tc, obs))
            self._pending.sort(key=lambda x: x[0])
            return
        # the last sample at or before tc
        idx = None
        for i in range(len(hist) - 1, -1, -1):
            if hist[i][0] <= tc:
                idx = i
                break
        if idx is None:
            return  # older than the buffer: drop
        self.estimator.set_state(hist[idx][3])
        self.estimator.update_vision(obs, tc)
        replay = [hist[j] for j in range(idx + 1, len(hist))]
        for _ in range(len(hist) - idx - 1):
            hist.pop()
        row = None
        for ti, g, a, _ in replay:
            row = self.estimator.update_imu(ti, g, a)
            hist.append((ti, g, a, self.estimator.get_state()))
        if row is not None:
            self._latest = self._row_dict(replay[-1][0], row)

    def _maybe_estimate_offset(self, t):
        if t - self._t_offset_done < self.offset_every_s or len(self._obs_log) < 150:
            return
        from .fusion.time_offset import estimate_time_offset

        ti = np.array(self._imu_log_t)
        g = np.array(self._imu_log_g)
        to = estimate_time_offset(ti, g, list(self._obs_log), max_offset_s=self.settings.max_time_offset_s)
        self._t_offset_done = t
        if to.quality > 0.05:
            self.time_offset_s = to.offset_s

    def latest(self) -> dict:
        return dict(self._latest)

    def _row_dict(self, t, row) -> dict:
        q = row[L.R_Q : L.R_Q + 4]
        tip = row[L.R_TIP : L.R_TIP + 3] if self.use_vision else np.full(3, np.nan)
        flags = Flags.from_bits(int(row[L.R_FLAGS]))
        win = min(self.settings.speed_window_s, 0.5)
        vx = float(row[L.R_VTIP])
        if np.isfinite(vx) and np.isfinite(tip[0]):
            self._speed_buf.append((t, vx))
        while self._speed_buf and self._speed_buf[0][0] <= t - win:
            self._speed_buf.popleft()
        speed = float(np.mean([x[1] for x in self._speed_buf]) * 1000.0) if self._speed_buf and np.isfinite(tip[0]) else float("nan")
        ctwd = float(wq.ctwd(q, tip) * 1000.0)
        d = {
            "t_ns": int(round(t * 1e9)) + self.t0_ns,
            "q_w": float(q[0]),
            "q_x": float(q[1]),
            "q_y": float(q[2]),
            "q_z": float(q[3]),
            "tip_x_mm": float(tip[0] * 1000),
            "tip_y_mm": float(tip[1] * 1000),
            "tip_z_mm": float(tip[2] * 1000),
            "work_angle_deg": float(np.degrees(wq.work_angle(q))),
            "travel_angle_deg": float(np.degrees(wq.travel_angle(q))),
            "travel_speed_mm_s": speed,
            "ctwd_mm": ctwd,
            "aim_mm": float(tip[1] * 1000) if self.marker else float("nan"),
            "vision_ok": int(flags.vision_ok and self.use_vision),
            "imu_ok": int(flags.imu_ok),
        }
        d.update({k: bool(v) for k, v in flags.__dict__.items() if k not in ("vision_ok", "imu_ok")})
        d["time_offset_s"] = self.time_offset_s
        return d

    def get_state(self) -> dict:
        return {"filter": self.estimator.get_state(), "time_offset_s": self.time_offset_s, "hist": list(self._hist), "pending": list(self._pending)}

    def set_state(self, state: dict) -> None:
        self.estimator.set_state(state["filter"])
        self.time_offset_s = float(state["time_offset_s"])
        self._hist = deque(state.get("hist", []))
        self._pending = list(state.get("pending", []))


__all__ = ["process", "Result", "LiveProcessor", "COLUMNS", "observation_row"]
