"""Welder behaviour (X3) recovered from synthetic passes with known parameters (several seeds)."""

import numpy as np
import pytest

from weldsense.weld import behaviour
from weldsense.weld.synthetic import PassSpec, Shift, synthetic_pass

PROC = "gtaw-flat-butt"


def _rel(est, true):
    return abs(est - true) / abs(true)


def _random_spec(rng):
    return dict(
        weave_freq_hz=float(rng.uniform(0.6, 5.0)),
        weave_amp_mm=float(rng.uniform(1.0, 3.0)),
        tremor_freq_hz=float(rng.uniform(7.0, 11.0)),
        tremor_amp_deg=float(rng.uniform(0.3, 1.0)),
        drift=float(rng.uniform(0.05, 0.2) * rng.choice([-1, 1])),  # travel angle, deg/s
        speed_drift=float(rng.uniform(0.01, 0.03) * rng.choice([-1, 1])),  # mm/s per s
        offset=float(rng.uniform(2.5, 5.0) * rng.choice([-1, 1])),  # work angle, deg
        shift=float(rng.uniform(6.0, 12.0)),
        tau=float(rng.uniform(0.5, 2.0)),
    )


@pytest.mark.parametrize("seed", [11, 12, 13, 14, 15])
def test_recovers_weave_tremor_drift_offset_and_shifts(seed):
    rng = np.random.default_rng(seed)
    p = _random_spec(rng)
    spec = PassSpec(
        duration_s=36,
        rate_hz=200,
        weave_freq_hz=p["weave_freq_hz"],
        weave_amp_mm=p["weave_amp_mm"],
        tremor_freq_hz=p["tremor_freq_hz"],
        tremor_amp_deg=p["tremor_amp_deg"],
        drift_per_s={"travel_angle": p["drift"], "travel_speed": p["speed_drift"]},
        offset={"work_angle": p["offset"]},
        shifts=[
            Shift(12.0, "travel_angle", p["shift"], p["tau"]),
            Shift(24.0, "work_angle", -p["shift"], p["tau"]),
        ],
    )
    df = synthetic_pass(PROC, spec, seed=seed)
    r = behaviour.analyse(df, PROC)
    t_on = df.attrs["t_on_s"]

    w = r["weave"]
    assert w["detected"]
    assert _rel(w["frequency_hz"], p["weave_freq_hz"]) < 0.2
    assert _rel(w["amplitude_mm"], p["weave_amp_mm"]) < 0.2

    tr = r["tremor"]
    assert tr["detected"]
    assert _rel(tr["frequency_hz"], p["tremor_freq_hz"]) < 0.2
    assert _rel(tr["amplitude_deg"], p["tremor_amp_deg"]) < 0.2

    qa, qw, qs = (r["quantities"][k] for k in ("travel_angle", "work_angle", "travel_speed"))
    assert _rel(qa["drift_per_s"], p["drift"]) < 0.2
    assert _rel(qs["drift_per_s"], p["speed_drift"]) < 0.2
    assert _rel(qw["offset"], p["offset"]) < 0.2
    assert qw["habitual_offset"] and not qa["habitual_offset"]
    assert abs(qw["drift_per_s"]) < 0.2 * abs(p["drift"])

    found = {(e["quantity"]) : e for e in r["shifts"]}  # fmt: skip
    assert len(r["shifts"]) == 2, r["shifts"]
    for q, t_s, size in (("travel_angle", 12.0, p["shift"]), ("work_angle", 24.0, -p["shift"])):
        e = found[q]
        assert abs(e["t"] - (t_on + t_s)) < 0.05
        assert _rel(e["size"], size) < 0.2
        assert _rel(e["tau_s"], p["tau"]) < 0.2
        assert _rel(r["quantities"][q]["correction_tau_s"], p["tau"]) < 0.2
    m = r["model"]
    assert _rel(m["weave_freq_hz"], p["weave_freq_hz"]) < 0.2
    assert _rel(m["correction_tau_s"]["travel_angle"], p["tau"]) < 0.2
    assert any("Weave" in f for f in r["findings"]) and any("tremor" in f for f in r["findings"])


@pytest.mark.parametrize("seed", [21, 22, 23])
def test_a_steady_pass_shows_no_behaviour(seed):
    """No weave, tremor, drift, habit or shift is reported where there is none (with wander)."""
    spec = PassSpec(
        duration_s=30, wander={"travel_angle": 0.6, "work_angle": 0.6, "aim": 0.15, "ctwd": 0.05}
    )
    df = synthetic_pass(PROC, spec, seed=seed)
    r = behaviour.analyse(df, PROC)
    assert not r["weave"]["detected"]
    assert not r["tremor"]["detected"]
    assert r["shifts"] == []
    for q, d in r["quantities"].items():
        assert not d["habitual_offset"], q
    assert not any("rose steadily" in f or "fell steadily" in f for f in r["findings"])


