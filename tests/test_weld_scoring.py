"""Scoring against closed forms, arc-on detection, and scores of truth-built passes."""

import numpy as np
import pandas as pd
import pytest

from weldsense.weld import scoring
from weldsense.weld.arc import arc_on
from weldsense.weld.procedures import load_procedure
from weldsense.weld.synthetic import PassSpec, Shift, synthetic_pass


def _flat(n=1000, fs=100.0):
    t = np.arange(n) / fs
    p = load_procedure("gtaw-flat-butt")
    df = pd.DataFrame({"t_ns": (5_000_000_000 + np.round(t * 1e9)).astype(np.int64)})
    for b in p.bands.values():
        df[b.column] = b.target
    df["arc_on"] = True
    return t, df


def test_closed_form_stats_and_score():
    t, df = _flat()
    x = np.full(t.size, 17.5)
    x[(t >= 3.0) & (t < 4.5)] = 30.0  # 1.5 s above the band
    x[(t >= 7.0) & (t < 7.5)] = 5.0  # 0.5 s below
    df["travel_angle_deg"] = x
    r = scoring.score(df, "gtaw-flat-butt")
    st = r["quantities"]["travel_angle"]
    assert st["pct_in_tolerance"] == pytest.approx(80.0)
    assert st["pct_above"] == pytest.approx(15.0) and st["pct_below"] == pytest.approx(5.0)
    assert st["longest_excursion_s"] == pytest.approx(1.5)
    assert st["n_excursions"] == 2
    assert st["mean"] == pytest.approx(x.mean())
    assert st["std"] == pytest.approx(x.std())
    for q in ("work_angle", "travel_speed", "ctwd", "aim"):
        assert r["quantities"][q]["pct_in_tolerance"] == pytest.approx(100.0)
        assert r["quantities"][q]["longest_excursion_s"] == 0.0
    assert r["score"] == pytest.approx((80 + 4 * 100) / 5)
    assert r["arc_on_s"] == pytest.approx(10.0)


def test_weights_nan_and_arc_mask(tmp_path):
    p = tmp_path / "w.toml"
    p.write_text(
        "[travel_angle]\ntarget = 17.5\nlow = 10\nhigh = 25\nweight = 3\n"
        "[ctwd]\ntarget = 2.4\nlow = 1.6\nhigh = 3.2\n"
    )
    t, df = _flat()
    x = np.full(t.size, 17.5)
    x[t >= 8.0] = 40.0  # last 2 s out
    df["travel_angle_deg"] = x
    c = np.full(t.size, 2.4)
    c[t < 5.0] = np.nan  # CTWD unknown half the time: scored over the known part
    df["ctwd_mm"] = c
    r = scoring.score(df, p)
    assert r["quantities"]["travel_angle"]["pct_in_tolerance"] == pytest.approx(80.0)
    assert r["quantities"]["ctwd"]["pct_in_tolerance"] == pytest.approx(100.0)
    assert r["quantities"]["ctwd"]["time_s"] == pytest.approx(5.0)
    assert r["score"] == pytest.approx((3 * 80 + 100) / 4)
    # arc off over the last 2 s: those samples no longer count
    df["arc_on"] = t < 8.0
    r = scoring.score(df, p)
    assert r["quantities"]["travel_angle"]["pct_in_tolerance"] == pytest.approx(100.0)
    assert r["arc_on_s"] == pytest.approx(8.0)


def test_missing_quantity_is_left_out_of_the_score():
    t, df = _flat()
    df = df.drop(columns=["aim_mm", "ctwd_mm"])
    df["travel_speed_mm_s"] = np.where(t < 5, 3.0, 9.0)  # 50 % in band
    r = scoring.score(df, "gtaw-flat-butt")
    assert r["quantities"]["aim"]["pct_in_tolerance"] is None
    assert r["score"] == pytest.approx((100 + 100 + 50) / 3)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_arc_on_detection_finds_the_pass(seed):
    rng = np.random.default_rng(seed)
    spec = PassSpec(
        duration_s=float(rng.uniform(10, 20)), lead_s=float(rng.uniform(1.5, 3.0)), rate_hz=100
    )
    df = synthetic_pass("gtaw-flat-butt", spec, seed=seed)
    t = (df.t_ns - df.t_ns[0]).to_numpy() * 1e-9
    m = arc_on(df, load_procedure("gtaw-flat-butt"))
    on = np.flatnonzero(m)
    t_on, t_off = df.attrs["t_on_s"], df.attrs["t_off_s"]
    assert abs(t[on[0]] - t_on) < 0.3 and abs(t[on[-1]] - t_off) < 0.3
    assert np.all(m[(t > t_on + 0.3) & (t < t_off - 0.3)])


def test_no_position_means_all_arc_on():
    t, df = _flat()
    df = df.drop(columns=["arc_on"])
    for c in ("ctwd_mm", "travel_speed_mm_s", "aim_mm"):
        df[c] = np.nan
    assert arc_on(df).all()


def test_score_of_a_pass_with_a_known_excursion():
    """A corrected shift of travel angle: the time out of band follows from the exponential."""
    size, tau = 20.0, 2.0
    spec = PassSpec(
        duration_s=30,
        rate_hz=200,
        shifts=[Shift(10.0, "travel_angle", size, tau)],
        noise={},
        tremor_amp_deg=0.0,
    )
    df = synthetic_pass("gtaw-flat-butt", spec, seed=0)
    r = scoring.score(df, "gtaw-flat-butt")
    b = load_procedure("gtaw-flat-butt").bands["travel_angle"]
    # out while target + size·exp(-u/τ) > high  ->  u < τ ln(size / (high - target))
    expect = tau * np.log(size / (b.high - b.target))
    st = r["quantities"]["travel_angle"]
    assert st["longest_excursion_s"] == pytest.approx(expect, abs=0.02)
    assert st["pct_in_tolerance"] == pytest.approx(100 * (1 - expect / r["arc_on_s"]), abs=0.3)
