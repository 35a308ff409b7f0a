"""Feedback events: hysteresis, dwell, messages, band states; offline equals the live loop."""

import numpy as np
import pytest

from weldsense.weld.feedback import FeedbackSettings, FeedbackTracker, advice, events
from weldsense.weld.procedures import load_procedure
from weldsense.weld.synthetic import PassSpec, Shift, synthetic_pass

FS = 100.0


def _run(tr, t, x, q="travel_speed"):
    out = []
    for tk, xk in zip(t, x, strict=True):
        out += tr.update(float(tk), {q: float(xk)})
    return out


def test_dwell_and_exit_margin():
    p = load_procedure("gtaw-flat-butt")  # speed 2..5 mm/s
    st = FeedbackSettings(dwell_s=0.5, exit_margin=0.1)
    tr = FeedbackTracker(p, st)
    t = np.arange(0, 10, 1 / FS)
    x = np.full(t.size, 3.0)
    x[(t >= 2.0) & (t < 2.3)] = 6.0  # 0.3 s spike: shorter than the dwell, no event
    x[(t >= 4.0) & (t < 6.0)] = 6.0  # too fast for 2 s
    x[(t >= 6.0) & (t < 7.0)] = 4.9  # back inside but not past the exit margin (5 - 0.3)
    ev = _run(tr, t, x)
    assert [e.kind for e in ev] == ["correct", "ok"]
    assert ev[0].message == "slow down" and ev[0].direction == -1
    assert ev[0].t == pytest.approx(4.5, abs=1.5 / FS)
    assert ev[1].t == pytest.approx(7.0, abs=1.5 / FS)


def test_no_chatter_on_the_band_edge():
    p = load_procedure("gtaw-flat-butt")
    tr = FeedbackTracker(p, FeedbackSettings(dwell_s=0.3))
    t = np.arange(0, 20, 1 / FS)
    rng = np.random.default_rng(4)
    x = 5.0 + 0.2 * rng.standard_normal(t.size)  # noisy, hovering on the upper edge
    ev = _run(tr, t, x)
    assert len(ev) <= 2  # at most one alert and its end, never a flood


@pytest.mark.parametrize(
    "proc,q,value,msg",
    [
        ("gtaw-flat-butt", "travel_speed", 1.0, "speed up"),
        ("gtaw-flat-butt", "travel_speed", 8.0, "slow down"),
        ("gtaw-flat-butt", "travel_angle", 2.0, "more push angle"),
        ("gtaw-flat-butt", "travel_angle", 35.0, "less push"),
        ("gtaw-flat-butt", "ctwd", 5.0, "shorten the arc"),
        ("gtaw-flat-butt", "ctwd", 0.5, "lengthen the arc"),
        ("gtaw-flat-butt", "aim", 3.0, "aim right"),
        ("gtaw-flat-butt", "aim", -3.0, "aim left"),
        ("gmaw-fillet", "work_angle", 25.0, "raise the handle"),
        ("gmaw-fillet", "work_angle", 65.0, "lower the handle"),
        ("smaw-flat-butt", "travel_angle", -40.0, "less drag angle"),
        ("smaw-flat-butt", "travel_angle", -2.0, "more drag angle"),
    ],
)
def test_messages_and_arrows(proc, q, value, msg):
    tr = FeedbackTracker(proc, FeedbackSettings(dwell_s=0.0))
    ev = tr.update(0.0, {q: value})
    assert [e.message for e in ev] == [msg]
    b = tr.procedure.bands[q]
    a = tr.arrow(q, value)
    assert a["message"] == msg
    assert a["direction"] == (1 if value < b.low else -1)
    assert tr.active() == {q: msg}
    assert tr.band_state(q, value) == "out"
    assert tr.band_state(q, b.target) == "in" and tr.arrow(q, b.target)["direction"] == 0
    near = b.high + 0.1 * b.width
    assert tr.band_state(q, near) == "near"
    assert tr.band_state(q, float("nan")) == "out"


def test_aim_sign_follows_the_world_frame():
    """+Y is the welder's left looking along travel (X forward, Z up): a tip at +Y must move right."""
    b = load_procedure("gmaw-flat-butt").bands["aim"]
    assert np.allclose(
        np.cross([1, 0, 0], [0, 1, 0]), [0, 0, 1]
    )  # X x Y = Z: Y is left of X seen from above
    assert advice(b, +1) == "aim right"


def test_arc_off_clears_and_columns_accepted():
    tr = FeedbackTracker("gtaw-flat-butt", FeedbackSettings(dwell_s=0.0))
    assert tr.update(0.0, {"travel_speed_mm_s": 9.0})[0].message == "slow down"
    assert tr.update(0.1, {"travel_speed_mm_s": 9.0, "arc_on": False}) == []
    assert tr.active() == {}
    assert tr.update(0.2, {"travel_speed_mm_s": 9.0})[0].message == "slow down"


def test_offline_events_equal_live_loop_and_split_state():
    spec = PassSpec(
        duration_s=20,
        rate_hz=100,
        shifts=[Shift(5, "travel_angle", 15, 1.0), Shift(12, "ctwd", -2.0, 1.5)],
    )
    df = synthetic_pass("gtaw-flat-butt", spec, seed=2)
    ev = events(df, "gtaw-flat-butt")
    msgs = [e.message for e in ev if e.kind == "correct"]
    assert "less push" in msgs and "lengthen the arc" in msgs
    t_less = [e.t for e in ev if e.message == "less push"][0]
    assert t_less == pytest.approx(df.attrs["t_on_s"] + 5 + 0.5, abs=0.05)  # shift time + dwell
    # the same, live, split in two with the state saved and restored
    from weldsense.weld.arc import arc_on, times_s

    t = times_s(df)
    m = arc_on(df, load_procedure("gtaw-flat-butt"))
    cols = {"travel_angle_deg", "work_angle_deg", "travel_speed_mm_s", "ctwd_mm", "aim_mm"}
    rows = [dict({c: df[c].iloc[k] for c in cols}, arc_on=bool(m[k])) for k in range(len(df))]
    a = FeedbackTracker("gtaw-flat-butt")
    half = len(rows) // 2
    live = []
    for k in range(half):
        live += a.update(float(t[k]), rows[k])
    b = FeedbackTracker("gtaw-flat-butt")
    b.set_state(a.get_state())
    for k in range(half, len(rows)):
        live += b.update(float(t[k]), rows[k])
    assert live == ev


def test_bad_settings_rejected():
    from weldsense.errors import ConfigError

    with pytest.raises(ConfigError, match="dwell_s"):
        FeedbackSettings(dwell_s=-1.0)
