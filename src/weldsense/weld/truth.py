"""estimates.csv columns computed from a session's ground truth (for tests and benchmarks).

Uses :mod:`weldsense.geometry.quantities` for every angle (never re-implemented here),
so scoring and behaviour can be tested without the estimator.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from ..errors import SessionError
from ..geometry import quantities as gq


def truth_estimates(session, rate_hz=None) -> pd.DataFrame:
    """DataFrame with the DESIGN.md §5 columns from ``session.truth`` (a Session or a folder path).

    ``rate_hz`` resamples the truth onto a uniform grid first (None: the truth's own stamps).
    vision_ok and imu_ok are True throughout.
    """
    if not hasattr(session, "truth"):
        from ..session.reader import load_session

        session = load_session(session)
    gt = session.truth
    if gt is None:
        raise SessionError(
            f"{session.path}: no mav0/state_groundtruth_estimate0/data.csv (truth) in the session"
        )
    t_ns = np.asarray(gt.t_ns, dtype=np.int64)
    p = np.asarray(gt.p, float)
    q = np.asarray(gt.q, float)
    if rate_hz:
        from ..geometry import quaternion as quat

        t = (t_ns - t_ns[0]) * 1e-9
        tg = np.arange(0.0, t[-1] + 1e-12, 1.0 / rate_hz)
        p = np.stack([np.interp(tg, t, p[:, i]) for i in range(3)], axis=1)
        # quaternion: component-wise interpolation with sign continuity, then normalised
        qq = q.copy()
        flip = np.concatenate([[1.0], np.sign(np.sum(qq[1:] * qq[:-1], axis=1))])
        qq *= np.cumprod(np.where(flip == 0, 1.0, flip))[:, None]
        q = quat.normalize(np.stack([np.interp(tg, t, qq[:, i]) for i in range(4)], axis=1))
        t_ns = t_ns[0] + np.round(tg * 1e9).astype(np.int64)
    t = (t_ns - t_ns[0]) * 1e-9
    n = len(t_ns)
    return pd.DataFrame(
        {
            "t_ns": t_ns,
            "q_w": q[:, 0], "q_x": q[:, 1], "q_y": q[:, 2], "q_z": q[:, 3],
            "tip_x_mm": p[:, 0] * 1e3, "tip_y_mm": p[:, 1] * 1e3, "tip_z_mm": p[:, 2] * 1e3,
            "work_angle_deg": np.rad2deg(gq.work_angle(q)),
            "travel_angle_deg": np.rad2deg(gq.travel_angle(q)),
            "travel_speed_mm_s": gq.travel_speed(t, p[:, 0], 0.5) * 1e3,
            "ctwd_mm": gq.ctwd(q, p) * 1e3,
            "aim_mm": gq.aim(p) * 1e3,
            "vision_ok": np.ones(n, bool),
            "imu_ok": np.ones(n, bool),
        }
    )  # fmt: skip
