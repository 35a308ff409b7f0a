"""The IMU mounting estimated by process() when imu0/sensor.yaml has no T_BS."""

import numpy as np
import pytest
import yaml

from weldsense import pipeline
from weldsense.fusion.synthetic import observations_from_sim_truth
from weldsense.geometry import quaternion as quat
from weldsense.session.reader import load_session


@pytest.mark.parametrize("scenario,seed", [("gmaw-marker", 9), ("gtaw-side", 10)])
def test_mounting_estimated_when_sensor_yaml_lacks_it(sim_session, scenario, seed):
    path = sim_session(scenario, seed=seed, duration_s=10.0, mounting_known=False, frames="none")
    s = load_session(path)
    assert s.imu_sensor.T_BS is None
    truth = yaml.safe_load((path / "sim_truth.yaml").read_text())
    R_true = np.array(truth["mounting"]["T_TS"]["data"], float).reshape(4, 4)[:3, :3]
    res = pipeline.process(s, observations=observations_from_sim_truth(s, seed=seed))
    m = res.summary["mounting"]
    assert m["estimated"]
    R = np.array(m["R_TS"])
    axis_err = np.degrees(np.arccos(np.clip((R.T @ [0, 0, 1]) @ (R_true.T @ [0, 0, 1]), -1, 1)))
    if scenario == "gmaw-marker":  # poses show the whole rotation
        assert axis_err < 2.0
        assert np.degrees(quat.angle_between(quat.from_matrix(R), quat.from_matrix(R_true))) < 2.0
    else:  # one image angle per frame: the torch axis in S only (fitted on the IMU's attitude
        # with the tremor's lever accelerations removed; 5.6° off when they were left in)
        assert axis_err < 2.0
    # whatever the mounting error, the fused angles stay close to the truth
    from weldsense.geometry import quantities as Q

    df = res.estimates
    tt = (df.t_ns.to_numpy() - s.t0_ns) * 1e-9
    qt = quat.normalize(np.column_stack([np.interp(tt, s.truth.t, s.truth.q[:, i]) for i in range(4)]))
    m = tt > 3.0
    e = (df.travel_angle_deg.to_numpy() - np.degrees(Q.travel_angle(qt)))[m]
    assert np.sqrt(np.mean(e**2)) < 0.5
    # ... the work angle too, which the side view barely sees: it rests on the mounting
    # (12° RMS off with the axis 5.6° off)
    e = (df.work_angle_deg.to_numpy() - np.degrees(Q.work_angle(qt)))[m]
    assert np.sqrt(np.mean(e**2)) < 1.0
    lat = truth["camera"]["latency_s"]
    assert abs(res.summary["time_offset_s"] - lat) < 0.006  # the lever arm is assumed on the axis here
