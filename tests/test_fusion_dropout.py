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
