"""The attitude filter on simulated welding passes (truth: q_WT ⊗ q_TS and the true gyro bias)."""

from __future__ import annotations

import numpy as np

from weldsense.geometry import quaternion as quat
from weldsense.imu import attitude as att
from weldsense.session.reader import load_session

SIM = dict(vision_mode="none")  # IMU only: fast to simulate


def _truth_q_WS(s):
    return quat.multiply(s.truth.q, quat.from_matrix(s.imu_sensor.T_BS[:3, :3]))


def _inclination_deg(q, ref):
    e = quat.multiply(q, quat.conjugate(ref))
    return np.rad2deg(2 * np.arccos(np.clip(np.sqrt(e[:, 0] ** 2 + e[:, 3] ** 2), 0.0, 1.0)))


def _run(s, **kw):
    # the simulator, like a real IMU, reports in sample k the rotation of [t_k-1, t_k]
    f = att.AttitudeFilter(att.AttitudeSettings(**kw))
    return f.update_batch(s.imu.gyr, s.imu.acc, 1.0 / s.imu.rate_hz)


def test_noisy_biased_imu_tilt_under_one_degree_and_bias_converges_at_rest(sim_session):
    s = load_session(sim_session("gtaw-side", seed=2, **SIM))
    res = _run(s)
    inc = _inclination_deg(res.q, _truth_q_WS(s))
    assert inc.max() < 1.0
    # rest phase at the start (torch on its support): detected, and the bias converges there
    still = np.linalg.norm(np.gradient(s.truth.p, s.truth.t, axis=0), axis=1) < 1e-3
    k_end = int(np.flatnonzero(~still)[0]) - 1  # last sample of the first rest
    assert res.rest[:k_end].any()
    b_true = s.truth.b_w[k_end]
    err = np.linalg.norm(res.bias[k_end] - b_true)
    assert err < 0.5 * np.linalg.norm(b_true)
    assert np.rad2deg(err) < 0.2
    # without bias estimation the tilt is worse
    off = _run(s, motion_bias=False, rest_bias=False)
    assert np.sqrt(np.mean(_inclination_deg(off.q, _truth_q_WS(s)) ** 2)) > np.sqrt(np.mean(inc**2))


def test_ideal_imu_tilt_is_tiny(sim_session):
    s = load_session(sim_session("gtaw-side", seed=2, imu_noise=False, **SIM))
    res = _run(s)
    inc = _inclination_deg(res.q, _truth_q_WS(s))
    # the first sample aligns to one accelerometer reading (hand tremor included); the
    # start-up mean then removes it, and motion accelerations stay out of the gravity filter
    assert inc[0] < 0.5
    assert inc[s.imu.t > 1.0].max() < 0.3, inc[s.imu.t > 1.0].max()


def test_gyro_only_integration_of_ideal_imu_matches_truth(sim_session):
    from weldsense.geometry import quaternion_nb as qnb

    s = load_session(sim_session("gtaw-side", seed=2, imu_noise=False, **SIM))
    q_true = _truth_q_WS(s)
    dt = 1.0 / s.imu.rate_hz
    q = quat.integrate_gyro(q_true[0], s.imu.gyr[1:], dt)
    assert np.rad2deg(quat.angle_between(q, q_true)).max() < 0.01
    q_nb = qnb.integrate_gyro(q_true[0].copy(), np.ascontiguousarray(s.imu.gyr[1:]), dt)
    np.testing.assert_allclose(q_nb, q, atol=1e-12)
    # the filter without any correction is the same strapdown (trailing-interval indexing)
    f = att.AttitudeFilter(
        att.AttitudeSettings(motion_bias=False, rest_bias=False)
    )
    f.update_batch(s.imu.gyr, s.imu.acc, dt)
    st = f.get_state().vector
    q_IS = st[att.S_QG : att.S_QG + 4]  # pure strapdown part, started at identity
    q_rel_true = quat.multiply(quat.conjugate(q_true[0]), q_true[-1])
    assert np.rad2deg(quat.angle_between(q_IS, q_rel_true)) < 0.01
