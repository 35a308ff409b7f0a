"""Scoring a pass against a procedure.

For each quantity q with a band [low, high] in the procedure, over arc-on time
(:mod:`.arc`) and the samples where q is known, with Δt_k the time sample k
stands for:

    mean_q   = Σ Δt_k x_k / Σ Δt_k
    std_q    = sqrt(Σ Δt_k (x_k - mean_q)² / Σ Δt_k)
    in_q     = 100 · Σ Δt_k [low <= x_k <= high] / Σ Δt_k          (percent of arc-on time in band)
    longest excursion_q = the longest run of consecutive out-of-band samples, in s

The overall score, in one sentence for the instructor:

    **"The score is the percent of welding time each quantity stayed inside its
    tolerance band, averaged over the quantities (weighted as the procedure says)."**

    score = Σ_q w_q in_q / Σ_q w_q        (0-100; quantities with no data are left out)
"""

from __future__ import annotations

import numpy as np

from .arc import ArcSettings, arc_on_detail, runs, sample_dt, times_s
from .procedures import LABELS, QUANTITIES, Procedure, load_procedure

SCORE_SENTENCE = (
    "The score is the percent of welding time each quantity stayed inside its tolerance band, "
    "averaged over the quantities (weighted as the procedure says)."
)


def quantity_stats(t, x, band, mask=None) -> dict:
    """Statistics of one quantity over ``mask`` (arc-on) against ``band`` (see module docstring)."""
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    m = np.ones(x.shape, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
    dt = sample_dt(t)
    ok = m & np.isfinite(x)
    out = {
        "label": LABELS[band.quantity],
        "unit": band.unit,
        "target": band.target,
        "low": band.low,
        "high": band.high,
        "weight": band.weight,
        "time_s": float(dt[ok].sum()),
        "mean": None,
        "std": None,
        "min": None,
        "max": None,
        "pct_in_tolerance": None,
        "pct_below": None,
        "pct_above": None,
        "longest_excursion_s": None,
        "n_excursions": 0,
    }
    if not ok.any():
        return out
    w = dt[ok]
    v = x[ok]
    W = w.sum()
    mean = float((w * v).sum() / W)
    std = float(np.sqrt((w * (v - mean) ** 2).sum() / W))
    below = ok & (x < band.low)
    above = ok & (x > band.high)
    inside = ok & ~below & ~above
    # excursion runs: consecutive known, arc-on, out-of-band samples
    exc = runs(below | above)
    lengths = [float(dt[a:b].sum()) for a, b in exc]
    out.update(
        mean=mean,
        std=std,
        min=float(v.min()),
        max=float(v.max()),
        pct_in_tolerance=float(100.0 * dt[inside].sum() / W),
        pct_below=float(100.0 * dt[below].sum() / W),
        pct_above=float(100.0 * dt[above].sum() / W),
        longest_excursion_s=float(max(lengths)) if lengths else 0.0,
        n_excursions=len(lengths),
    )
    return out


def overall_score(quantities: dict) -> float | None:
    """score = Σ w_q in_q / Σ w_q over the quantities that have data; None when none has."""
    num = den = 0.0
    for st in quantities.values():
        if st.get("pct_in_tolerance") is None:
            continue
        num += st["weight"] * st["pct_in_tolerance"]
        den += st["weight"]
    return float(num / den) if den > 0 else None


def score(estimates_df, procedure, arc_mask=None, arc_settings: ArcSettings | None = None) -> dict:
    """Score a pass.

    Returns ``{"score", "score_formula", "arc_on_s", "arc_on_pct", "arc_on_method", "procedure",
    "quantities": {q: quantity_stats(...)}}``; numbers in the procedure's units
    (deg, mm, mm/s).  ``procedure`` is a :class:`Procedure` or a preset name/path.
    """
    proc: Procedure = load_procedure(procedure)
    df = estimates_df
    t = times_s(df)
    if arc_mask is None:
        mask, how = arc_on_detail(df, proc, arc_settings)
    else:
        mask, how = np.asarray(arc_mask, dtype=bool), "given"
    dt = sample_dt(t)
    quantities = {}
    for q, band in proc.bands.items():
        col = QUANTITIES[q][0]
        x = df[col].to_numpy(dtype=float) if col in df.columns else np.full(len(df), np.nan)
        quantities[q] = quantity_stats(t, x, band, mask)
    total = float(dt.sum()) if len(df) else 0.0
    on = float(dt[mask].sum()) if len(df) else 0.0
    return {
        "score": overall_score(quantities),
        "score_formula": SCORE_SENTENCE,
        "procedure": proc.name,
        "arc_on_s": on,
        "arc_on_pct": float(100.0 * on / total) if total > 0 else 0.0,
        "arc_on_method": how,
        "quantities": quantities,
    }
