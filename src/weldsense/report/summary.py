"""summary.json: the numbers of a pass (DESIGN.md §5), built from the estimates.

``build_summary(estimates_df, base_summary, procedure, history=None)`` adds to the
pipeline's own summary (duration, time offset, gyro bias, sensor health,
mounting ...) the per-quantity statistics and score (:mod:`weldsense.weld.scoring`),
the welder behaviour (:mod:`weldsense.weld.behaviour`), the feedback events and,
when a history is given, the comparison with the welder's previous passes.
report.html is drawn from this same dict, so both always agree.
"""

from __future__ import annotations

import math
from collections import Counter
from pathlib import Path

import numpy as np

SUMMARY_VERSION = 1


def jsonable(x):
    """Plain JSON types: numpy scalars/arrays -> Python, NaN/inf -> None, Paths -> str."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    if isinstance(x, np.bool_ | bool):
        return bool(x)
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.floating | float):
        v = float(x)
        return v if math.isfinite(v) else None
    if isinstance(x, Path):
        return str(x)
    return x


def resolve_procedure(procedure=None, base_summary=None):
    """The procedure: the argument, else the one named in the summary, else the process's preset."""
    from ..weld.procedures import Procedure, load_procedure, procedure_for

    if isinstance(procedure, Procedure):
        return procedure
    if procedure:
        return load_procedure(procedure)
    base = base_summary or {}
    p = base.get("procedure")
    if isinstance(p, dict):
        p = p.get("path") if p.get("path") and Path(str(p.get("path"))).is_file() else p.get("name")
    if p:
        try:
            return load_procedure(p)
        except Exception:  # a summary naming a procedure file that moved: fall back to the preset
            pass
    proc = base.get("process") or (base.get("rig") or {}).get("process")
    return procedure_for(proc)


def sensor_use(df) -> dict:
    """Percent of the samples (time) in which each sensor was used, from vision_ok / imu_ok."""
    from ..weld.arc import sample_dt, times_s

    out = {}
    if len(df) == 0:
        return out
    dt = sample_dt(times_s(df))
    for k in ("vision_ok", "imu_ok"):
        if k in df.columns:
            v = df[k]
            if v.dtype == object:
                v = v.astype(str).str.lower().isin(["1", "true", "yes"])
            v = np.asarray(v.fillna(False), dtype=bool)
            out[k.split("_")[0] + "_pct"] = float(100.0 * dt[v].sum() / dt.sum())
    return out


def _history_part(history, welder, procedure_name, out_dir, score, date=None):
    """Previous passes of the same welder (and procedure) and the score trend per pass.

    A pass the history holds from ``out_dir`` with this summary's ``date`` is this pass,
    reported again, and is left out; one from the same folder with another date is a pass
    that folder held before (the demo replaces its own folder) and counts."""
    from .history import History, open_existing, score_trend

    if history is None or welder is None:
        return None
    rows = None
    if isinstance(history, list | tuple):
        rows = [dict(r) for r in history]
    else:
        h = history if isinstance(history, History) else open_existing(history)
        if h is None:
            return None
        try:
            rows = h.passes(welder=welder, procedure=procedure_name)
        finally:
            if h is not history:
                h.close()
    if out_dir is not None:
        here = str(Path(out_dir).resolve())
        rows = [r for r in rows
                if str(r.get("out_dir") or "") != here or (date is not None and r.get("date") not in (None, date))]
    rows = [r for r in rows if r.get("welder") == welder]
    if not rows:
        return {"n_previous": 0, "previous": [], "trend_per_pass": None}
    prev = [
        {k: r.get(k) for k in ("id", "date", "score", "procedure", "travel_angle_pct", "work_angle_pct",
                                "travel_speed_pct", "ctwd_pct", "aim_pct")}
        for r in rows
    ]  # fmt: skip
    scores = [r["score"] for r in prev if r.get("score") is not None]
    allscores = scores + ([score] if score is not None else [])
    return {
        "n_previous": len(prev),
        "previous": prev[-20:],
        "previous_mean_score": float(np.mean(scores)) if scores else None,
        "best_previous_score": float(np.max(scores)) if scores else None,
        "change_from_last": (score - scores[-1]) if (score is not None and scores) else None,
        "trend_per_pass": score_trend(allscores),
    }


def _welder_from_session(session_path):
    """weld.yaml's ``welder:`` of the session the summary names, or None."""
    if not session_path:
        return None
    p = Path(str(session_path)) / "weld.yaml"
    try:
        import yaml

        w = (yaml.safe_load(p.read_text(encoding="utf-8")) or {}).get("welder")
    except Exception:  # missing or broken weld.yaml: the reader's business, not the report's
        return None
    return str(w) if w else None


