"""Behaviour and scoring on simulator passes, measured on the truth (truth_estimates), against
the welder parameters the simulator wrote to sim_truth.yaml."""

import numpy as np
import pytest
import yaml

from weldsense.session.reader import load_session
from weldsense.weld import behaviour, scoring, truth_estimates
from weldsense.weld.arc import arc_on, times_s
from weldsense.weld.procedures import load_procedure

# a GMAW weave pass, no camera (truth only), small wander so each behaviour term is identifiable
OVERRIDES = dict(vision_mode="none", duration_s=30.0, wander_angle_deg=0.2, wander_aim_mm=0.1,
                 wander_speed_frac=0.01, wander_ctwd_mm=0.05, tremor_amp_deg=0.6, tremor_freq_hz=9.5,
                 events=())  # fmt: skip


def _load(sim_session, seed):
    path = sim_session("weave", seed=seed, **OVERRIDES)
    session = load_session(path)
    truth = yaml.safe_load((path / "sim_truth.yaml").read_text())["welder"]
    return session, truth_estimates(session), truth


def _rel(est, true):
    return abs(est - true) / abs(true)


@pytest.mark.parametrize("seed", [1, 2, 4, 7])  # the seeds whose passes have an angle shift
def test_behaviour_from_simulator_truth(sim_session, seed):
    session, df, wt = _load(sim_session, seed)
    proc = load_procedure(session.rig.procedure)
    r = behaviour.analyse(df, proc)
    # arc-on found where the simulator's pass is
    m = arc_on(df, proc)
    t = times_s(df)
    assert abs(t[m][0] - wt["t_arc_on_s"]) < 0.2 and abs(t[m][-1] - wt["t_arc_off_s"]) < 0.3
    # weave
    assert r["weave"]["detected"]
    assert _rel(r["weave"]["frequency_hz"], wt["weave_freq_hz"]) < 0.2
    assert _rel(r["weave"]["amplitude_mm"], wt["weave_amp_mm"]) < 0.2
    # tremor: the simulator's tremor is env(t)·Σ_3 sin(...)/√4.5 with env = 1 + 0.3 sin(...)
    # (sim/motion.py), so its RMS is amp·√((1 + 0.3²/2)/3)
    rms_true = wt["tremor_amp_deg"] * np.sqrt((1 + 0.3**2 / 2) / 3)
    rms = np.mean([v["rms_deg"] for v in r["tremor"]["per_angle"].values()])
    assert r["tremor"]["detected"] and _rel(rms, rms_true) < 0.2
    assert abs(r["tremor"]["frequency_hz"] - wt["tremor_freq_hz"]) < 1.5
    # drift (fatigue) and habitual offsets of the angles
    qa, qw = r["quantities"]["travel_angle"], r["quantities"]["work_angle"]
    # (+0.01 deg/s: the wander's slowest components, 0.05 Hz, look like drift over a 25 s pass)
    for est, true in (
        (qa["drift_per_s"], wt["drift_travel_deg_s"]),
        (qw["drift_per_s"], wt["drift_work_deg_s"]),
    ):
        assert abs(est - true) < 0.2 * abs(true) + 0.01
    assert abs(qa["offset"] - wt["habit_travel_deg"]) < 0.2 * abs(wt["habit_travel_deg"]) + 0.3
    assert abs(qw["offset"] - wt["habit_work_deg"]) < 0.2 * abs(wt["habit_work_deg"]) + 0.3
    assert (
        abs(r["quantities"]["ctwd"]["drift_per_s"] - wt["drift_ctwd_mm_s"])
        < 0.2 * abs(wt["drift_ctwd_mm_s"]) + 0.003
    )
    # sudden shifts of the angles: found, sized, and their correction time constant
    chan = {"travel": "travel_angle", "work": "work_angle"}
    angle_shifts = [s for s in wt["shifts"] if s["channel"] in chan]
    assert angle_shifts, "this seed must have an angle shift"
    for s in angle_shifts:
        hits = [
            e
            for e in r["shifts"]
            if e["quantity"] == chan[s["channel"]] and abs(e["t"] - s["t_s"]) < 0.3
        ]
        assert len(hits) == 1, (s, r["shifts"])
        assert _rel(hits[0]["size"], s["size"]) < 0.2
        # the fit models the slip's rise (minimum-jerk, T_r estimated) before the first-order
        # return, so the sim's rise does not bias τ; what is left is the 0.05-0.5 Hz wander
        assert _rel(hits[0]["tau_s"], s["tau_s"]) < 0.2
    # no angle shift where the simulator made none
    for e in r["shifts"]:
        if e["quantity"] in chan.values():
            assert any(abs(e["t"] - s["t_s"]) < 0.3 for s in angle_shifts), e


def test_score_of_a_simulator_pass(sim_session):
    """The score agrees with the time the truth spent in band (checked sample by sample here)."""
    session, df, wt = _load(sim_session, 2)
    proc = load_procedure(session.rig.procedure)
    r = scoring.score(df, proc)
    m = arc_on(df, proc)
    for q, b in proc.bands.items():
        x = df[b.column].to_numpy(float)[m]
        inside = 100.0 * np.mean((x >= b.low) & (x <= b.high))
        assert r["quantities"][q]["pct_in_tolerance"] == pytest.approx(inside, abs=0.05)
    # the weave (2.5 mm) swings beyond the ±2 mm aim band, and arc time ~ the simulator's pass
    assert r["quantities"]["aim"]["pct_in_tolerance"] < 90
    assert r["arc_on_s"] == pytest.approx(wt["t_arc_off_s"] - wt["t_arc_on_s"], abs=0.4)
