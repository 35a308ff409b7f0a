"""IMU calibration (I3-I5): rest detection, static gyro bias, multi-position accelerometer fit."""

from __future__ import annotations

import numpy as np
import pytest

from weldsense.errors import CalibrationError, ConfigError
from weldsense.geometry import quaternion as quat
from weldsense.imu import calibration as cal

G = 9.80665


def static_recording(
    n_pos=12,
    rate=200.0,
    hold=4.0,
    move=2.0,
    seed=0,
    bias_w=(0.01, -0.02, 0.005),
    bias_a=(0.12, -0.08, 0.15),
    noise=True,
):
    """Holds in n_pos orientations (the 6 axis-up/down poses first, then random ones),
    joined by smooth rotations; measured a = S_a f + b_a + noise, ω = S_w ω + b_w + noise."""
    rng = np.random.default_rng(seed)
    S_a = np.eye(3) + np.diag(rng.uniform(-0.02, 0.02, 3))
    S_a += np.triu(rng.uniform(-0.01, 0.01, (3, 3)), 1) + np.tril(
        rng.uniform(-0.01, 0.01, (3, 3)), -1
    )
    six = quat.from_rotvec(
        np.pi / 2 * np.array([[0, 0, 0], [2, 0, 0], [1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0]])
    )
    rnd = rng.normal(size=(max(0, n_pos - 6), 4))
    poses = np.vstack([six, rnd / np.linalg.norm(rnd, axis=1, keepdims=True)])[:n_pos]
    dt = 1.0 / rate
    q_list, rest = [], []
    for i, q in enumerate(poses):
        nh = int(hold * rate)
        q_list.append(np.tile(q, (nh, 1)))
        rest.append(np.ones(nh, bool))
        if i + 1 < len(poses):
            nm = int(move * rate)
            s = np.linspace(0, 1, nm, endpoint=False)
            s = s * s * (3 - 2 * s)
            q_list.append(quat.slerp(np.tile(q, (nm, 1)), np.tile(poses[i + 1], (nm, 1)), s))
            rest.append(np.zeros(nm, bool))
    q = np.vstack(q_list)
    d = quat.multiply(quat.conjugate(q[:-1]), q[1:])
    d = np.where(d[:, :1] < 0, -d, d)
    w = np.vstack([np.zeros((1, 3)), 2 * quat.log(d) / dt])
    f = quat.rotate_inverse(q, np.array([0, 0, G]))
    acc = f @ S_a.T + np.asarray(bias_a)
    gyr = w + np.asarray(bias_w)
    if noise:
        acc = acc + 0.02 * rng.standard_normal(acc.shape)
        gyr = gyr + 0.002 * rng.standard_normal(gyr.shape)
    return dict(
        gyr=gyr,
        acc=acc,
        rate=rate,
        S_a=S_a,
        b_a=np.asarray(bias_a),
        b_w=np.asarray(bias_w),
        rest=np.concatenate(rest),
        q=q,
        w=w,
    )


def upper_factor(C):
    """The upper-triangular U (positive diagonal) with Uᵀ U = Cᵀ C: C up to a rotation."""
    L = np.linalg.cholesky(C.T @ C)
    return L.T


def test_rest_detection_finds_the_holds():
    r = static_recording(seed=1)
    mask = cal.detect_rest(r["gyr"], r["acc"], r["rate"])
    segs = cal.rest_segments(mask, r["rate"], trim_s=0.25)
    assert len(segs) == 12
    # detected rest is truly at rest, and covers most of each hold
    assert not np.any(mask & ~r["rest"])
    assert mask[r["rest"]].mean() > 0.8
    with pytest.raises(ConfigError, match="th_acc"):
        cal.RestSettings(th_acc=0)


