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
* ``("vision",)`` — camera only, one row per frame: marker poses as they are, except
  those whose corners do not tell them from their mirror image (the tracker's
  ``pose_decided_by_corners``; a far, small marker), which are left out;
  silhouette: the torch assumed in the side plane (tail ray ∩ plane y = 0, the
  thesis's 2-D view), NaN where vision is lost.
* ``method="thesis"`` — the thesis's own pipeline (:mod:`weldsense.fusion.thesis`):
  sweep-line angle, switching RLS, gyro integration, no Kalman filter.

``LiveProcessor`` runs the same per-sample estimator for the live dashboard.
"""

from __future__ import annotations

import json
import logging
import math
from collections import deque
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pandas as pd

from .errors import ConfigError, SessionError
from .fusion import layout as L
from .fusion.estimator import FusionEstimator, Geometry, observation_row, observations_to_rows
from .fusion.settings import FLAG_NAMES, FusionSettings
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

    def write(self, out_dir, history=None) -> Path:
        """estimates.csv, summary.json (and report.html if the report package is there).

        ``history``: where the report finds the welder's previous passes (a db path; None:
        the default database, if it exists; False: no comparison)."""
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
                write_report(out, history=history)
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
        body_end_to_tip_m=getattr(session.rig, "body_end_to_tip_m", None),
    )


def _given_mounting(session):
    T = session.imu_sensor.T_BS if session.imu_sensor is not None else None
    if T is None:
        return None
    T = np.asarray(T, float)
    return T[:3, :3].copy(), T[:3, 3].copy()


def check_mounting(t, gyr, acc, frames, time_offset, R_TS, camera, torch_length_m, settings) -> dict:
    """The given mounting R_TS against the one the motion gives (settings.mounting_check_deg):
    the angle between the torch axis in S of each, u_S = R_TSᵀ e_z, and in marker mode (where
    the roll about the axis is observable too) the angle of R_TS,givenᵀ R_TS,estimated.
    ``agrees`` False above the bound; ``error`` where the fit failed (a check never stops the
    processing).  No I/O: ``process`` and ``LiveProcessor`` log the warning."""
    from .fusion.mounting import estimate_mounting

    try:
        m = estimate_mounting(t, gyr, acc, frames, time_offset, camera, float(torch_length_m),
                              interval_mean=bool(settings.gyro_interval_mean))
    except (ValueError, np.linalg.LinAlgError, FloatingPointError) as exc:
        return {"estimated": False, "error": str(exc)}
    if m is None:
        return {"estimated": False}
    e_z = np.array([0.0, 0.0, 1.0])
    axis = float(np.degrees(np.arccos(np.clip((R_TS.T @ e_z) @ (m.R_TS.T @ e_z), -1.0, 1.0))))
    full = m.rotation_observable
    rot = float(np.degrees(np.linalg.norm(quat.to_rotvec(quat.from_matrix(R_TS.T @ m.R_TS))))) if full else None
    worst = rot if full else axis
    sigma = float(np.degrees(m.sigma_rad)) if np.isfinite(m.sigma_rad) else None
    # beyond the bound and beyond three of the fit's own std (a far marker's poses put the fit
    # 1–10° off the true mounting, within 0.2–0.8 σ; a fillet's silhouette 1.3–17°, within 2.4 σ)
    allowed = max(settings.mounting_check_deg, 3.0 * sigma if sigma is not None else 0.0)
    return {"estimated": True, "method": m.method, "axis_disagreement_deg": axis, "rotation_disagreement_deg": rot,
            "estimate_sigma_deg": sigma, "allowed_deg": allowed, "residual_rad": float(m.residual_rad), "frames": int(m.n),
            "agrees": bool(worst <= allowed)}


def _check_worst(check: dict) -> tuple[bool, float]:
    """(whole rotation compared, its disagreement in deg): the rotation's where the fit gives it,
    else the torch axis's."""
    full = check.get("rotation_disagreement_deg") is not None
    return full, float(check["rotation_disagreement_deg"] if full else check["axis_disagreement_deg"])


def mounting_check_message(check: dict) -> str | None:
    """The warning a mounting check calls for (None when it agrees or did not fit)."""
    if check.get("error"):
        return f"the mounting check could not fit the motion: {check['error']}"
    if not check.get("estimated") or check.get("agrees", True):
        return None
    full, worst = _check_worst(check)
    what = "the torch's rotation" if full else "the torch axis"
    return (f"imu0/sensor.yaml's T_BS puts {what} {worst:.1f}° from where the pass's motion puts it ({check['method']}; the check allows "
            f"{check['allowed_deg']:.1f}°); the fused angles carry a mounting error through gravity: check T_BS"
            + (" and weld.yaml's vision.marker.T_TM" if full else ""))


