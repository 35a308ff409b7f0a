"""Offline helpers: run a tracker over a whole session; observations as a table."""

from __future__ import annotations

import numpy as np
import pandas as pd

from ..errors import SessionError
from .observation import Observation
from .settings import TrackerSettings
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


#: below this share of usable frames, :func:`frame_quality` warns that vision is not following the torch
FEW_GOOD_PCT = 10.0


def frame_quality(observations, n_frames: int, expected_width_px: float | None = None,
                  width_range: tuple = TrackerSettings.width_range) -> dict:
    """How the tracker saw a session: the share of frames found and good, each flag's share
    (DESIGN.md's reasons), the torch's median width where it was found (outlines completed
    around a part aside, where there are others), and — when fewer than FEW_GOOD_PCT % of the
    frames are good — a one-line ``warning`` naming the flag that most often held and what to
    check (weld.yaml's radius when the widths' lower quartile, the torch alone, is outside
    ``width_range`` of the expected).

    ``observations``: Observation list, or (stamp, Observation | None) pairs.
    """
    obs = [o[1] if isinstance(o, tuple) else o for o in observations]
    obs = [o for o in obs if o is not None]
    n = max(int(n_frames), len(obs))
    good = sum(1 for o in obs if o.is_good)
    flagged: dict[str, int] = {}
    for o in obs:
        if not o.is_good:
            why = o.reason or "low_quality"
            flagged[why] = flagged.get(why, 0) + 1
    flagged["not_found"] = n - len(obs)

    def pct(k):
        return 100.0 * k / n if n else 0.0

    # the torch's width as the cut shows it: an outline completed around a part (a highlight
    # along the body) has the width it was completed to, so it counts only where nothing else is
    seen = [o for o in obs if "width_px" in (o.diagnostics or {})]
    whole = [o for o in seen if not o.diagnostics.get("completed")]
    widths = [float(o.diagnostics["width_px"]) for o in (whole or seen)]
    width = float(np.median(widths)) if widths else None
    # the torch alone is the narrowest of what was found (a glove or the plate merged with it
    # only adds width): the lower quartile is its width for the radius check
    alone = float(np.percentile(widths, 25)) if widths else None
    out = {
        "frames": n,
        "found_pct": pct(len(obs)),
        "good_pct": pct(good),
        "flagged_pct": {k: pct(v) for k, v in sorted(flagged.items(), key=lambda kv: -kv[1]) if v},
        "width_px_median": width,
        "expected_width_px": float(expected_width_px) if expected_width_px else None,
        "warning": None,
    }
    if n and out["good_pct"] < FEW_GOOD_PCT:
        top, share = next(iter(out["flagged_pct"].items()), ("not_found", 100.0))
        msg = f"vision: {out['good_pct']:.0f} % of {n} frames usable; most were {top} ({share:.0f} %)"
        if alone is not None and expected_width_px and top in ("occlusion", "features_lost") \
                and not width_range[0] < alone / expected_width_px < width_range[1]:
            msg += (f"; the torch is seen {alone:.0f} px wide where weld.yaml's torch.radius_m gives "
                    f"{expected_width_px:.0f} px at the side plane: check torch.radius_m (the body below "
                    f"the hand) and the camera's pose")
        elif top == "ambiguous":
            msg += ("; the marker is seen small or nearly head on, where its pose's two solutions fit alike: "
                    "bring the camera closer or tilt the marker toward it (the fusion still takes the tip "
                    "from the frames whose two poses the IMU's attitude tells apart)")
        elif top == "not_found":
            msg += "; check that the torch is in view and cam0/sensor.yaml is this camera's"
        out["warning"] = msg
    return out
