"""The estimator-side IMU error model (I3) against the simulator's generator."""

import numpy as np
import pytest

from weldsense.errors import ConfigError
from weldsense.imu.calibration import ImuCalibration
from weldsense.imu.sensor_model import ImuNoise, SensorModel


def test_correct_inverts_the_simulators_error_model():
    from weldsense.sim.imu_model import ImuErrorModel

    rng = np.random.default_rng(0)
    S_w = np.eye(3) + 0.01 * rng.normal(size=(3, 3))
    S_a = np.eye(3) + 0.01 * rng.normal(size=(3, 3))
    gen = ImuErrorModel(
        S_w=S_w, S_a=S_a, b_w=np.array([0.01, -0.02, 0.005]), b_a=np.array([0.1, -0.05, 0.2])
    )
    w = rng.normal(size=(50, 3))
    f = rng.normal(size=(50, 3)) + [0, 0, 9.81]
    gyr, acc, _, _ = gen.apply(w, f, 0.005, np.random.default_rng(1))
    model = SensorModel(ImuCalibration(gen.b_w, gen.b_a, np.linalg.inv(S_a), np.linalg.inv(S_w)))
    w2, f2 = model.correct(gyr, acc)
    np.testing.assert_allclose(w2, w, atol=1e-12)
    np.testing.assert_allclose(f2, f, atol=1e-12)
    g3, a3 = model.predict_measurement(w, f)
    np.testing.assert_allclose(g3, gyr, atol=1e-12)
    np.testing.assert_allclose(a3, acc, atol=1e-12)


def test_noise_from_sensor_and_covariances():
    from weldsense.session.model import ImuSensor

    n = ImuNoise.from_sensor(
        ImuSensor(gyroscope_noise_density=1e-4, accelerometer_noise_density=2e-3)
    )
    sw, sa = n.sigmas(400.0)
    assert sw == pytest.approx(2e-3) and sa == pytest.approx(4e-2)
    R = n.measurement_covariance(400.0)
    np.testing.assert_allclose(np.diag(R), [sw**2] * 3 + [sa**2] * 3)
    assert n.bias_process_covariance(2.0)[0, 0] == pytest.approx(2 * n.gyro_random_walk**2)
    # the per-sample σ is what a simulated white noise of that density shows
    from weldsense.sim.imu_model import ImuErrorModel

    gen = ImuErrorModel(gyro_noise_density=1e-4, acc_noise_density=2e-3)
    gyr, acc, _, _ = gen.apply(
        np.zeros((20000, 3)), np.zeros((20000, 3)), 1 / 400.0, np.random.default_rng(2)
    )
    assert gyr.std() == pytest.approx(sw, rel=0.02) and acc.std() == pytest.approx(sa, rel=0.02)
    with pytest.raises(ConfigError, match="acc_noise_density"):
        ImuNoise(acc_noise_density=-1.0)