def _mounting_check(session, t, gyr, acc, frames, time_offset, R_TS, settings) -> dict:
    out = check_mounting(t, gyr, acc, frames, time_offset, R_TS, session.camera, session.rig.torch_length_m, settings)
    msg = mounting_check_message(out)
    if msg:
        log.warning("%s: %s", session.path, msg)
    return out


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
    if use_vision:
        summary["vision_quality"] = _vision_quality(session, observations)
    summary["imu_calibration"] = calib_info or {"applied": False}
    summary["vision_mode"] = ("marker" if marker else "silhouette") if use_vision else None
    if use_vision:
        view = _camera_view(session, marker)
        if view is not None:
            summary["camera_view"] = view

    if sensors == ("vision",):
        df, diag, undecided = _vision_only(session, observations)
        diagnostics.update(diag)
        if marker:
            summary["marker_undecided_frames"] = undecided
        summary.update(_summary_common(session, df, t))
        summary["time_offset_s"] = None
        return _finish(session, df, summary, diagnostics)

    # time offset (camera stamps are late) -------------------------------------------------
    from .fusion.time_offset import estimate_time_offset

    time_offset = 0.0
    if use_vision:
        to = estimate_time_offset(t, gyr, _frames_with_obs(session, observations), max_offset_s=settings.max_time_offset_s,
                                  interval_mean=bool(settings.gyro_interval_mean))
        time_offset = to.offset_s
        diagnostics["time_offset_curve"] = to.cost_curve
        summary["time_offset_quality"] = to.quality
        summary["time_offset_ambiguous"] = to.ambiguous
        summary["time_offset_crosscorr_std_s"] = to.std_s if math.isfinite(to.std_s) else None
    # mounting -----------------------------------------------------------------------------------
    given = _given_mounting(session)
    L_torch = float(session.rig.torch_length_m)
    if given is not None:
        R_TS, t_TS = given
        mounting = {"source": "imu0/sensor.yaml T_BS", "estimated": False}
    else:
        from .fusion.mounting import estimate_mounting

        m = (estimate_mounting(t, gyr, acc, _frames_with_obs(session, observations), time_offset, session.camera, L_torch,
                               interval_mean=bool(settings.gyro_interval_mean)) if use_vision else None)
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
        frames = _frames_with_obs(session, observations)
        summary["time_offset_crosscorr_s"] = time_offset
        cc_offset = time_offset
        time_offset = _choose_time_offset(settings, _geometry(session, R_TS, t_TS, marker), t, gyr, acc, frames, to, cc_offset, summary, diagnostics)
        if given is not None and settings.mounting_check_deg > 0:
            mounting["check"] = _mounting_check(session, t, gyr, acc, frames, time_offset, R_TS, settings)
        if mounting["estimated"]:  # once more with the refined offset, then the offset with that mounting
            from .fusion.mounting import estimate_mounting

            m = estimate_mounting(t, gyr, acc, frames, time_offset, session.camera, L_torch,
                                  interval_mean=bool(settings.gyro_interval_mean))
            if m is not None:
                R_TS = m.R_TS
                mounting.update(residual_rad=m.residual_rad, q_TS=quat.from_matrix(R_TS).tolist(), R_TS=R_TS.tolist())
                time_offset = _choose_time_offset(settings, _geometry(session, R_TS, t_TS, marker), t, gyr, acc, frames, to, cc_offset, summary, diagnostics)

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
        q_out, bias_S = fo.q_WT, fo.gyro_bias_S
        if use_vision and settings.smooth_orientation and rows is not None and len(rows):
            q_out, bias_S = _smoothed_orientation(est, t, gyr, acc, rows, fo, stride, summary, diagnostics)
        tip = fo.tip_W if use_vision else np.full_like(fo.tip_W, np.nan)
        vel = fo.vel_W if use_vision else None
        rigid_offline = None
        if use_vision and settings.tip_smooth:
            if not marker and rows is not None and len(rows):
                rigid_offline = _rigid_tips_with_the_whole_pass(est, fo, rows, q_out)
                summary["rigid_tip_replaced"] = rigid_offline[0]
            tip, vel, n_smoothed = _smoothed_tip(fo, settings, marker)
            summary["tip_smoothed_fraction"] = n_smoothed
        vision_ok = fo.flag("vision_ok") if use_vision else np.zeros(len(fo.t), bool)
        extra = {name: fo.flag(name).astype(np.int8) for name in FLAG_NAMES if name not in ("vision_ok", "imu_ok")}
        extra["p_vision_good"] = fo.p_vision_good
        extra["p_imu_good"] = fo.p_imu_good
        for i, ax in enumerate("xyz"):
            extra[f"gyro_bias_{ax}_rad_s"] = bias_S[:, i]
        df = _table(session, fo.t, q_out, tip, vision_ok, fo.flag("imu_ok"), settings, extra, vel=vel)
        diagnostics.update(
            t=fo.t,
            gyro_bias_S=bias_S,
            gyro_bias_rate_S=fo.gyro_bias_rate_S,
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
            frame_rigid_tip=fo.frame_diag[:, L.D_RIGID],
            frame_marker_branch=fo.frame_diag[:, L.D_BRANCH],
        )
        if use_vision and not marker:
            summary["rigid_tip"] = _rigid_tip_summary(session, est, fo, rigid_offline)
        if use_vision and marker:
            # ambiguous marker frames the filter's prediction told apart (D_BRANCH 0 or 1), or not (−1)
            br = fo.frame_diag[:, L.D_BRANCH]
            summary["marker_ambiguous_frames"] = int(np.isfinite(br).sum())
            summary["marker_ambiguous_resolved"] = int((br >= 0).sum())
            summary["marker_ambiguous_other_solution"] = int((br == 1).sum())
        summary["gyro_bias_rad_s"] = bias_S[-1].tolist()
        summary["gyro_bias_deg_s"] = np.degrees(bias_S[-1]).tolist()
        summary["vision_frames_used"] = fo.n_vision_used
        summary["vision_frames"] = int(session.n_frames) if use_vision else 0
    summary["time_offset_s"] = time_offset if use_vision else None
    summary.update(_summary_common(session, df, t))
    return _finish(session, df, summary, diagnostics)


def _choose_time_offset(settings, geo, t, gyr, acc, frames, to, cc_offset, summary, diagnostics) -> float:
    """The camera–IMU offset: the filter-innovation search where the filter used most frames,
    else the cross-correlation's ``cc_offset`` when it is clear, else what is left; the
    choice and its confidence go into ``summary``."""
    from .fusion.time_offset import choose_time_offset, refine_time_offset_filter

    # frames arrive late, never early: τ ∈ [0, max_time_offset_s]
    tau, curve = refine_time_offset_filter(
        lambda: FusionEstimator(replace(settings, marker_resolve_ambiguity=0.0), geo, use_vision=True), t, gyr, acc, frames,
        0.0, settings.max_time_offset_s,
    )
    diagnostics["time_offset_filter_curve"] = curve
    # the filter curve is trusted when the filter used most frames near its optimum;
    # with vision mostly lost its innovations are recovery transients, not timing
    used = float(curve[int(np.nanargmin(curve[:, 1])), 2]) if tau is not None else 0.0
    summary["time_offset_filter_used_fraction"] = used
    tau, method, confident = choose_time_offset(tau, used, cc_offset, summary.get("time_offset_quality", 0.0), to.ambiguous,
                                                to.std_s, confident_std_s=settings.time_offset_confident_std_s)
    summary["time_offset_method"] = method
    summary["time_offset_confident"] = confident
    return 0.0 if tau is None else tau  # None: no information in the data, say so rather than guess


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
    from .imu.calibration import as_imu_calibration

    calib = as_imu_calibration(calib)
    g, a = calib.apply(gyr, acc)
    info = {"applied": True}
    for key in ("positions", "model", "residual_rms_m_s2", "rest_s"):  # what calibrate-imu saw
        if key in (calib.info or {}):
            info[key] = calib.info[key]
    return np.asarray(g, float), np.asarray(a, float), info


# ---- vision ------------------------------------------------------------------------------------------


def _camera_view(session, marker) -> dict | None:
    """How the camera sees the seam (``vision.plane.view_geometry``), with its advice in
    silhouette mode (a marker's pose measures the tip's depth: the side plane is not used);
    the advice is logged."""
    from .vision.plane import view_geometry

    camera = session.camera
    view = view_geometry(camera) if camera is not None and camera.T_WC is not None else None
    if view is None:
        return None
    out = view.summary(marker)
    if out["advice"]:
        log.warning("%s: %s", session.path, out["advice"])
    return out