def test_static_gyro_bias():
    r = static_recording(seed=2)
    mask = cal.detect_rest(r["gyr"], r["acc"], r["rate"])
    b = cal.static_gyro_bias(r["gyr"], mask)
    np.testing.assert_allclose(b, r["b_w"], atol=1e-4)
    with pytest.raises(CalibrationError, match="no rest"):
        cal.static_gyro_bias(r["gyr"], np.zeros(len(r["gyr"]), bool))


@pytest.mark.parametrize("seed", [3, 4])
def test_multi_position_accelerometer_calibration(seed):
    r = static_recording(seed=seed)
    c = cal.calibrate_imu(r["gyr"], r["acc"], r["rate"], g=G)
    assert c.info["positions"] == 12 and c.info["model"] == "full"
    assert np.abs(c.acc_bias - r["b_a"]).max() < 0.01
    # scale (diagonal of the upper-triangular factor) within 0.2 %, misalignment within 1 mrad
    U_true = upper_factor(np.linalg.inv(r["S_a"]))
    U = upper_factor(c.acc_matrix)
    assert np.abs(np.diag(U) / np.diag(U_true) - 1).max() < 0.002
    assert np.abs(U - U_true).max() < 1e-3
    # calibrated static samples have norm g
    _, acc = c.apply(r["gyr"], r["acc"])
    assert np.abs(np.linalg.norm(acc[r["rest"]], axis=1).mean() - G) < 0.005
    gyr, _ = c.apply(r["gyr"], r["acc"])
    np.testing.assert_allclose(gyr[r["rest"]].mean(axis=0), 0.0, atol=1e-4)


def test_six_positions_fit_bias_and_scale_only():
    r = static_recording(n_pos=6, seed=5)
    r_diag = dict(r)
    c = cal.calibrate_imu(r_diag["gyr"], r_diag["acc"], r["rate"], g=G)
    assert c.info["model"] == "bias+scale" and c.info["positions"] == 6
    assert np.abs(c.acc_bias - r["b_a"]).max() < 0.02
    assert np.allclose(c.acc_matrix, np.diag(np.diag(c.acc_matrix)))
    with pytest.raises(CalibrationError, match="orientations"):
        cal.calibrate_accelerometer(r["acc"][:10:2], g=G)


def test_gyro_scale_from_known_rotation():
    rate, dt = 200.0, 1 / 200.0
    t = np.arange(0, 4, dt)
    s_true = np.array([1.02, 0.985, 1.01])
    rots, gyr = [], []
    for axis in range(3):  # 90° about each axis, smooth profile
        ang = np.pi / 2 * (1 - np.cos(np.pi * t / t[-1])) / 2
        w = np.zeros((len(t), 3))
        w[1:, axis] = np.diff(ang) / dt
        start = sum(len(g) for g in gyr)
        gyr.append(w * s_true + 0.001)
        rv = np.zeros(3)
        rv[axis] = ang[-1]
        rots.append((start + 1, start + len(t), rv))
    gyr = np.vstack(gyr)
    G_ = cal.gyro_scale_from_rotations(gyr, rate, rots, bias=np.full(3, 0.001))
    np.testing.assert_allclose(np.diag(G_), 1 / s_true, rtol=2e-3)


def test_yaml_round_trip_and_errors(tmp_path):
    r = static_recording(seed=6)
    c = cal.calibrate_imu(r["gyr"], r["acc"], r["rate"], g=G)
    p = c.save(tmp_path / "imu.yaml")
    d = cal.load_imu_calibration(p)
    for a, b in (
        (d.gyro_bias, c.gyro_bias),
        (d.acc_bias, c.acc_bias),
        (d.acc_matrix, c.acc_matrix),
    ):
        np.testing.assert_array_equal(a, b)
    assert d.info["positions"] == 12
    bad = tmp_path / "bad.yaml"
    bad.write_text("acc_bias_m_s2: [1, 2]\n")
    with pytest.raises(ConfigError, match="acc_bias_m_s2"):
        cal.load_imu_calibration(bad)
    bad.write_text("acc_bias: [1, 2, 3]\n")
    with pytest.raises(ConfigError, match="unknown key"):
        cal.load_imu_calibration(bad)
    with pytest.raises(ConfigError, match="not found"):
        cal.load_imu_calibration(tmp_path / "nope.yaml")


