"""Across a planned vision dropout the IMU carries the angles: no gap, no jump.

The dropouts scenario's ≥ 2 s occlusion (from sim_truth.yaml) on an ideal tracker
(simulator pixels + noise).  Seed 1 was the debugging seed of the heading fix
(gravity update kept off the heading, ``decouple_heading``); seed 8 was not used.
Before that fix seed 1 ended the occlusion with a +1.13° work-angle error and reached
−1.64° travel error in the later features-lost turn.
"""

import numpy as np
import pytest
import yaml

from weldsense import pipeline
from weldsense.fusion.synthetic import observations_from_sim_truth
from weldsense.geometry import quantities as Q
from weldsense.geometry import quaternion as quat
from weldsense.session.reader import load_session


def _errors(s, df):
    tr = s.truth
    tt = (df.t_ns.to_numpy() - s.t0_ns) * 1e-9
    qt = quat.normalize(np.column_stack([np.interp(tt, tr.t, tr.q[:, i]) for i in range(4)]))
    travel = df.travel_angle_deg.to_numpy() - np.degrees(Q.travel_angle(qt))
    work = df.work_angle_deg.to_numpy() - np.degrees(Q.work_angle(qt))
    return tt, travel, work


@pytest.mark.parametrize("seed", [1, 8])
def test_angles_hold_through_the_planned_dropout(sim_session, seed):
    path = sim_session("dropouts", seed=seed, duration_s=12.0, frames="none")
    s = load_session(path)
    events = yaml.safe_load((path / "sim_truth.yaml").read_text())["vision_events"]
    long = [e for e in events if e["t1_s"] - e["t0_s"] >= 2.0 - 1e-9]
    assert long, events
    res = pipeline.process(s, observations=observations_from_sim_truth(s, seed=seed))
    df = res.estimates
    np.testing.assert_array_equal(df.t_ns.to_numpy(), s.imu.t_ns)  # a row for every IMU sample
    tt, travel, work = _errors(s, df)
    for e in long:
        inside = (tt >= e["t0_s"]) & (tt <= e["t1_s"])
        assert inside.sum() >= 0.9 * (e["t1_s"] - e["t0_s"]) * s.imu.rate_hz
        assert np.isfinite(travel[inside]).all() and np.isfinite(work[inside]).all()
        # the tracker really saw nothing there: vision_ok drops during the dropout
        assert df.vision_ok.to_numpy()[inside].mean() < 0.5
        k = int(np.searchsorted(tt, e["t1_s"]))
        assert abs(travel[k]) < 1.0 and abs(work[k]) < 1.0, (e, travel[k], work[k])


def test_a_camera_lost_for_good_leaves_the_tip_unknown_not_guessed(sim_session):
    """Vision ends at 6 s (the camera unplugged): the angles go on from the IMU to the end; the
    tip coasts on its last velocity for ``tip_coast_max_s`` (3 s) and is then not output —
    no travel speed, CTWD or tip carried on for the rest of the pass."""
    from weldsense.fusion import FusionSettings

    s = load_session(sim_session("dropouts", seed=1, duration_s=12.0, frames="none"))
    obs = [(t, o) for t, o in observations_from_sim_truth(s, seed=1) if t < 6.0]
    t_last = max(t for t, o in obs if o is not None)
    df = pipeline.process(s, observations=obs).estimates
    tt = (df.t_ns.to_numpy() - s.t0_ns) * 1e-9
    assert np.isfinite(df.travel_angle_deg).all() and np.isfinite(df.work_angle_deg).all()
    # the frames' stamps are late by the latency: the last tip's capture is earlier still
    gone = tt > t_last + 3.0 + 0.05
    kept = (tt > 3.0) & (tt < t_last + 2.5 - 0.2)
    for col in ("tip_x_mm", "tip_z_mm", "travel_speed_mm_s", "ctwd_mm"):
        assert df[col][gone].isna().all(), col
        assert np.isfinite(df[col][kept]).all(), col
    # tip_coast_max_s = 0: the coasting tip is output to the end, as before
    old = pipeline.process(s, observations=obs, settings=FusionSettings(tip_coast_max_s=0.0)).estimates
    assert np.isfinite(old.ctwd_mm[gone]).all()
    np.testing.assert_array_equal(old.ctwd_mm[kept].to_numpy(), df.ctwd_mm[kept].to_numpy())


def test_a_long_gap_is_bridged_from_both_ends_not_coasted(sim_session):
    """Vision lost for 4 s mid-pass (frames stamped 4.5-8.5 s, gtaw-side): offline, the smoother bridges the gap from
    the tips at both of its ends, where the causal filter coasts on the velocity it had at
    the start; the output still ends ``tip_coast_max_s`` (3 s) into the gap either way."""
    from weldsense.fusion import FusionSettings

    s = load_session(sim_session("gtaw-side", seed=1, duration_s=12.0, frames="none"))
    obs = [(t, o) for t, o in observations_from_sim_truth(s, seed=1) if not 4.5 <= t < 8.5]
    t_last = max(t for t, o in obs if o is not None and t < 4.5)
    bridged = pipeline.process(s, observations=obs).estimates
    coasted = pipeline.process(s, observations=obs, settings=FusionSettings(tip_smooth_max_gap_s=3.0)).estimates
    tt = (bridged.t_ns.to_numpy() - s.t0_ns) * 1e-9
    px = 1000.0 * np.interp(tt, s.truth.t, s.truth.p[:, 0])
    sp = np.interp(tt, s.truth.t, 1000.0 * Q.travel_speed(s.truth.t, s.truth.p[:, 0]))
    inside = (tt > t_last + 0.2) & (tt < t_last + 2.8)
    gone = (tt > t_last + 3.05) & (tt < 8.3)
    for df in (bridged, coasted):
        assert df.tip_x_mm[gone].isna().all() and np.isfinite(df.tip_x_mm[inside]).all()

    def rms(e):
        return float(np.sqrt(np.mean(np.square(e[inside]))))

    e_b, e_c = rms(bridged.tip_x_mm.to_numpy() - px), rms(coasted.tip_x_mm.to_numpy() - px)
    s_b, s_c = rms(bridged.travel_speed_mm_s.to_numpy() - sp), rms(coasted.travel_speed_mm_s.to_numpy() - sp)
    # (seeds 1-5: tip x 0.16-0.69 mm bridged against 0.85-2.6 coasted, speed 0.14-0.65
    # against 0.45-1.40 mm/s; seed 1 the closest, 0.81 and 0.90 of the coast's)
    assert e_b < e_c and s_b < s_c, (e_b, e_c, s_b, s_c)
    # the height is bridged over 3 s at most (tip_smooth_max_gap_z_s: a lift-off at a gap's
    # end bends a long cubic far below the truth): across this gap it is the coast's
    np.testing.assert_array_equal(bridged.tip_z_mm[inside].to_numpy(), coasted.tip_z_mm[inside].to_numpy())