def _vision_quality(session, observations) -> dict:
    """The tracker's frames found / good / flagged (``vision.offline.frame_quality``); its
    warning, when vision barely follows the torch, is logged."""
    from .vision.offline import frame_quality
    from .vision.silhouette import torch_size_px

    silhouette = (getattr(session.rig, "vision_mode", "silhouette") or "silhouette") == "silhouette"
    expected = torch_size_px(session.camera, session.rig)[2] if silhouette else None
    q = frame_quality(observations, session.n_frames, expected)
    if q["warning"]:
        log.warning("%s", q["warning"])
    return q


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
    undecided = 0
    for i, (_, ob) in enumerate(pairs):
        if ob is None or not ob.is_good:
            continue
        if ob.pose_WT is not None:
            if not (ob.diagnostics or {}).get("pose_decided_by_corners", True):
                # its mirror image fits within the corners' noise: a camera alone cannot say which
                undecided += 1
                continue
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
    return df, {"frame_t": tf}, undecided


# ---- the estimates table --------------------------------------------------------------------------


def _smoothed_orientation(est, t, gyr, acc, rows, fo, stride, summary, diagnostics):
    """Offline only: the two-filter smoother's orientation and gyro bias (in S) at every output
    row (:mod:`weldsense.fusion.two_filter`); the causal filter's bias stays in the diagnostics."""
    from .fusion.two_filter import smooth_orientation

    # (in place: the rows' orientation and bias become the smoothed ones, fo.q_WT is a view of
    # them; the causal bias is kept apart, fo.gyro_bias_S being its own copy)
    sm = smooth_orientation(lambda: FusionEstimator(est.settings, est.geometry, use_vision=True), t, gyr, acc, rows,
                            fo.rows, est.get_state(), stride, bool(est.settings.gyro_interval_mean), in_place=True,
                            fwd_diag=fo.frame_diag)
    summary["orientation_smoothed_fraction"] = float(np.mean(sm.source == 2)) if len(sm.source) else 0.0
    diagnostics["gyro_bias_S_causal"] = fo.gyro_bias_S
    return sm.q_WT, sm.gyro_bias_T @ est.R_ST.T


def _rigid_tips_with_the_whole_pass(est, fo, rows, q_WT) -> int:
    """Offline only: the placed tips the filter accepted, placed again on the rigid torch with
    the distance learned over the whole pass (:func:`weldsense.fusion.kernels.rigid_replace_batch`)
    along the axis of ``q_WT`` (the output rows' orientation), before the smoother reads them
    (``fo.frame_diag`` is updated in place; live, which runs its own causal filter, never
    sees this).  Returns (frames placed, the distance used in m or NaN, whether it came from
    placed tips alone)."""
    from .fusion.kernels import rigid_replace_batch

    if len(fo.t) == 0:
        return 0, float("nan"), False
    # the attitude and its tilt variance at each frame's capture time (the first output row at or after it)
    k = np.clip(np.searchsorted(fo.t, rows[:, L.O_T]), 0, len(fo.t) - 1)
    q = np.ascontiguousarray(q_WT[k])
    p_th = np.ascontiguousarray(np.maximum(fo.p_diag[k, 0], fo.p_diag[k, 1]))
    n, D, pooled = rigid_replace_batch(est.get_state(), est.c, np.ascontiguousarray(rows), q, p_th, fo.frame_diag)
    return int(n), float(D), bool(pooled)


def _rigid_tip_summary(session, est, fo, offline) -> dict:
    """summary.json ``rigid_tip``: the distance from the body's end to the tip learned from
    frames whose electrode was seen (None: never seen), the one weld.yaml states and whether
    it agreed with the sightings, how many tip measurements were placed, and offline
    (``offline`` = what :func:`_rigid_tips_with_the_whole_pass` returned, or None) the
    distance the whole pass was placed with and where it came from ("electrode", "stated",
    both, or "placements": neither, the distance every placed tip agrees on, whose error is
    theirs).  Says in the log what the user can do about a doubtful one."""
    from .fusion.kernels import rigid_sightings, rigid_statement_agrees
    from .vision.settings import process_of

    st = est.get_state()
    placed = fo.frame_diag[:, L.D_RIGID] == 1.0
    used = np.isfinite(fo.frame_diag[:, L.D_TIP_Z])
    stated = est.geometry.body_end_to_tip_m
    out = {
        "distance_mm": float(1000.0 * st[L.RIG + L.RD_SUM] / st[L.RIG + L.RD_W]) if st[L.RIG + L.RD_W] > 0 else None,
        "stated_distance_mm": float(1000.0 * stated) if stated is not None else None,
        "frames_placed": int(placed.sum()),
        "placed_fraction_of_tip_updates": float((placed & used).sum() / max(1, used.sum())),
    }
    agrees = int(rigid_statement_agrees(st, est.c))
    out["stated_distance_used"] = None if stated is None else agrees != 0
    if stated is None and process_of(session.rig) == "GMAW":
        log.warning("%s: GMAW seen by its silhouette: the contact tip is inside the nozzle, where no camera sees it, "
                    "so without weld.yaml's torch.body_end_to_tip_m (from the front of the dark insulator, where the "
                    "nozzle starts, to the contact tip: the nozzle's length less the tip's recess) the tip, CTWD and "
                    "travel speed are not output (NaN)", session.path)
    if agrees == 0:
        log.warning("%s: weld.yaml's torch.body_end_to_tip_m (%.1f mm) disagrees with the %.1f mm the electrode's "
                    "sightings give (by more than 3 σ): the sightings' distance is used",
                    session.path, 1000.0 * stated, out["distance_mm"])
    if offline is None:
        return out
    _, d_rigid, pooled = offline
    seen = bool(np.isfinite(rigid_sightings(st, est.c)[0]))
    src = None
    if np.isfinite(d_rigid):
        src = "placements" if pooled else " and ".join(
            x for x, on in (("electrode", seen), ("stated", bool(out["stated_distance_used"]))) if on)
    out["offline_distance_mm"] = float(1000.0 * d_rigid) if np.isfinite(d_rigid) else None
    out["offline_distance_from"] = src
    if src == "placements":
        log.warning("%s: the electrode was never seen; the tip height (CTWD) keeps the error of the tracker's "
                    "placements under the arc (a few mm). State torch.body_end_to_tip_m in weld.yaml: measured on the "
                    "torch, or summary.json rigid_tip.distance_mm of a pass that saw it", session.path)
    return out


def _maneuver(settings):
    """The tip smoother's maneuver test (window s, level, factors 2, 4, … up to the largest,
    the longest interval raised), None where it is off (``tip_smooth_maneuver_level`` 0)."""
    if not settings.tip_smooth_maneuver_level > 0:
        return None
    factors, f = [], 2.0
    while f <= settings.tip_smooth_maneuver_max_factor:
        factors.append(f)
        f *= 2.0
    return (settings.tip_smooth_maneuver_window_s, settings.tip_smooth_maneuver_level, tuple(factors),
            settings.tip_smooth_maneuver_max_interval_s)