@pytest.mark.parametrize("seed", [31, 32])
def test_shifts_with_wander_are_found_and_sized(seed):
    """Band-limited wander (0.05-0.5 Hz) blurs the corrections: shifts are still all found, with
    no false ones; size and τ are looser (their distribution over validation seeds:
    benchmarks/weld_behaviour.py)."""
    rng = np.random.default_rng(seed)
    sh = [Shift(t, q, float(rng.uniform(5, 8) * rng.choice([-1, 1])), float(rng.uniform(0.8, 1.2)))
          for t, q in ((6.0, "travel_angle"), (14.0, "work_angle"), (22.0, "travel_angle"))]  # fmt: skip
    spec = PassSpec(
        duration_s=28,
        wander={"travel_angle": 0.3, "work_angle": 0.3},
        shifts=sh,
        tremor_amp_deg=0.2,
    )
    df = synthetic_pass(PROC, spec, seed=seed)
    r = behaviour.analyse(df, PROC)
    t_on = df.attrs["t_on_s"]
    assert len(r["shifts"]) == 3
    for e, s in zip(r["shifts"], sh, strict=True):
        assert e["quantity"] == s.quantity and abs(e["t"] - (t_on + s.t)) < 0.1
        assert _rel(e["size"], s.size) < 0.3
    taus = [e["tau_s"] for e in r["shifts"]]
    assert _rel(np.median(taus), np.median([s.tau_s for s in sh])) < 0.3


def test_speed_shift_through_the_speed_smoothing():
    """A speed shift is fitted through the 0.5 s causal slope window the speed went through."""
    spec = PassSpec(duration_s=20, shifts=[Shift(8.0, "travel_speed", 1.5, 1.0)], noise={})
    df = synthetic_pass(PROC, spec, seed=3)
    r = behaviour.analyse(df, PROC)
    (e,) = r["shifts"]
    assert e["quantity"] == "travel_speed"
    assert _rel(e["size"], 1.5) < 0.1 and _rel(e["tau_s"], 1.0) < 0.1


def test_ar1_time_constant_closed_form():
    """An AR(1) process with φ = exp(-Δt/τ) gives back τ."""
    rng = np.random.default_rng(5)
    fs, tau = 10.0, 1.5
    phi = np.exp(-1 / fs / tau)
    e = np.zeros(6000)
    for k in range(1, e.size):
        e[k] = phi * e[k - 1] + rng.standard_normal()
    t = np.arange(e.size) / fs
    est_phi, est_tau = behaviour.ar1_time_constant(t, e, rate_hz=fs)
    assert est_phi == pytest.approx(phi, abs=0.01)
    assert _rel(est_tau, tau) < 0.1


def test_short_or_empty_pass():
    df = synthetic_pass(PROC, PassSpec(duration_s=1.0), seed=0)
    r = behaviour.analyse(df, PROC)
    assert r["findings"] and r["shifts"] == []
    df["arc_on"] = False
    r = behaviour.analyse(df, PROC)
    assert "No arc-on" in r["findings"][0]


def test_welder_model_sets_the_feedback_dwell():
    """X3 as a parameter: a welder's correction τ sets how long feedback waits (τ/2, 0.3-1.5 s)."""
    from weldsense.weld.feedback import FeedbackSettings

    spec = PassSpec(
        duration_s=24,
        shifts=[Shift(6.0, "travel_angle", 10.0, 1.6), Shift(15.0, "work_angle", 9.0, 1.6)],
    )
    r = behaviour.analyse(synthetic_pass(PROC, spec, seed=8), PROC)
    m = behaviour.WelderModel.from_dict(r["model"])
    assert _rel(m.shift_tau_s(), 1.6) < 0.2
    st = FeedbackSettings.for_welder(r["model"])
    assert st.dwell_s == pytest.approx(0.5 * m.shift_tau_s())
    assert FeedbackSettings.for_welder({}).dwell_s == 0.3


def test_sudden_shifts_are_not_tremor():
    """A step is broadband; the segment median keeps it out of the 6-12 Hz tremor band."""
    spec = PassSpec(
        duration_s=24,
        shifts=[Shift(6.0, "travel_angle", 12.0, 0.5), Shift(15.0, "work_angle", -12.0, 0.5)],
    )
    r = behaviour.analyse(synthetic_pass(PROC, spec, seed=9), PROC)
    assert not r["tremor"]["detected"]
    assert len(r["shifts"]) == 2
