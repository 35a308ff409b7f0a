"""The simulator's extra truth files (for tests and benchmarks only; estimators never read them).

``sim_truth.yaml`` (session root): scenario, seed, camera latency and jitter, the
IMU's true error parameters, the true mounting T_TS, the vision events and the
welder's behaviour parameters.  Times are s from the session start (first IMU
stamp, ``t0_ns``).

``mav0/cam0/truth.csv``, one row per frame:

    t_ns            the frame's stamp, as in cam0/data.csv (capture + latency + jitter)
    t_capture_ns    the true capture instant on the IMU clock
    tip_u, tip_v    torch tip (T origin) in distorted pixels
    tail_u, tail_v  torch tail (0, 0, -length in T) in distorted pixels
    axis_angle_rad  atan2(tip_v - tail_v, tip_u - tail_u)
    visible         1 when the tip is inside the image and no occlusion/flash hides it
    event           the vision event active at the capture instant ('' when none)
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from ..geometry import pose
from ..geometry import quaternion as quat

TRUTH_CSV = "mav0/cam0/truth.csv"
SIM_TRUTH = "sim_truth.yaml"
FRAME_HEADER = "t_ns,t_capture_ns,tip_u,tip_v,tail_u,tail_v,axis_angle_rad,visible,event"


def plain(obj):
    """numpy -> plain Python for yaml.safe_dump."""
    if isinstance(obj, dict):
        return {str(k): plain(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return plain(obj.tolist())
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


def matrix(T):
    A = np.asarray(T, dtype=float)
    return {"rows": int(A.shape[0]), "cols": int(A.shape[1]), "data": [float(x) for x in A.ravel()]}


class FrameTruth:
    """Per-frame image truth (tip and tail pixels through the session's camera model)."""

    def __init__(self, camera, length):
        self.camera = camera
        self.length = float(length)

    def row(self, stamp_ns, capture_ns, p_tip, q_WT, hidden_by):
        tail = p_tip + quat.rotate(q_WT, np.array([0.0, 0.0, -self.length]))
        uv = self.camera.project(np.array([p_tip, tail]))
        (tu, tv), (lu, lv) = (float(x) for x in uv[0]), (float(x) for x in uv[1])
        inside = 0 <= tu <= self.camera.width - 1 and 0 <= tv <= self.camera.height - 1
        in_front = pose.apply(self.camera.T_CW, p_tip)[2] > 0
        hides = [k for k in hidden_by if k in ("occlusion", "flash")]
        visible = int(inside and in_front and not hides)
        event = hidden_by[0] if hidden_by else ""
        angle = float(np.arctan2(tv - lv, tu - lu))
        return f"{stamp_ns},{capture_ns},{tu!r},{tv!r},{lu!r},{lv!r},{angle!r},{visible},{event}\n"

    @staticmethod
    def write(out, rows):
        path = Path(out) / TRUTH_CSV
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(FRAME_HEADER + "\n" + "".join(rows))
        return path


def write_sim_truth(out, *, scenario, seed, camera, latency_s, imu_model, T_TS, events, welder, extra=None):
    from dataclasses import asdict

    scn = scenario
    d = {
        "scenario": scn.name,
        "description": scn.description,
        "kind": scn.kind,
        "seed": int(seed),
        "t0_ns": int(scn.t0_ns),
        "duration_s": float(scn.duration_s),
        "process": scn.process,
        "vision_mode": scn.vision_mode,
    }
    if camera is not None:
        d["camera"] = {
            "latency_s": float(latency_s),
            "frame_jitter_s": float(scn.frame_jitter_s),
            "fps": float(scn.camera_fps),
            "intrinsics": [camera.fx, camera.fy, camera.cx, camera.cy],
            "distortion_coefficients": camera.dist.tolist(),
            "T_WC": matrix(camera.T_WC),
        }
    d["imu"] = {"rate_hz": float(scn.imu_rate_hz), "ideal": not scn.imu_noise, **imu_model.to_dict()}
    R = T_TS[:3, :3]
    d["mounting"] = {
        "T_TS": matrix(T_TS),
        "q_TS": quat.from_matrix(R).tolist(),
        "lever_arm_m": T_TS[:3, 3].tolist(),
        "known": bool(scn.mounting_known),
    }
    d["vision_events"] = [{"kind": e.kind, "t0_s": float(e.t0), "t1_s": float(e.t1)} for e in events]
    d["welder"] = welder or {}
    if extra:
        d.update(extra)
    params = asdict(scn)
    params.pop("extra", None)
    d["parameters"] = {k: (list(v) if isinstance(v, tuple) else v) for k, v in params.items()}
    path = Path(out) / SIM_TRUTH
    path.write_text(yaml.safe_dump(plain(d), sort_keys=False, default_flow_style=None, width=120))
    return path


def imu_unit_of(session) -> dict:
    """The ``imu`` block of a simulated session's sim_truth.yaml: its IMU unit's true errors, to
    simulate another recording with the same unit (``simulate(..., imu_unit=...)``)."""
    from ..errors import ConfigError, SessionError
    from ..session.yamlio import load_yaml

    p = Path(session) / SIM_TRUTH
    try:
        doc = load_yaml(Path(session), SIM_TRUTH)
    except SessionError as e:
        raise ConfigError(f"{session}/{e}") from None
    if doc is None:
        raise ConfigError(f"{session}: no {SIM_TRUTH} (the same IMU unit needs a session the simulator wrote)")
    unit = doc.get("imu")
    if not isinstance(unit, dict):
        raise ConfigError(f"{p}: no imu block")
    if unit.get("ideal"):
        raise ConfigError(f"{p}: that session's IMU is ideal (no unit's errors to share)")
    return unit
