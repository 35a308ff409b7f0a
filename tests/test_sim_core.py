"""Simulator truth: the IMU is derived exactly from the trajectory, stamps carry the latency."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import yaml

from weldsense.geometry import quaternion as quat
from weldsense.session.reader import load_session
from weldsense.sim import simulate
from weldsense.sim.imu_model import ImuErrorModel
from weldsense.sim.kinematics import G_W

SHORT = dict(duration_s=5.0, camera_fps=10.0)


def _sim_truth(path):
    return yaml.safe_load((path / "sim_truth.yaml").read_text())


def _T(m):
    return np.asarray(m["data"], float).reshape(m["rows"], m["cols"])


@pytest.fixture(scope="module")
def ideal(sim_session):
    return sim_session("gtaw-side", seed=11, imu_noise=False, imu_rate_hz=1000.0, **SHORT)


def test_noiseless_gyro_integrates_to_truth(ideal):
    s = load_session(ideal)
    T_TS = s.imu_sensor.T_BS
    assert T_TS is not None and not np.allclose(T_TS[:3, :3], np.eye(3), atol=0.1)  # a real mounting rotation
    q_TS = quat.from_matrix(T_TS[:3, :3])
    q_WS = quat.multiply(s.truth.q, q_TS)
    dt = np.diff(s.imu.t)
    q_int = quat.integrate_gyro(q_WS[0], s.imu.gyr[1:], dt)  # sample k covers [t_k-1, t_k]
    err = np.degrees(quat.angle_between(q_int, q_WS))
    assert err.max() < 0.01
    # the test can fail: the mean-rate gyro without the mounting rotation drifts far off
    q_bad = quat.integrate_gyro(s.truth.q[0], s.imu.gyr[1:], dt)
    assert np.degrees(quat.angle_between(q_bad, s.truth.q)).max() > 1.0


def test_noiseless_accelerometer_is_specific_force_with_lever_arm(ideal):
    s = load_session(ideal)
    T_TS = s.imu_sensor.T_BS
    q_TS = quat.from_matrix(T_TS[:3, :3])
    q_WS = quat.multiply(s.truth.q, q_TS)
    r = np.broadcast_to(T_TS[:3, 3], s.truth.p.shape)
    p_S = s.truth.p + quat.rotate(s.truth.q, r)  # IMU origin in W
    h = np.diff(s.truth.t).mean()
    a_W = (p_S[2:] - 2 * p_S[1:-1] + p_S[:-2]) / h**2
    f_S = quat.rotate(quat.conjugate(q_WS[1:-1]), a_W - G_W)
    err = np.abs(f_S - s.imu.acc[1:-1]).max()
    assert err < 0.02
    # without the lever arm the accelerometer would disagree much more (tremor, rotation)
    a_tip = (s.truth.p[2:] - 2 * s.truth.p[1:-1] + s.truth.p[:-2]) / h**2
    f_tip = quat.rotate(quat.conjugate(q_WS[1:-1]), a_tip - G_W)
    assert np.abs(f_tip - s.imu.acc[1:-1]).max() > 10 * err
    # at rest the accelerometer reads gravity: |f| = 9.81
    rest = s.truth.t < 0.25
    assert np.allclose(np.linalg.norm(s.imu.acc[rest], axis=1), 9.81, atol=0.05)


def test_truth_velocity_is_derivative_of_position(ideal):
    s = load_session(ideal)
    t, p, v = s.truth.t, s.truth.p, s.truth.v
    dp = (p[2:] - p[:-2]) / (t[2:] - t[:-2])[:, None]
    assert np.abs(dp - v[1:-1]).max() < 2e-4  # m/s; speeds are ~3 mm/s, tremor ~ 3 mm/s
    assert np.abs(v[:, 0]).max() > 1e-3  # it does move


def test_frame_stamps_carry_the_recorded_latency(sim_session):
    path = sim_session("gtaw-side", seed=5, **SHORT)
    truth = _sim_truth(path)
    lat = truth["camera"]["latency_s"]
    jit = truth["camera"]["frame_jitter_s"]
    assert 0.02 <= lat <= 0.08
    fr = pd.read_csv(path / "mav0/cam0/truth.csv", keep_default_na=False)
    cam = pd.read_csv(path / "mav0/cam0/data.csv")
    assert np.array_equal(fr["t_ns"].to_numpy(), cam.iloc[:, 0].to_numpy())
    d = (fr["t_ns"] - fr["t_capture_ns"]).to_numpy() * 1e-9
    assert np.all(np.abs(d - lat) <= 3 * jit + 1e-9)
    assert abs(d.mean() - lat) < 1e-3
    # capture instants are regular at the frame rate
    dc = np.diff(fr["t_capture_ns"].to_numpy()) * 1e-9
    assert np.allclose(dc, 1 / SHORT["camera_fps"], atol=1e-6)


def test_truth_csv_tip_is_the_projection_of_the_truth_tip(sim_session):
    path = sim_session("gtaw-side", seed=5, **SHORT)
    s = load_session(path)
    fr = pd.read_csv(path / "mav0/cam0/truth.csv", keep_default_na=False)
    tc = (fr["t_capture_ns"].to_numpy() - s.t0_ns) * 1e-9
    p = np.column_stack([np.interp(tc, s.truth.t, s.truth.p[:, k]) for k in range(3)])
    uv = s.camera.project(p)
    assert np.abs(uv - fr[["tip_u", "tip_v"]].to_numpy()).max() < 0.05
    ang = np.arctan2(fr.tip_v - fr.tail_v, fr.tip_u - fr.tail_u)
    assert np.allclose(ang, fr.axis_angle_rad)
    # the torch points down and leans: its image axis is near vertical (pi/2 in image coords)
    assert np.all(np.abs(fr.axis_angle_rad - np.pi / 2) < np.radians(45))


def test_same_seed_same_files_other_seed_other_data(tmp_path):
    kw = dict(duration_s=2.0, camera_fps=5.0)
    a = simulate("gtaw-side", seed=3, out=tmp_path / "a", **kw)
    b = simulate("gtaw-side", seed=3, out=tmp_path / "b", **kw)
    c = simulate("gtaw-side", seed=4, out=tmp_path / "c", **kw)
    files_a = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    files_b = sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file())
    assert files_a == files_b and len(files_a) > 10
    for f in files_a:
        assert (a / f).read_bytes() == (b / f).read_bytes(), f
    imu = "mav0/imu0/data.csv"
    assert (a / imu).read_bytes() != (c / imu).read_bytes()


def test_changing_the_imu_does_not_shift_the_motion_or_frames(tmp_path):
    kw = dict(duration_s=2.0, camera_fps=5.0)
    a = simulate("gtaw-side", seed=3, out=tmp_path / "a", **kw)
    b = simulate("gtaw-side", seed=3, out=tmp_path / "b", gyro_bias_deg_s=1.5, imu_rate_hz=200.0, **kw)
    c = simulate("gtaw-side", seed=3, out=tmp_path / "c", imu_rate_hz=400.0, **kw)
    assert (a / "mav0/imu0/data.csv").read_bytes() != (b / "mav0/imu0/data.csv").read_bytes()
    for f in ("mav0/cam0/truth.csv", "mav0/cam0/data.csv"):
        assert (a / f).read_bytes() == (b / f).read_bytes(), f
    ta, tb = load_session(a).truth, load_session(b).truth
    assert np.array_equal(ta.p, tb.p) and np.array_equal(ta.q, tb.q) and np.array_equal(ta.v, tb.v)
    assert not np.array_equal(ta.b_w, tb.b_w)
    # a different IMU rate samples the same welder motion
    sa, sc = load_session(a), load_session(c)
    assert np.allclose(sc.truth.p[::2], sa.truth.p, atol=1e-12)


def test_error_model_applies_scale_bias_and_noise_densities():
    rng = np.random.default_rng(0)
    S = np.array([[1.01, 0.002, -0.001], [0.003, 0.99, 0.0], [0.0, -0.002, 1.005]])
    m = ImuErrorModel(S_w=S, S_a=S.T, b_w=np.array([0.01, -0.02, 0.03]), b_a=np.array([0.1, 0.0, -0.1]))
    w = rng.standard_normal((500, 3))
    f = rng.standard_normal((500, 3)) + [0, 0, 9.81]
    gyr, acc, bw, ba = m.apply(w, f, 0.005, rng)
    assert np.allclose(gyr, w @ S.T + m.b_w) and np.allclose(acc, f @ S + m.b_a)
    assert np.allclose(bw, m.b_w) and np.allclose(ba, m.b_a)
    # white noise: per-sample std = density / sqrt(dt)
    dt, nd = 0.002, 2e-4
    m2 = ImuErrorModel(gyro_noise_density=nd, acc_noise_density=10 * nd)
    z = np.zeros((40000, 3))
    gyr, acc, _, _ = m2.apply(z, z, dt, rng)
    assert gyr.std() == pytest.approx(nd / np.sqrt(dt), rel=0.03)
    assert acc.std() == pytest.approx(10 * nd / np.sqrt(dt), rel=0.03)
    # temperature drift: the gyro bias moves only while the arc is on
    m3 = ImuErrorModel(gyro_temp_coeff=np.array([1e-3, 0.0, 0.0]), temp_rise_k=40.0, temp_tau_s=10.0)
    arc = np.r_[np.zeros(1000), np.ones(4000)].astype(bool)
    _, _, bw3, _ = m3.apply(np.zeros((5000, 3)), np.zeros((5000, 3)), 0.01, rng, arc_on=arc)
    assert np.all(bw3[:1000, 0] == 0.0)
    assert bw3[-1, 0] == pytest.approx(1e-3 * 40.0 * (1 - np.exp(-40.0 / 10.0)), rel=0.01)


def test_noisy_imu_bias_in_truth_matches_rest_readings(sim_session):
    path = sim_session("gtaw-side", seed=7, **SHORT)
    s = load_session(path)
    rest = s.truth.t < 0.25
    # at rest the gyro reads its bias (plus noise and the tremor of the resting torch)
    assert np.allclose(s.imu.gyr[rest].mean(0), s.truth.b_w[rest].mean(0), atol=0.004)
    assert np.abs(s.truth.b_w).max() > 1e-3  # a bias is there


def test_fixed_latency_and_unknown_mounting_overrides(tmp_path):
    path = simulate("gtaw-side", seed=2, out=tmp_path / "s", duration_s=2.0, camera_fps=5.0, latency_s=0.05,
                    mounting_known=False)
    truth = _sim_truth(path)
    assert truth["camera"]["latency_s"] == 0.05
    s = load_session(path)
    assert s.imu_sensor.T_BS is None  # to be estimated; the truth keeps it
    T = _T(truth["mounting"]["T_TS"])
    assert 20 <= np.degrees(np.arccos((np.trace(T[:3, :3]) - 1) / 2)) <= 45
    assert 0.18 <= -T[2, 3] <= 0.21
