"""IMU calibration and attitude filter on simulator sessions (truth from sim_truth.yaml / ground truth)."""

from __future__ import annotations

import numpy as np
import yaml

from weldsense.imu.calibration import calibrate_imu
from weldsense.session.reader import load_session

G_SIM = 9.81  # the simulated world's gravity (kinematics.G_W), the user's --gravity


def _upper(C):
    return np.linalg.cholesky(C.T @ C).T


def test_imu_static_calibration_against_sim_truth(sim_session):
    path = sim_session("imu-static", seed=1)
    s = load_session(path)
    truth = yaml.safe_load((path / "sim_truth.yaml").read_text())["imu"]
    c = calibrate_imu(s.imu.gyr, s.imu.acc, s.imu.rate_hz, g=G_SIM)
    assert c.info["positions"] >= 6
    b_true = np.asarray(truth["b_a0_m_s2"])
    assert np.abs(c.acc_bias - b_true).max() < 0.01
    U_true = _upper(np.linalg.inv(np.asarray(truth["S_a"])))
    U = _upper(c.acc_matrix)
    assert np.abs(np.diag(U) / np.diag(U_true) - 1).max() < 0.002
    # the calibrated accelerometer reads g at rest in every orientation
    _, acc = c.apply(s.imu.gyr, s.imu.acc)
    from weldsense.imu.calibration import detect_rest

    rest = detect_rest(s.imu.gyr, s.imu.acc, s.imu.rate_hz)
    assert abs(np.linalg.norm(acc[rest], axis=1).mean() - G_SIM) < 0.005
