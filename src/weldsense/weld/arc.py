"""Arc-on detection: when is the welder actually welding?

An ``arc_on`` column in the estimates wins when present (a live source or a
current sensor may know).  Otherwise the arc is taken as on where the tip is
near the work *and* the torch travels along the joint:

    near_k       = ctwd_k <= near_mm      (tip_z_k when CTWD is missing)
    travelling_k = travel_speed_k >= min_speed_mm_s
    steady_k     = |d ctwd/dt| <= max_approach_mm_s   (causal slope over 0.25 s: not
                                                       approaching or leaving the work)
    arc_on       = close_gaps(near & travelling & steady, gap_s) then drop runs < min_on_s

``near_mm`` defaults to max(3 x the procedure's CTWD high limit, high + 10 mm), and
``min_speed_mm_s`` to a quarter of the procedure's low speed limit — thresholds
derived from the procedure, not from one scene.  With no position at all
(``--sensors imu``) every sample counts as arc-on, and so does every sample when
the position is there but no arc-on run is found (see :func:`arc_on_detail`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class ArcSettings:
    """Arc-on detection parameters.

    near_mm: float | None — tip within this distance of the work (mm); None: from the procedure.
    min_speed_mm_s: float | None — minimum travel speed (mm/s); None: from the procedure.
    max_approach_mm_s: float = 8.0 — faster changes of the tip-to-work distance (mm/s) are
        the torch coming down to the work or lifting off, not welding.
    gap_s: float = 0.5 — off-gaps shorter than this (s) are filled.
    min_on_s: float = 1.0 — on-runs shorter than this (s) are dropped.
    """

    near_mm: float | None = None
    min_speed_mm_s: float | None = None
    max_approach_mm_s: float = 8.0
    gap_s: float = 0.5
    min_on_s: float = 1.0


def runs(mask):
    """(start, stop) index pairs of the True runs of a boolean array (stop exclusive)."""
    m = np.asarray(mask, dtype=bool)
    if m.size == 0:
        return np.zeros((0, 2), dtype=int)
    d = np.diff(np.concatenate([[0], m.astype(np.int8), [0]]))
    return np.stack([np.flatnonzero(d == 1), np.flatnonzero(d == -1)], axis=1)


def sample_dt(t):
    """Time each sample stands for: forward differences, the last one repeating the median."""
    t = np.asarray(t, dtype=float)
    if t.size < 2:
        return np.ones_like(t)
    dt = np.diff(t)
    med = float(np.median(dt)) if dt.size else 1.0
    dt = np.where(np.isfinite(dt) & (dt > 0) & (dt < 10 * med), dt, med)
    return np.concatenate([dt, [med]])


def clean_mask(t, mask, gap_s, min_on_s):
    """Fill False gaps shorter than gap_s, then drop True runs shorter than min_on_s."""
    t = np.asarray(t, dtype=float)
    m = np.asarray(mask, dtype=bool).copy()
    if m.size == 0:
        return m
    dt = sample_dt(t)
    off = runs(~m)
    for a, b in off:
        if a > 0 and b < m.size and dt[a:b].sum() < gap_s:
            m[a:b] = True
    for a, b in runs(m):
        if dt[a:b].sum() < min_on_s:
            m[a:b] = False
    return m


def times_s(df):
    """Seconds from the first row (estimates carry int64 ns on the IMU clock)."""
    if "t" in df.columns:
        t = df["t"].to_numpy(dtype=float)
        return t - t[0] if t.size else t
    t_ns = df["t_ns"].to_numpy(dtype=np.int64)
    return (t_ns - t_ns[0]) * 1e-9 if t_ns.size else t_ns.astype(float)


def _col(df, name):
    if name in df.columns:
        return df[name].to_numpy(dtype=float)
    return None


def arc_on(df, procedure=None, settings: ArcSettings | None = None):
    """Boolean array, one per row of ``df``: True while welding (see module docstring)."""
    return arc_on_detail(df, procedure, settings)[0]


def arc_on_detail(df, procedure=None, settings: ArcSettings | None = None):
    """(mask, how): how = "column" | "detected" | "all: no position" | "all: no arc found".

    When the position is there but no arc-on run is found (a failed tip estimate, a pass
    shorter than ``min_on_s``), every sample counts, so a pass is still scored; ``how``
    says so and the report shows it.
    """
    m = _arc_on(df, procedure, settings)
    if isinstance(m, tuple):
        return m
    if len(m) and not m.any():
        return np.ones(len(df), dtype=bool), "all: no arc found"
    return m, "detected"


def _arc_on(df, procedure=None, settings: ArcSettings | None = None):
    s = settings or ArcSettings()
    n = len(df)
    if "arc_on" in df.columns:
        v = df["arc_on"]
        if v.dtype == object:
            v = v.astype(str).str.lower().isin(["1", "true", "yes"])
        return np.asarray(v.fillna(False) if hasattr(v, "fillna") else v, dtype=bool), "column"
    t = times_s(df)
    dist = _col(df, "ctwd_mm")
    if dist is None or not np.isfinite(dist).any():
        dist = _col(df, "tip_z_mm")
    speed = _col(df, "travel_speed_mm_s")
    have_d = dist is not None and np.isfinite(dist).any()
    have_v = speed is not None and np.isfinite(speed).any()
    if not have_d and not have_v:
        return np.ones(n, dtype=bool), "all: no position"
    bands = procedure.bands if procedure is not None else {}
    near_mm = s.near_mm
    if near_mm is None:
        hi = bands["ctwd"].high if "ctwd" in bands else 20.0
        near_mm = max(3.0 * hi, hi + 10.0)
    min_v = s.min_speed_mm_s
    if min_v is None:
        lo = bands["travel_speed"].low if "travel_speed" in bands else 2.0
        min_v = max(0.25 * lo, 0.2)
    m = np.ones(n, dtype=bool)
    with np.errstate(invalid="ignore"):
        if have_d:
            m &= np.isfinite(dist) & (dist <= near_mm) & (dist > -5.0)
            from ..geometry.quantities import travel_speed

            vz = travel_speed(t, dist, 0.25)  # the same causal slope, applied to the distance
            m &= ~(np.abs(vz) > s.max_approach_mm_s)
        if have_v:
            m &= np.isfinite(speed) & (speed >= min_v)
    return clean_mask(t, m, s.gap_s, s.min_on_s)