def _column_stats(existing, scored) -> dict:
    """summary["quantities"], keyed by estimates.csv column as the pipeline writes it.

    The pipeline's own entries (mean/std over all samples, percent_known) are kept;
    each gets the band and the percent of arc-on time in it (``percent_in_band``) and
    the arc-on mean/std/longest excursion from the scoring.  Missing entries are made
    from the scoring alone.
    """
    from ..weld.procedures import QUANTITIES

    out = {k: dict(v) for k, v in (existing or {}).items() if isinstance(v, dict)}
    for q, st in scored.items():
        col = QUANTITIES[q][0]
        e = out.setdefault(
            col, {"label": st.get("label"), "mean": st.get("mean"), "std": st.get("std")}
        )
        e.update(
            band=[st.get("low"), st.get("high")],
            target=st.get("target"),
            percent_in_band=st.get("pct_in_tolerance"),
            arc_on_mean=st.get("mean"),
            arc_on_std=st.get("std"),
            longest_excursion_s=st.get("longest_excursion_s"),
        )
    return out


def build_summary(
    estimates_df,
    base_summary=None,
    procedure=None,
    history=None,
    out_dir=None,
    max_events: int = 200,
) -> dict:
    """summary.json for a pass; see the module docstring.

    ``estimates_df`` may also be a pipeline ``Result`` (then its ``.estimates`` and
    ``.summary`` are used).  ``history``: a :class:`History`, a db path or a list of
    previous pass rows.  Numbers in deg, mm, mm/s, s, Hz, as named.
    """
    from ..weld import behaviour, feedback, scoring
    from ..weld.arc import arc_on, arc_on_detail, times_s

    if hasattr(estimates_df, "estimates") and hasattr(estimates_df, "summary"):
        base_summary = estimates_df.summary if base_summary is None else base_summary
        estimates_df = estimates_df.estimates
    df = estimates_df
    s = dict(base_summary or {})
    proc = resolve_procedure(procedure, s)
    t = times_s(df) if len(df) else np.zeros(0)
    if not s.get("date"):
        import datetime as _dt

        s["date"] = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
    if s.get("duration_s") is None:
        s["duration_s"] = float(t[-1] - t[0]) if t.size > 1 else 0.0
    mask = arc_on(df, proc) if len(df) else np.zeros(0, bool)
    sc = scoring.score(df, proc, arc_mask=mask)
    s["procedure"] = proc.to_dict()
    s["score"] = sc["score"]
    s["score_formula"] = sc["score_formula"]
    s["arc_on_s"] = sc["arc_on_s"]
    s["arc_on_pct"] = sc["arc_on_pct"]
    s["arc_on_method"] = arc_on_detail(df, proc)[1] if len(df) else "none"
    s["scoring"] = sc  # per quantity name, over arc-on time: mean, std, pct_in_tolerance, ...
    s["quantities"] = _column_stats(s.get("quantities"), sc["quantities"])
    if len(df):
        s["arc_on_start_s"] = float(t[mask][0]) if mask.any() else None
        s["arc_on_end_s"] = float(t[mask][-1]) if mask.any() else None
    use = sensor_use(df)
    s["sensor_use_pct"] = use
    if not isinstance(s.get("sensor_health"), dict) or not s["sensor_health"]:
        s["sensor_health"] = dict(use)
    beh = behaviour.analyse(df, proc, arc_mask=mask) if len(df) else {"findings": [], "weave": None}
    w = beh.get("weave") or {}
    s["weave"] = {
        "detected": bool(w.get("detected", False)),
        "frequency_hz": w.get("frequency_hz") if w.get("detected") else None,
        "amplitude_mm": w.get("amplitude_mm") if w.get("detected") else None,
    }
    s["behaviour"] = beh
    ev = feedback.events(df, proc, arc_mask=mask) if len(df) else []
    corr = [e for e in ev if e.kind == "correct"]
    s["feedback"] = {
        "n_events": len(corr),
        "counts": dict(Counter(e.message for e in corr).most_common()),
        "events": [e.to_dict() for e in ev[:max_events]],
    }
    if not s.get("welder"):
        s["welder"] = _welder_from_session(s.get("session"))
    welder = s.get("welder")
    hist = _history_part(history, welder, proc.name, out_dir, s["score"], s.get("date"))
    if hist is not None:
        s["history"] = hist
    s["summary_version"] = SUMMARY_VERSION
    return jsonable(s)
