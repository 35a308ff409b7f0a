"""Welding metrics on top of the torch state: procedures, scoring, feedback, welder behaviour (X3).

* :mod:`.procedures` — TOML tolerance presets, ``load_procedure(name_or_path)``
* :mod:`.arc` — arc-on detection from the estimates
* :mod:`.scoring` — per-quantity statistics and the 0-100 score, ``score(estimates, procedure)``
* :mod:`.feedback` — ``FeedbackTracker`` (live, per sample) and ``events`` (offline)
* :mod:`.behaviour` — weave, tremor, drift, habitual offset, shifts and corrections (X3)
* :mod:`.truth` — ``truth_estimates(session)``: estimates.csv columns from ground truth
"""

from __future__ import annotations

from .procedures import Band, Procedure, load_procedure


def truth_estimates(session, rate_hz=None):
    """estimates.csv columns computed from a session's ground truth (see :mod:`.truth`)."""
    from .truth import truth_estimates as _te

    return _te(session, rate_hz=rate_hz)


__all__ = ["Band", "Procedure", "load_procedure", "truth_estimates"]
