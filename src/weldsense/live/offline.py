"""The live path run offline: a session's events through the per-sample estimator, as the engine does.

``reprocess(session)`` merges the session's IMU samples and frames in stamp order (an IMU
sample before a frame with the same stamp; frames before the first IMU sample dropped,
as the engine does; frames the engine skipped because it was behind — listed in the pass's
``live_frames_skipped.csv`` — are skipped again), feeds them to ``weldsense.pipeline.LiveProcessor`` and returns the
row of every IMU sample: by default the settled rows (``rows="settled"``: each row once no
frame still in flight could change it — what a live pass records in
``live_estimates.csv``), or ``rows="shown"``: the newest row at each sample, what the
dashboard showed.  Used to check that a recording is complete and that the live path is
deterministic; ``weldsense.pipeline.process`` is the batch (best) estimate of the same data.
"""

from __future__ import annotations

import heapq
from pathlib import Path

import pandas as pd

from .engine import EST_COLUMNS, SKIPPED_CSV, _default_processor_factory


def skipped_stamps(session) -> set[int]:
    """Frames the engine recorded but did not track live (PASS/live_frames_skipped.csv)."""
    p = Path(session.path) / SKIPPED_CSV
    if not p.is_file():
        return set()
    out = set()
    for line in p.read_text().splitlines():
        line = line.strip()
        if line and not line.startswith("#"):
            out.add(int(line))
    return out


def reprocess(session, *, vision: bool = True, processor_factory=None, skip=None, rows: str = "settled",
              imu_calibration=None) -> pd.DataFrame:
    """``skip``: frame stamps not to track (default: those the live engine skipped);
    ``rows``: "settled" or "shown" (see the module docstring); ``imu_calibration``: the
    calibration the live engine applied to the samples (an ImuCalibration or its YAML; a pass
    recorded with one holds it as ``imu_calibration.yaml``)."""
    if rows not in ("settled", "shown"):
        raise ValueError(f"rows must be 'settled' or 'shown', got {rows!r}")
    skip = skipped_stamps(session) if skip is None else set(skip)
    factory = processor_factory or _default_processor_factory
    use_vision = vision and session.camera is not None and session.n_frames > 0
    proc = factory(session.camera if use_vision else None, session.rig, session.imu_sensor, use_vision)
    imu = session.imu
    gyr, acc = imu.gyr, imu.acc
    if imu_calibration is not None:
        from ..imu.calibration import as_imu_calibration

        gyr, acc = as_imu_calibration(imu_calibration).apply(gyr, acc)
    t0 = int(imu.t_ns[0])
    streams = [((int(t), 0, i) for i, t in enumerate(imu.t_ns.tolist()))]
    frames = None
    if use_vision:
        streams.append(((int(t), 1, i) for i, t in enumerate(session.frame_t_ns.tolist())))
        frames = session.frames()
    settled = getattr(proc, "final_rows", None) if rows == "settled" else None
    out, stamps = [], []
    for t, kind, i in heapq.merge(*streams):
        if kind == 0:
            row = proc.push_imu((t - t0) / 1e9, gyr[i], acc[i])
            stamps.append(t)
            if settled is None:
                out.append(dict(row))
        else:
            _, image = next(frames)
            if t >= t0 and t not in skip:
                proc.push_frame((t - t0) / 1e9, image)
        if settled is not None:
            out += settled()
    if settled is not None:
        out += proc.flush()
    for row, t in zip(out, stamps, strict=True):
        row["t_ns"] = t
    df = pd.DataFrame(out)
    cols = [c for c in EST_COLUMNS if c in df.columns]
    return df[cols + [c for c in df.columns if c not in cols]]