def _smoothed_tip(fo, settings, marker=False):
    """The causal filter's tip and velocity, replaced by the fixed-interval smoother's
    (:mod:`weldsense.fusion.smoother`) wherever it has frames on both sides; returns
    (tip, vel, fraction of rows smoothed).  The travel's and the aim's acceleration density
    is the mode's (``tip_smooth_acc_noise`` or ``tip_smooth_acc_noise_marker``)."""
    from .fusion.smoother import smooth_tip

    q_travel = settings.tip_smooth_acc_noise_marker if marker else settings.tip_smooth_acc_noise
    d = fo.frame_diag
    pos_s, vel_s = smooth_tip(fo.frame_t, d[:, L.D_TIP_Z : L.D_TIP_Z + 3], d[:, L.D_TIP_R : L.D_TIP_R + 3], fo.t,
                              (q_travel, q_travel, settings.tip_smooth_acc_noise_z),
                              (settings.tip_smooth_max_gap_s, settings.tip_smooth_max_gap_s, settings.tip_smooth_max_gap_z_s),
                              settings.tip_init_vel_std,
                              maneuver=_maneuver(settings))
    have = np.isfinite(fo.tip_W)
    ok = np.isfinite(pos_s) & have
    tip = np.where(ok, pos_s, fo.tip_W)
    vel = np.where(ok, vel_s, fo.vel_W)
    frac = float(ok[:, 0].sum() / max(1, have[:, 0].sum()))
    return tip, vel, frac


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
        # the filter's tip velocity (IMU rate), smoothed as DESIGN §3 defines the speed
        vx = np.where(have_tip, vel[:, 0], np.nan)
        speed = wq.travel_speed_from_velocity(t, vx, win) * 1000.0
        speed[~have_tip] = np.nan
    elif have_tip.sum() >= 2:
        # camera rate: a slope once the window's tips span half of it (after a gap, two frames'
        # slope is their tips' error over 33 ms)
        speed = wq.travel_speed(t, np.where(have_tip, tip[:, 0], np.nan), window_s=win, min_span_s=0.5 * win) * 1000.0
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

    ``push_imu(t, gyr, acc) -> dict`` (the newest estimate row: the estimates.csv columns
    plus the flags, what the dashboard shows), ``push_frame(t, image) -> Observation |
    None``, ``push_observation(t, obs)``, ``latest()``, ``final_rows()`` / ``flush()``
    (the settled rows, below), ``get_state()`` / ``set_state()`` (a split run equals an
    unsplit one).

    Late frames.  A frame stamped t was captured at t − τ (τ: the camera–IMU offset),
    so it reaches us after the IMU samples up to t.  It is applied where the batch loop
    (:func:`weldsense.fusion.kernels.run_batch`) applies it — after the last IMU sample
    at or before t − τ — by going back to a *checkpoint* and replaying the IMU samples
    since, in one compiled loop (the batch loop on views of the log, :func:`_imu_replay`).  The checkpoint is the filter
    state right after the last frame applied; states are not copied per sample.  The IMU
    samples and the output rows live in preallocated, growing arrays.

    Settled rows.  Once a frame captured after sample k has been applied (or sample k
    is older than the frame horizon ``max_time_offset_s + 0.1`` s), no frame can change
    row k any more: ``final_rows()`` returns such rows, in order, each once.  They are
    what the batch loop computes with the same τ; the newest row (``push_imu``) lacks the
    frames still in flight (about τ ≈ 30 ms of data).

    τ.  Given (``time_offset_s``), or estimated from the data the way
    :func:`weldsense.pipeline.process` does: the cross-correlation
    (:func:`weldsense.fusion.time_offset.estimate_time_offset`) at ``offset_at_s`` seconds
    of data and then every ``offset_every_s``, each once every frame captured by then has
    been applied (so the result never depends on a tracking thread's timing); the pass's
    first ``settle_after_s`` of rows are settled only after the estimate at that time
    (they are recomputed with it); once ``refine_after_s`` (30 s, the
    segment the batch refines on) of data exist, also the filter-innovation search
    (:func:`weldsense.fusion.time_offset.refine_time_offset_filter`) on the same segment
    with the same choice rule as ``process``.  Without ``T_BS`` in imu0/sensor.yaml the
    mounting is estimated at the same times (:func:`weldsense.fusion.mounting.estimate_mounting`).
    When τ or the mounting changes the filter is re-run from the pass's start over the
    logged data (the batch loop: milliseconds), so the state continues as if that τ had
    been used from the start; rows already settled keep their values.
    """

    def __init__(self, camera, rig, imu_sensor, sensors=("imu", "vision"), settings=None, t0_ns=0, time_offset_s=None,
                 offset_every_s=60.0, offset_at_s=(1.5, 3.0, 4.5, 6.0, 8.0, 12.0, 16.0, 24.0), settle_after_s=3.0,
                 refine_after_s=30.0, restart_max_s=300.0, background=False, check_mounting_after_s=6.0):
        self.settings = settings or FusionSettings()
        self.camera = camera
        self.rig = rig
        self.sensors = tuple(sensors)
        self.use_vision = "vision" in self.sensors and camera is not None
        T = getattr(imu_sensor, "T_BS", None) if imu_sensor is not None else None
        self.Lt = float(getattr(rig, "torch_length_m", 0.2))
        self.body_end_to_tip_m = getattr(rig, "body_end_to_tip_m", None)
        if T is not None:
            T = np.asarray(T, float)
            self.R_TS, self.t_TS = T[:3, :3].copy(), T[:3, 3].copy()
            self.mounting_source = "imu0/sensor.yaml T_BS"
        else:
            self.R_TS, self.t_TS = np.eye(3), np.array([0.0, 0.0, -self.Lt])
            self.mounting_source = "assumed identity (no T_BS, not estimated yet)"
        self.mounting_given = T is not None
        # a given mounting is checked against the motion (check_mounting) with the τ estimates
        # from check_mounting_after_s seconds of data on, again each time the data has doubled
        self.mounting_check: dict | None = None
        self._check_at_s = float(check_mounting_after_s)
        self.marker = self.use_vision and getattr(rig, "vision_mode", "silhouette") == "marker"
        self.t0_ns = int(t0_ns)
        self.tracker = None
        if self.use_vision:
            from .vision import TorchTracker

            self.tracker = TorchTracker(camera, mode="marker" if self.marker else "silhouette", rig=rig)
        self.fixed_offset = time_offset_s
        self.time_offset_s = 0.0 if time_offset_s is None else float(time_offset_s)
        self.time_offset_method = "given" if time_offset_s is not None else "none yet (0)"
        self.offset_every_s = float(offset_every_s)
        self.offset_at_s = tuple(float(x) for x in offset_at_s)
        self.refine_after_s = float(refine_after_s)
        self.restart_max_s = float(restart_max_s)
        self.horizon_s = self.settings.max_time_offset_s + 0.1
        self._win = min(self.settings.speed_window_s, 0.5)
        self._build_estimator()
        self._d = np.empty(L.N_DIAG)
        # IMU log (all samples; the τ estimators and restarts read it) and output rows
        self.n = 0
        self._T = np.empty(4096)
        self._G = np.empty((4096, 3))
        self._A = np.empty((4096, 3))
        self._R = np.full((1024, L.N_ROW), np.nan)
        self._rbase = 0  # absolute index of _R[0]
        # frames: (stamp, obs) pairs and their observation rows at τ = 0
        self._frames: list = []
        self._orows = np.empty((256, L.N_OBS))
        self._pending: list = []  # (capture time, frame index) captured after the newest sample
        self._ck_s = self.s.copy()  # checkpoint: state after sample _ck_k and the last frame applied
        self._ck_k = -1
        self._final_next = 0  # next row to hand out as settled
        self._finals: list = []
        self._speed = _SpeedWindow(self._win)  # travel speed over the settled rows
        self._next_offset = self.offset_at_s[0] if self.offset_at_s else self.offset_every_s
        self._offset_i = 0
        self._due = None  # τ is re-estimated once every frame captured by this time is in
        # rows wait to be settled until this much data (and its τ) is in, when τ is estimated
        self._hold_s = float(settle_after_s) if (self.use_vision and time_offset_s is None) else None
        self._inflight: deque = deque()  # stamps of frames being tracked elsewhere
        self.background = bool(background)  # τ estimates on a worker thread
        self._pool = None
        self._est_job = None  # (future, sample index) of the estimate running there
        self._refined = None  # (τ or None, used fraction) of the filter search, once done
        self.n_dropped = 0  # frames older than the checkpoint (not applied)
        self.n_restarts = 0
        self._latest: dict = {}

    def _geometry(self, R_TS) -> Geometry:
        """The rig's geometry with the mounting rotation R_TS (given, or estimated from the motion)."""
        return Geometry(R_TS=R_TS, t_TS=self.t_TS, torch_length_m=self.Lt, camera=self.camera, marker=self.marker,
                        body_end_to_tip_m=self.body_end_to_tip_m)

    def _build_estimator(self) -> None:
        geo = self._geometry(self.R_TS)
        self.geometry = geo
        self.estimator = FusionEstimator(self.settings, geo, use_vision=self.use_vision)
        self.c = self.estimator.c
        self.s = self.estimator.s

    # -- samples ---------------------------------------------------------------------------------
    def push_imu(self, t, gyr, acc) -> dict:
        from .fusion.kernels import imu_step, vision_step

        t = float(t)
        n = self.n
        # frames captured after the previous sample and before this one (batch order)
        while self._pending and n > 0 and self._pending[0][0] < t:
            tc, i = self._pending.pop(0)
            o = self._orow(i, tc)
            vision_step(self.s, self.c, o, self._d)
            self._ck_s[:] = self.s
            self._ck_k = n - 1
        if n == len(self._T):
            self._grow_log()
        g0, g1, g2 = float(gyr[0]), float(gyr[1]), float(gyr[2])
        a0, a1, a2 = float(acc[0]), float(acc[1]), float(acc[2])
        self._T[n] = t
        G, A = self._G[n], self._A[n]
        G[0], G[1], G[2] = g0, g1, g2
        A[0], A[1], A[2] = a0, a1, a2
        if n - self._rbase >= len(self._R):
            self._compact_rows()
        row = self._R[n - self._rbase]
        imu_step(self.s, self.c, t, g0, g1, g2, a0, a1, a2, row)
        self.n = n + 1
        if n == 0 and self.use_vision and self.fixed_offset is None:
            self._due = t + self._next_offset
        if not self.use_vision:
            self._ck_k = n  # no frame can arrive: every row is settled at once
            self._ck_s = self.s
        elif t - self._T[self._ck_k + 1] > 2.0 * self.horizon_s:
            t_old = t - self.horizon_s
            if self._inflight:  # a frame being tracked may still land there
                t_old = min(t_old, self._inflight[0] - self.time_offset_s - self.horizon_s)
            self._advance_checkpoint(t_old)
        self._settle()
        self._latest = self._row_dict(self.n - 1)
        return dict(self._latest)

    def push_frame(self, t, image):
        if self.tracker is None:
            return None
        obs = self.tracker.update(image, float(t))
        self.push_observation(float(t), obs)
        return obs

    # tracking on another thread: expect(t); obs = track(t, image) there; push_observation(t, obs)
    # here, or cancel(t).  Rows are not settled past a frame still being tracked.
    def track(self, t, image):
        """The tracker alone (no estimator state is touched: safe on a tracking thread)."""
        return self.tracker.update(image, float(t)) if self.tracker is not None else None

    def expect(self, t) -> None:
        if self.use_vision:
            self._inflight.append(float(t))

    def cancel(self, t) -> None:
        try:
            self._inflight.remove(float(t))
        except ValueError:
            pass

    def push_observation(self, t, obs) -> None:
        """A frame's observation (or None) with its stamp t: applied at t − τ, replaying the IMU since."""
        from .fusion.estimator import observation_row

        if not self.use_vision:
            return
        t = float(t)
        if self._inflight:
            self.cancel(t)
        i = len(self._frames)
        self._frames.append((t, obs))
        if i == len(self._orows):
            self._orows = np.concatenate([self._orows, np.empty_like(self._orows)])
        self._orows[i] = observation_row(obs, t)
        tc = t - self.time_offset_s
        n = self.n
        if n == 0 or tc > self._T[n - 1]:
            # captured after the newest IMU sample: applied when the IMU passes tc
            insort(self._pending, (tc, i))
            return
        j = max(int(np.searchsorted(self._T[:n], tc, side="right")) - 1, 0)  # before the first sample: after it
        if j < self._ck_k:
            self.n_dropped += 1  # older than the last frame applied (τ grew) or than the horizon
            return
        self._apply_at(j, self._orow(i, tc))
        self._settle()
        self._latest = self._row_dict(self.n - 1)

    # -- replay ----------------------------------------------------------------------------------
    def _orow(self, i, tc):
        o = self._orows[i].copy()
        o[L.O_T] = tc
        return o

    def _apply_at(self, j, o) -> None:
        """Frame row o after sample j: from the checkpoint, replay to j, apply, replay to now."""
        from .fusion.kernels import vision_step

        s = self._ck_s.copy()
        rb = self._rbase
        _imu_replay(s, self.c, self._T, self._G, self._A, self._ck_k + 1, j + 1, self._R, rb)
        vision_step(s, self.c, o, self._d)
        self._ck_s = s.copy()
        self._ck_k = j
        _imu_replay(s, self.c, self._T, self._G, self._A, j + 1, self.n, self._R, rb)
        self.s = s
        self.estimator.s = s

    def _advance_checkpoint(self, t_old) -> None:
        """No frame for a while: move the checkpoint to the last sample at or before t_old."""
        j = int(np.searchsorted(self._T[: self.n], t_old, side="right")) - 1
        if j <= self._ck_k:
            return
        s = self._ck_s.copy()
        _imu_replay(s, self.c, self._T, self._G, self._A, self._ck_k + 1, j + 1, self._R, self._rbase)
        self._ck_s, self._ck_k = s, j

    def _grow_log(self) -> None:
        m = 2 * len(self._T)
        for name in ("_T", "_G", "_A"):
            old = getattr(self, name)
            new = np.empty((m,) + old.shape[1:])
            new[: len(old)] = old
            setattr(self, name, new)

    def _compact_rows(self) -> None:
        lo = min(self._final_next, self._ck_k + 1)
        keep = self.n - lo
        if keep > len(self._R) // 2:
            new = np.full((2 * len(self._R), L.N_ROW), np.nan)
        else:
            new = self._R
        new[:keep] = self._R[lo - self._rbase : self.n - self._rbase]
        self._R = new
        self._rbase = lo

    # -- settled rows ------------------------------------------------------------------------------
    def _settle(self, wait=False) -> None:
        # τ re-estimates due: run once every frame captured by then is in (the checkpoint is
        # past the due time), from exactly the data up to it; rows up to that time are
        # settled with the τ they had, the rows after it with the new one — whatever the
        # timing of a tracking thread or of the estimate's worker, so live equals offline
        while True:
            if self._est_job is not None:  # an estimate on the worker: rows after its sample wait
                fut, k_job = self._est_job
                if not (fut.done() or wait):
                    self._emit(min(self._ck_k, k_job) if self._hold_s is None else -1)
                    return
                self._est_job = None
                self._apply_estimate(fut.result())
            ck = self._ck_k
            if (self._hold_s is not None and ck >= 0 and self._T[ck] - self._T[0] >= self._hold_s
                    and (self._due is None or self._due > self._T[0] + self._hold_s)):
                self._hold_s = None  # the pass's first rows: the estimates up to the hold's end are in
            if self._due is not None and ck >= 0 and self._T[ck] > self._due:
                k = max(int(np.searchsorted(self._T[: ck + 1], self._due, side="right")) - 1, 0)
                if self._hold_s is None:
                    self._emit(k)
                self._estimate_offset(k)
                continue
            break
        if self._hold_s is None:
            self._emit(self._ck_k)

    def _emit(self, k1) -> None:
        while self._final_next <= k1:
            k = self._final_next
            self._finals.append(self._row_dict(k, final=True))
            self._final_next = k + 1

    def final_rows(self) -> list[dict]:
        """Rows no frame can change any more, in order, each handed out once."""
        out, self._finals = self._finals, []
        return out

    def flush(self) -> list[dict]:
        """End of the pass: every remaining row as it stands (no more frames will come)."""
        self._pending.clear()
        self._inflight.clear()
        self._settle(wait=True)  # an estimate still running: its result first
        self._ck_k = self.n - 1
        self._ck_s = self.s.copy()
        self._due = None
        self._hold_s = None
        self._settle()
        return self.final_rows()

    def latest(self) -> dict:
        return dict(self._latest)

    def _row_dict(self, k, final=False) -> dict:
        r = self._R[k - self._rbase]
        t = float(self._T[k])
        qw, qx, qy, qz = float(r[0]), float(r[1]), float(r[2]), float(r[3])
        if self.use_vision:
            px, py, pz = float(r[L.R_TIP]), float(r[L.R_TIP + 1]), float(r[L.R_TIP + 2])
        else:
            px = py = pz = math.nan
        # a = R_WT e_z (geometry.quantities.pointing), the torch's pointing direction in W
        ax = 2.0 * (qw * qy + qx * qz)
        ay = 2.0 * (qy * qz - qw * qx)
        az = 1.0 - 2.0 * (qx * qx + qy * qy)
        travel = math.degrees(math.asin(min(1.0, max(-1.0, ax))))  # asin(a_x)
        work = math.degrees(math.atan2(-az, -ay))  # atan2(b_z, b_y), b = −a
        ctwd = pz / -az * 1000.0 if -az > 1e-6 else math.nan  # p_z / (−a_z)
        # travel speed: the causal LS slope of the integrated tip velocity (as process,
        # geometry.quantities.travel_speed_from_velocity); NaN without a tip
        have_tip = math.isfinite(px) and math.isfinite(py) and math.isfinite(pz)
        vx = float(r[L.R_VTIP]) if have_tip else math.nan
        if final:
            speed = self._speed.push(t, vx) * 1000.0
        else:
            # the settled window plus the newer rows (all of the window's when none is settled:
            # the slope does not depend on where the integral starts)
            k0 = int(np.searchsorted(self._T[: k + 1], t - self._win, side="left"))
            fresh = k0 > self._final_next
            extra = []
            for kk in range(k0 if fresh else self._final_next, k + 1):
                rr = self._R[kk - self._rbase]
                if math.isfinite(rr[L.R_TIP]) and math.isfinite(rr[L.R_TIP + 1]) and math.isfinite(rr[L.R_TIP + 2]):
                    extra.append((float(self._T[kk]), float(rr[L.R_VTIP])))
            speed = self._speed.peek(t, extra, fresh) * 1000.0 if math.isfinite(vx) else math.nan
        bits = int(r[L.R_FLAGS])
        d = {
            "t_ns": int(round(t * 1e9)) + self.t0_ns,
            "q_w": qw, "q_x": qx, "q_y": qy, "q_z": qz,
            "tip_x_mm": px * 1000.0, "tip_y_mm": py * 1000.0, "tip_z_mm": pz * 1000.0,
            "work_angle_deg": work,
            "travel_angle_deg": travel,
            "travel_speed_mm_s": speed,
            "ctwd_mm": ctwd,
            "aim_mm": py * 1000.0 if self.marker else math.nan,
            "vision_ok": int(bool(bits >> _FLAG_BIT["vision_ok"] & 1) and self.use_vision),
            "imu_ok": int(bits >> _FLAG_BIT["imu_ok"] & 1),
        }  # fmt: skip
        for name, b in _FLAG_BIT.items():
            if name not in ("vision_ok", "imu_ok"):
                d[name] = bool(bits >> b & 1)
        d["time_offset_s"] = self.time_offset_s
        return d

    # -- τ and mounting from the data so far -------------------------------------------------------
    def _estimate_offset(self, k) -> None:
        """τ (and the mounting) from IMU samples 0..k and the frames captured by sample k.

        In the background (``background=True``) the estimate runs on a worker thread and
        rows after sample k wait to be settled until its result has been applied; either way
        the settled rows are the same.
        """
        n = k + 1
        span = float(self._T[k] - self._T[0])
        self._offset_i += 1
        self._next_offset = self.offset_at_s[self._offset_i] if self._offset_i < len(self.offset_at_s) else span + self.offset_every_s
        self._due = float(self._T[0]) + self._next_offset
        if span > self.restart_max_s:
            self._due = None  # τ from minutes of data: the last estimate of the pass
        t_k = float(self._T[k]) + self.time_offset_s
        check = self.mounting_given and self.settings.mounting_check_deg > 0 and span >= self._check_at_s
        if check:
            self._check_at_s = 2.0 * span
        args = (self._T[:n].copy(), self._G[:n].copy(), self._A[:n].copy(), [f for f in self._frames if f[0] <= t_k],
                self.time_offset_s, self.time_offset_method, self.R_TS, self.mounting_source, self._refined, check)
        if self.background:
            if self._pool is None:
                from concurrent.futures import ThreadPoolExecutor

                self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="live time offset")
            self._est_job = (self._pool.submit(self._offset_from, *args), k)
        else:
            self._apply_estimate(self._offset_from(*args))

    def _offset_from(self, t, gyr, acc, frames, tau, method, R_TS, mounting_source, refined, check=False):
        """The choice of ``process`` on the data given (touches no state: safe on a worker)."""
        from .fusion.time_offset import (
            choose_time_offset,
            estimate_time_offset,
            refine_time_offset_filter,
        )

        span = float(t[-1] - t[0])
        max_off = self.settings.max_time_offset_s
        to = estimate_time_offset(t, gyr, frames, max_offset_s=max_off, interval_mean=bool(self.settings.gyro_interval_mean))
        if not self.mounting_given:
            R_TS, mounting_source = self._mounting(t, gyr, acc, frames, to.offset_s) or (R_TS, mounting_source)
        cc_ok = to.quality >= 0.3
        if span >= self.refine_after_s and refined is None:
            geo = self._geometry(R_TS)
            tau_f, curve = refine_time_offset_filter(
                lambda: FusionEstimator(self.settings, geo, use_vision=True), t, gyr, acc, frames, 0.0, max_off,
                segment_s=self.refine_after_s,
            )
            used = float(curve[int(np.nanargmin(curve[:, 1])), 2]) if tau_f is not None else 0.0
            refined = (tau_f, used)
        if refined is not None:  # the choice of process()
            tau_c, method_c, _ = choose_time_offset(refined[0], refined[1], to.offset_s, to.quality, to.ambiguous, to.std_s,
                                                    confident_std_s=self.settings.time_offset_confident_std_s)
            if tau_c is not None:
                tau, method = tau_c, method_c
        elif cc_ok:  # before the filter search's segment is complete: the cross-correlation
            tau, method = to.offset_s, "cross-correlation"
        if not self.mounting_given and abs(tau - to.offset_s) > 1e-9:
            R_TS, mounting_source = self._mounting(t, gyr, acc, frames, tau) or (R_TS, mounting_source)
        checked = check_mounting(t, gyr, acc, frames, tau, R_TS, self.camera, self.Lt, self.settings) if check else None
        return tau, method, R_TS, mounting_source, refined, checked

    def _apply_estimate(self, result) -> None:
        tau, method, R_TS, mounting_source, refined, checked = result
        self.time_offset_method, self.mounting_source, self._refined = method, mounting_source, refined
        if checked is not None:
            was = self.mounting_check
            self.mounting_check = checked
            msg = mounting_check_message(checked)
            if msg and (was is None or mounting_check_message(was) is None):  # once, as it starts to disagree
                log.warning("live: %s", msg)
        if tau != self.time_offset_s or not np.array_equal(R_TS, self.R_TS):
            self._restart(tau, R_TS)

    def mounting_check_status(self) -> dict | None:
        """For the dashboard: {"agrees", "message"} once a given mounting was checked, else None;
        ``agrees`` None where the check's fit failed (its error in the message)."""
        c = self.mounting_check
        if c is None or not (c.get("estimated") or c.get("error")):
            return None
        msg = mounting_check_message(c)
        if c.get("error"):
            return {"agrees": None, "message": msg}
        if msg is None:
            msg = f"T_BS within {_check_worst(c)[1]:.1f}° of the motion's estimate (allowed {c['allowed_deg']:.1f}°)"
        return {"agrees": bool(c.get("agrees", False)), "message": msg}

    def _mounting(self, t, gyr, acc, frames, tau):
        from .fusion.mounting import estimate_mounting

        m = estimate_mounting(t, gyr, acc, frames, tau, self.camera, self.Lt, interval_mean=bool(self.settings.gyro_interval_mean))
        if m is None:
            return None
        return np.asarray(m.R_TS, float), m.method

    def _restart(self, tau, R_TS) -> None:
        """New τ or mounting: re-run the filter from the start over the logged data (run_batch)."""
        from .fusion.kernels import run_batch

        n = self.n
        span = float(self._T[n - 1] - self._T[0]) if n else 0.0
        old_R = self.R_TS
        self.time_offset_s = float(tau)
        self.R_TS = R_TS
        if span > self.restart_max_s:
            # a long pass: only frames from now on use the new τ (the state is not recomputed)
            if not np.array_equal(old_R, R_TS):
                s = self.s
                self._build_estimator()
                self.s[:] = s
            self._pending = sorted((self._frames[i][0] - tau, i) for _, i in self._pending)
            return
        self.n_restarts += 1
        if not np.array_equal(old_R, R_TS):
            self._build_estimator()
        t_last = self._T[n - 1]
        nf = len(self._frames)
        tcs = np.array([f[0] for f in self._frames]) - tau
        applied = np.flatnonzero(tcs <= t_last)
        self._pending = sorted((float(tcs[i]), int(i)) for i in np.flatnonzero(tcs > t_last))
        from .fusion.estimator import new_state

        s = new_state()
        T, G, A = self._T[:n], self._G[:n], self._A[:n]
        if len(applied):
            obs = self._orows[:nf][applied].copy()
            obs[:, L.O_T] = tcs[applied]
            obs = obs[np.argsort(obs[:, L.O_T], kind="stable")]
            j = max(int(np.searchsorted(T, obs[-1, L.O_T], side="right")) - 1, 0)
        else:
            obs = np.zeros((0, L.N_OBS))
            j = -1
        out = np.full((n, L.N_ROW), np.nan)
        if j >= 0:
            run_batch(s, self.c, np.ascontiguousarray(T[: j + 1]), np.ascontiguousarray(G[: j + 1]),
                      np.ascontiguousarray(A[: j + 1]), obs, 1, out, np.full((len(obs), L.N_DIAG), np.nan))
        self._ck_s, self._ck_k = s.copy(), j
        # rows from the first not yet settled on: the recomputed ones
        lo = min(self._final_next, j + 1)
        R = np.full((max(2 * (n - lo), 1024), L.N_ROW), np.nan)
        R[: max(0, j + 1 - lo)] = out[lo : j + 1]
        self._R, self._rbase = R, lo
        _imu_replay(s, self.c, self._T, self._G, self._A, j + 1, n, self._R, lo)
        self.s = s
        self.estimator.s = s

    # -- state -------------------------------------------------------------------------------------
    _STATE_KEYS = ("n", "_T", "_G", "_A", "_R", "_rbase", "_frames", "_orows", "_pending", "_ck_s", "_ck_k",
                   "_final_next", "_finals", "_speed", "_next_offset", "_offset_i", "_due", "_hold_s", "_inflight", "_refined", "n_dropped",
                   "n_restarts", "time_offset_s", "time_offset_method", "R_TS", "mounting_source", "_latest",
                   "mounting_check", "_check_at_s")

    def get_state(self) -> dict:
        """Everything needed to continue (a split run equals an unsplit one)."""
        import copy

        if self._est_job is not None:
            self._settle(wait=True)  # an estimate still running: its result becomes part of the state

        st = {k: copy.copy(getattr(self, k)) for k in self._STATE_KEYS}
        for k in ("_T", "_G", "_A", "_R", "_orows", "_ck_s", "R_TS"):
            st[k] = np.array(st[k], copy=True)
        st["filter"] = self.s.copy()
        st["tracker"] = self.tracker.get_state() if self.tracker is not None else None
        return copy.deepcopy(st)

    def set_state(self, state: dict) -> None:
        import copy

        state = copy.deepcopy(state)
        R_TS = state["R_TS"]
        if not np.array_equal(R_TS, self.R_TS):
            self.R_TS = R_TS
            self._build_estimator()
        for k in self._STATE_KEYS:
            setattr(self, k, state[k])
        self.s = np.asarray(state["filter"], float).copy()
        self.estimator.s = self.s
        if self.tracker is not None and state.get("tracker") is not None:
            self.tracker.set_state(state["tracker"])


