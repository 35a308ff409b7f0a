"""The IMU mounting estimated by process() when imu0/sensor.yaml has no T_BS."""

import numpy as np
import pytest
import yaml

from weldsense import pipeline
from weldsense.fusion import FusionSettings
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


@pytest.mark.parametrize("scenario,seed", [("gmaw-marker", 3), ("gtaw-side", 4)])
def test_a_given_mounting_is_checked_against_the_motion(sim_session, scenario, seed, caplog):
    """Where sensor.yaml gives T_BS, process() estimates the mounting all the same and reports
    how far the two put the torch (summary.json mounting.check): the true T_BS agrees to
    within the estimate's own error; one turned by 20° about the torch's x axis (a clip put on
    crooked) is found 20 ± 3° off and named in a warning."""
    s = load_session(sim_session(scenario, seed=seed, duration_s=12.0, frames="none"))
    obs = observations_from_sim_truth(s, seed=seed)
    ok = pipeline.process(s, observations=obs).summary["mounting"]["check"]
    assert ok["estimated"] and ok["agrees"] and ok["axis_disagreement_deg"] < 2.0, ok
    T = np.array(s.imu_sensor.T_BS, float)
    T[:3, :3] = quat.to_matrix(quat.from_rotvec(np.radians(20.0) * np.array([1.0, 0.0, 0.0]))) @ T[:3, :3]
    s.imu_sensor.T_BS = T
    caplog.clear()
    bad = pipeline.process(s, observations=obs).summary["mounting"]["check"]
    assert not bad["agrees"]
    assert abs(bad["axis_disagreement_deg"] - 20.0) < 3.0, bad
    if scenario == "gmaw-marker":
        assert abs(bad["rotation_disagreement_deg"] - 20.0) < 3.0, bad
        assert bad["estimate_sigma_deg"] is not None and bad["allowed_deg"] < 15.0, bad
    else:
        assert bad["rotation_disagreement_deg"] is None  # the roll about the axis is not seen
    assert any("T_BS" in r.getMessage() and r.levelname == "WARNING" for r in caplog.records)
    # the check off: nothing estimated, nothing reported
    off = pipeline.process(s, observations=obs, settings=FusionSettings(mounting_check_deg=0)).summary["mounting"]
    assert "check" not in off


def test_a_mounting_check_that_cannot_fit_does_not_stop_the_processing(sim_session, monkeypatch, caplog):
    from weldsense.fusion import mounting

    s = load_session(sim_session("gtaw-side", seed=4, duration_s=12.0, frames="none"))

    def fail(*a, **k):
        raise ValueError("residuals are not finite in the initial point")

    monkeypatch.setattr(mounting, "estimate_mounting", fail)
    res = pipeline.process(s, observations=observations_from_sim_truth(s, seed=4))
    assert len(res.estimates) == len(s.imu.t)
    assert res.summary["mounting"]["check"] == {"estimated": False, "error": "residuals are not finite in the initial point"}
    assert any("mounting check could not fit" in r.getMessage() for r in caplog.records)


def test_a_fillets_mounting_check_allows_for_its_own_std(sim_session):
    """gtaw-fillet seed 4 (the torch leans 45° toward the camera): the torch axis fitted to the
    silhouette's angles is 16.5° off the true T_BS, which the check called a crooked mounting
    while it knew no std for silhouette fits.  Its std now (the Jacobian's or the jackknife's
    over four stretches of the pass, the larger: 9.9° here) holds the true axis within 3 σ and
    the check agrees (over seven fillet seeds the axis lay within 0.4-2.1 σ)."""
    seed = 4
    s = load_session(sim_session("gtaw-fillet", seed=seed, duration_s=20.0, frames="none"))
    ok = pipeline.process(s, observations=observations_from_sim_truth(s, seed=seed)).summary["mounting"]["check"]
    assert ok["estimated"] and ok["rotation_disagreement_deg"] is None
    assert ok["estimate_sigma_deg"] is not None
    assert ok["axis_disagreement_deg"] <= 3.0 * ok["estimate_sigma_deg"], ok
    assert ok["agrees"], ok