def _write_session(path, r):
    from weldsense.session.model import ImuSensor, Rig
    from weldsense.session.writer import SessionWriter

    t_ns = (np.arange(len(r["gyr"])) * 1e9 / r["rate"]).astype(np.int64) + 1_000_000_000
    with SessionWriter(path, rig=Rig(), imu_sensor=ImuSensor(rate_hz=r["rate"])) as w:
        w.add_imu(t_ns, r["gyr"], r["acc"])
    return path


def test_cli_calibrate_imu_writes_yaml(tmp_path, capsys):
    from weldsense.cli import main

    r = static_recording(seed=7)
    sess = _write_session(tmp_path / "static", r)
    out = tmp_path / "imu.yaml"
    assert main(["calibrate-imu", str(sess), "--out", str(out)]) == 0
    c = cal.load_imu_calibration(out)
    assert np.abs(c.acc_bias - r["b_a"]).max() < 0.01
    assert "12 orientations" in capsys.readouterr().out
    assert (
        main(["calibrate-imu", str(sess), "--out", str(out)]) == 2
    )  # no overwrite without --force
    assert "exists" in capsys.readouterr().err
    assert main(["calibrate-imu", str(sess), "--out", str(out), "--force"]) == 0
    with pytest.raises(SystemExit) as e:
        main(["calibrate-imu", "--help"])
    assert e.value.code == 0
    assert "example" in capsys.readouterr().out


def test_nine_orientations_fit_bias_and_scale_not_the_full_model():
    """The full model's 9 unknowns from 9 orientations: solved exactly by more than one (b, C)
    with no residual to tell the sensor's (a simulated unit's 9 holds gave C01 = 0.74).  9-11
    orientations fit bias and scale; the full model needs 12 and says so."""
    r = static_recording(n_pos=9, seed=6)
    c = cal.calibrate_imu(r["gyr"], r["acc"], r["rate"], g=G)
    assert c.info["model"] == "bias+scale" and c.info["positions"] == 9
    assert np.abs(c.acc_bias - r["b_a"]).max() < 0.03
    means = np.array([r["acc"][a:b].mean(axis=0) for a, b in cal.rest_segments(r["rest"], r["rate"], 0.25)])
    with pytest.raises(CalibrationError, match="at least 12"):
        cal.calibrate_accelerometer(means, g=G, full=True)


def test_the_full_model_is_symmetric_and_a_fit_that_is_no_sensor_is_refused():
    rng = np.random.default_rng(8)
    u = rng.normal(size=(12, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    u[:6] = np.vstack([np.eye(3), -np.eye(3)])
    b = np.array([0.05, -0.03, 0.08])
    # a sensor 4 % off in scale and 1 % skewed: fitted, C symmetric (the polar factor) and exact
    S = np.diag([1.04, 0.98, 1.01]) + np.array([[0, 0.01, 0], [0, 0, -0.005], [0.008, 0, 0]])
    b_fit, C, rms = cal.calibrate_accelerometer(G * u @ S.T + b, g=G)
    np.testing.assert_allclose(C, C.T, atol=1e-12)
    np.testing.assert_allclose(b_fit, b, atol=1e-6)
    np.testing.assert_allclose(C.T @ C, np.linalg.inv(S).T @ np.linalg.inv(S), atol=1e-6)
    assert rms < 1e-6
    # 30 % off in one axis' scale is no accelerometer: refused, not returned
    with pytest.raises(CalibrationError, match="not a sensor's"):
        cal.calibrate_accelerometer(G * u @ np.diag([1.3, 1.0, 1.0]).T + b, g=G)
