"""Offline helpers: run a tracker over a whole session; observations as a table."""

from __future__ import annotations

import numpy as np
import pandas as pd

from ..errors import SessionError
from .observation import Observation
from .tracker import TorchTracker


def track_session(session, mode: str | None = None, progress: bool = False, settings=None) -> list[Observation]:
    """Every frame of ``session`` through a TorchTracker; mode defaults to ``session.rig.vision_mode``.

    Frames where the torch is not found give no observation.
    """
    if session.camera is None:
        raise SessionError(f"{session.path}: mav0/cam0/sensor.yaml missing: no camera model to track with")
    mode = mode or getattr(session.rig, "vision_mode", "silhouette") or "silhouette"
    tracker = TorchTracker(session.camera, mode=mode, rig=session.rig, settings=settings)
    frames = session.frames()
    if progress:
        import sys

        from tqdm import tqdm

        frames = tqdm(frames, total=session.n_frames, desc="vision", unit="frame", leave=False,
                      disable=not sys.stderr.isatty())
    out = []
    for t, image in frames:
        obs = tracker.update(image, t)
        if obs is not None:
            out.append(obs)
    return out


def observations_to_frame(obs: list[Observation]) -> pd.DataFrame:
    """One row per observation: t (s), angle_rad, angle_deg, axis_u/v, tip_u/v, tail_u/v,
    tip_x/y/z (m, NaN when unknown), quality, good, reason, moments/sweep angles (rad),
    and q_w..q_z, p_x..p_z of pose_WT in marker mode (NaN otherwise)."""
    from ..geometry import quaternion as quat

    cols = [
        "t", "angle_rad", "angle_deg", "axis_u", "axis_v", "tip_u", "tip_v", "tail_u", "tail_v",
        "tip_x", "tip_y", "tip_z", "quality", "good", "reason", "moments_angle_rad", "sweep_angle_rad",
        "q_w", "q_x", "q_y", "q_z", "p_x", "p_y", "p_z",
    ]
    rows = []
    nan = float("nan")
    for o in obs:
        tipw = o.tip_W if o.tip_W is not None else (nan, nan, nan)
        if o.pose_WT is not None:
            q = quat.from_matrix(o.pose_WT[:3, :3])
            p = o.pose_WT[:3, 3]
        else:
            q, p = (nan,) * 4, (nan,) * 3
        d = o.diagnostics or {}
        rows.append(
            (o.t, o.angle_rad, np.degrees(o.angle_rad), o.axis_uv[0], o.axis_uv[1], o.tip_uv[0], o.tip_uv[1],
             o.tail_uv[0], o.tail_uv[1], tipw[0], tipw[1], tipw[2], o.quality, o.is_good, o.reason,
             d.get("moments_angle_rad", nan), d.get("sweep_angle_rad", nan), *q, *p)
        )
    return pd.DataFrame(rows, columns=cols)
