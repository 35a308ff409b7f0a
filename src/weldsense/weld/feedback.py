"""Feedback events for the welder: "speed up", "shorten the arc", ... with hysteresis.

One tracker serves live (``FeedbackTracker.update`` per sample, used by the
dashboard) and offline (``events`` loops the same update over estimates.csv).

Hysteresis, per quantity with band [low, high] and width w = high - low:

    enter: x < low - m_in·w  (or x > high + m_in·w) continuously for dwell_s  -> "correct" event
    exit:  x >= low + m_out·w (or x <= high - m_out·w)                       -> "ok" event

so a value hovering on the band edge neither chatters nor fires on one noisy
sample.  Outside arc-on time (row ``arc_on`` false) every alert is cleared silently.

Direction convention: ``direction = +1`` asks the welder to *increase* the
quantity, -1 to decrease it.  Quantities (DESIGN.md §3): travel angle > 0 push;
work angle < 90° when the handle leans toward +Y (so a low work angle means
"raise the handle"); aim = p_y, +Y being the welder's left when looking along
the travel direction (X forward, Z up), so a positive aim means "aim right".
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .arc import arc_on as _arc_on
from .arc import times_s
from .procedures import QUANTITIES, Band, Procedure, load_procedure

_COLUMN_TO_Q = {col: q for q, (col, _u, _r) in QUANTITIES.items()}


@dataclass
class FeedbackSettings:
    """Hysteresis of the feedback events.

    dwell_s: float = 0.5 — a value must stay beyond the entry margin this long (s) before an event.
    enter_margin: float = 0.0 — entry threshold beyond the band edge, as a fraction of the band width.
    exit_margin: float = 0.1 — the value must come back this fraction of the band width inside the edge.
    near_fraction: float = 0.25 — ``band_state`` says "near" within this fraction of the width outside the band.
    """

    dwell_s: float = 0.5
    enter_margin: float = 0.0
    exit_margin: float = 0.1
    near_fraction: float = 0.25

    @classmethod
    def for_welder(cls, model, **kw) -> FeedbackSettings:
        """Settings whose dwell follows a welder's correction time constant (X3).

        ``model``: a :class:`weldsense.weld.behaviour.WelderModel` or its dict (summary.json's
        ``behaviour.model``).
        """
        from .behaviour import WelderModel

        m = model if isinstance(model, WelderModel) else WelderModel.from_dict(model or {})
        return cls(dwell_s=m.feedback_dwell_s(), **kw)

    def __post_init__(self):
        from ..errors import ConfigError

        for k in ("dwell_s", "enter_margin", "exit_margin", "near_fraction"):
            v = getattr(self, k)
            if not (np.isfinite(v) and 0.0 <= v <= (60.0 if k == "dwell_s" else 1.0)):
                raise ConfigError(f"feedback settings: key '{k}' = {v!r} is out of range")


@dataclass(frozen=True)
class Event:
    """A feedback event.  kind "correct": the welder should act; "ok": back in band."""

    t: float  # s (the caller's clock: session seconds offline, whatever update() got live)
    quantity: str
    kind: str  # "correct" | "ok"
    message: str
    direction: int  # +1 increase the quantity, -1 decrease, 0 (kind "ok")
    value: float

    def to_dict(self) -> dict:
        return {
            "t": self.t,
            "quantity": self.quantity,
            "kind": self.kind,
            "message": self.message,
            "direction": self.direction,
            "value": self.value,
        }


def advice(band: Band, side: int) -> str:
    """What to tell the welder when ``band.quantity`` is too low (side -1) or too high (+1)."""
    q = band.quantity
    low = side < 0
    if q == "travel_speed":
        return "speed up" if low else "slow down"
    if q == "ctwd":
        return "lengthen the arc" if low else "shorten the arc"
    if q == "aim":
        return "aim left" if low else "aim right"
    if q == "work_angle":
        return "raise the handle" if low else "lower the handle"
    if q == "travel_angle":
        if band.target >= 0:  # push procedures
            return "more push angle" if low else "less push"
        return "less drag angle" if low else "more drag angle"  # drag (SMAW): angle < 0
    raise KeyError(q)


_GLYPH = {"aim": {+1: "←", -1: "→"}}


def band_state_of(band: Band, value, near_fraction: float = 0.25) -> str:
    """ "in" inside [low, high]; "near" within near_fraction·width outside it; "out" beyond (or NaN)."""
    v = float(value)
    if not np.isfinite(v):
        return "out"
    if band.low <= v <= band.high:
        return "in"
    m = near_fraction * band.width
    if band.low - m <= v <= band.high + m:
        return "near"
    return "out"


def arrow_of(band: Band, value) -> dict:
    """Dashboard arrow: direction (+1 increase / -1 decrease / 0), a glyph and the advice text."""
    v = float(value)
    if not np.isfinite(v) or band.low <= v <= band.high:
        return {"direction": 0, "glyph": "", "message": ""}
    side = -1 if v < band.low else +1
    direction = -side
    glyph = _GLYPH.get(band.quantity, {+1: "↑", -1: "↓"})[direction]
    return {"direction": direction, "glyph": glyph, "message": advice(band, side)}


@dataclass
class _QState:
    active: int = 0  # 0 in band, -1 low alert, +1 high alert
    pending: int = 0
    since: float = 0.0


@dataclass
class FeedbackTracker:
    """Per-sample feedback with hysteresis.  ``update(t, row) -> list[Event]``.

    ``row`` maps quantity names ("travel_speed") or estimates.csv columns
    ("travel_speed_mm_s") to values in deg / mm / mm/s; an optional ``arc_on``
    entry gates it.  State is a plain dict (``get_state``/``set_state``), so a
    split run equals an unsplit one.
    """

    procedure: Procedure | str
    settings: FeedbackSettings = field(default_factory=FeedbackSettings)
    _state: dict = field(default_factory=dict, init=False, repr=False)

    def __post_init__(self):
        self.procedure = load_procedure(self.procedure)
        if self.settings is None:
            self.settings = FeedbackSettings()
        self.reset()

    def reset(self):
        self._state = {q: _QState() for q in self.procedure.bands}

    def get_state(self) -> dict:
        return {q: (s.active, s.pending, s.since) for q, s in self._state.items()}

    def set_state(self, state: dict):
        self._state = {q: _QState(*state[q]) for q in self.procedure.bands}

    def band_state(self, quantity: str, value) -> str:
        return band_state_of(self.procedure.bands[quantity], value, self.settings.near_fraction)

    def arrow(self, quantity: str, value) -> dict:
        return arrow_of(self.procedure.bands[quantity], value)

    def active(self) -> dict:
        """Current alerts: {quantity: advice} for the quantities out of band now."""
        return {
            q: advice(self.procedure.bands[q], s.active) for q, s in self._state.items() if s.active
        }

    def update(self, t: float, row: dict) -> list[Event]:
        st = self.settings
        values = {}
        for k, v in row.items():
            q = _COLUMN_TO_Q.get(k, k)
            if q in self._state:
                values[q] = v
        if "arc_on" in row and not bool(row["arc_on"]):
            self.reset()
            return []
        out: list[Event] = []
        for q, s in self._state.items():
            if q not in values:
                continue
            v = float(values[q]) if values[q] is not None else float("nan")
            if not np.isfinite(v):
                s.pending = 0
                continue
            b = self.procedure.bands[q]
            w = b.width
            side = (
                -1
                if v < b.low - st.enter_margin * w
                else (+1 if v > b.high + st.enter_margin * w else 0)
            )
            if s.active:
                back = (
                    v >= b.low + st.exit_margin * w
                    if s.active < 0
                    else v <= b.high - st.exit_margin * w
                )
                if back:
                    s.active, s.pending = 0, 0
                    out.append(Event(t, q, "ok", f"{q.replace('_', ' ')} back in band", 0, v))
                    continue
                continue  # still out (or inside the exit margin): no new event
            if side == 0:
                s.pending = 0
                continue
            if s.pending != side:
                s.pending, s.since = side, t
            if t - s.since >= st.dwell_s:
                s.active, s.pending = side, 0
                out.append(Event(t, q, "correct", advice(b, side), -side, v))
        return out


def events(
    estimates_df, procedure, settings: FeedbackSettings | None = None, arc_mask=None
) -> list[Event]:
    """Offline: run :class:`FeedbackTracker` over every row; ``t`` in s from the first row."""
    proc = load_procedure(procedure)
    tr = FeedbackTracker(proc, settings or FeedbackSettings())
    t = times_s(estimates_df)
    mask = _arc_on(estimates_df, proc) if arc_mask is None else np.asarray(arc_mask, dtype=bool)
    cols = {
        q: estimates_df[b.column].to_numpy(dtype=float)
        for q, b in proc.bands.items()
        if b.column in estimates_df.columns
    }
    out: list[Event] = []
    for k in range(len(t)):
        row = {q: c[k] for q, c in cols.items()}
        row["arc_on"] = bool(mask[k])
        out.extend(tr.update(float(t[k]), row))
    return out