# the live part's own imports (the top of the module is process()'s)
from bisect import insort  # noqa: E402

_FLAG_BIT = {name: i for i, name in enumerate(FLAG_NAMES)}


class _SpeedWindow:
    """Travel speed from the tip velocity, sample by sample, as the batch computes it.

    :func:`weldsense.geometry.quantities.travel_speed_from_velocity`: the velocity's
    trapezoid integral X over the valid samples, X_k = X_{k-1} + ½ (v_k + v_{k-1})(t_k − t_{k-1}),
    and the least-squares slope of X over the samples with t ≥ t_k − W
    (:func:`weldsense.geometry.quantities.travel_speed`):

        slope = (S·Σtx − Σt·Σx) / (S·Σt² − (Σt)²)

    The five sums are kept running over the window (times re-based to the window's first
    sample at least every second, so the cancellation stays small).  ``push`` adds a
    settled sample and returns its speed; ``peek`` gives the speed of a newer sample from
    the settled window plus provisional (t, v) samples, without keeping them.
    """

    def __init__(self, window_s):
        self.win = float(window_s)
        self.q: deque = deque()  # (t, X) of valid samples in the window
        self.last = None  # (t, v, X) of the newest valid sample
        self.t_o = 0.0
        self.sums = [0.0] * 5  # S, Σt, Σx, Σt², Σtx with t relative to t_o

    def _rebase(self):
        self.t_o = self.q[0][0] if self.q else 0.0
        S = St = Sx = Stt = Stx = 0.0
        for t, x in self.q:
            u = t - self.t_o
            S += 1.0
            St += u
            Sx += x
            Stt += u * u
            Stx += u * x
        self.sums = [S, St, Sx, Stt, Stx]

    def _add(self, sums, t, x, sign=1.0, t_o=None):
        u = t - (self.t_o if t_o is None else t_o)
        sums[0] += sign
        sums[1] += sign * u
        sums[2] += sign * x
        sums[3] += sign * u * u
        sums[4] += sign * u * x

    def _next_x(self, last, t, v):
        return 0.0 if last is None else last[2] + 0.5 * (v + last[1]) * (t - last[0])

    def _slope(self, sums):
        s, st, sx, stt, stx = sums
        den = s * stt - st * st
        if s >= 2 and den > 1e-12 * max(s * stt, 1e-300):
            return (s * stx - st * sx) / den
        return math.nan

    def push(self, t, v) -> float:
        if not math.isfinite(v):
            return math.nan
        x = self._next_x(self.last, t, v)
        self.last = (t, v, x)
        self.q.append((t, x))
        self._add(self.sums, t, x)
        lo = t - self.win
        popped = False
        while self.q and self.q[0][0] < lo:
            ot, ox = self.q.popleft()
            self._add(self.sums, ot, ox, -1.0)
            popped = True
        if popped and (not self.q or self.q[0][0] - self.t_o > 1.0):
            self._rebase()
        return self._slope(self.sums)

    def peek(self, t, extra, fresh=False) -> float:
        lo = t - self.win
        t_o = None
        if fresh:  # none of the settled samples is in the window
            sums, last = [0.0] * 5, None
            t_o = extra[0][0] if extra else 0.0
        else:
            sums, last = list(self.sums), self.last
            for ot, ox in self.q:
                if ot >= lo:
                    break
                self._add(sums, ot, ox, -1.0)
        for te, ve in extra:
            if not math.isfinite(ve):
                continue
            x = self._next_x(last, te, ve)
            last = (te, ve, x)
            if te >= lo:
                self._add(sums, te, x, 1.0, t_o)
        return self._slope(sums)


_NO_OBS = np.zeros((0, L.N_OBS))
_NO_DIAG = np.zeros((0, L.N_DIAG))


def _imu_replay(s, c, t, gyr, acc, i0, i1, rows, r0):
    """IMU samples i0..i1-1 through imu_step from state s, their rows into rows[k - r0].

    The batch loop itself (:func:`weldsense.fusion.kernels.run_batch`, no frames) on views
    of the logged arrays: the same compiled code as ``process``, no copies.
    """
    from .fusion.kernels import run_batch

    if i1 <= i0:
        return
    run_batch(s, c, t[i0:i1], gyr[i0:i1], acc[i0:i1], _NO_OBS, 1, rows[i0 - r0 : i1 - r0], _NO_DIAG)


__all__ = ["process", "Result", "LiveProcessor", "COLUMNS", "observation_row"]
