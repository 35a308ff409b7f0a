"""Each tracked frame against the simulator's truth (cam0/truth.csv), as a table for the tests."""

from __future__ import annotations

import numpy as np
import pandas as pd

from weldsense.session.reader import load_session


def frame_table(path, obs) -> pd.DataFrame:
    """One row per observation: t, good, the tip's source, σ (px), measured and tip-good flags,
    whether the body's end was found, its tip error (px) and axis-angle error (deg) against the
    truth of its own frame (whose stamp it must carry)."""
    s = load_session(path)
    truth = pd.read_csv(path / "mav0" / "cam0" / "truth.csv")
    t_true = (truth["t_ns"].to_numpy() - s.t0_ns) / 1e9
    rows = []
    for o in obs:
        i = int(np.argmin(np.abs(t_true - o.t)))
        assert abs(t_true[i] - o.t) < 1e-6  # the observation's stamp is its frame's
        r = truth.iloc[i]
        d = o.diagnostics
        rows.append(dict(
            t=o.t, good=o.is_good, src=d["tip_source"], sig=d["tip_sigma_px"], measured=d["tip_measured"],
            tip_good=o.tip_is_good, body=d.get("body_end_uv") is not None,
            err=float(np.hypot(o.tip_uv[0] - r.tip_u, o.tip_uv[1] - r.tip_v)),
            dang=float(np.degrees((o.angle_rad - r.axis_angle_rad + np.pi) % (2 * np.pi) - np.pi)),
        ))
    return pd.DataFrame(rows)
