"""The IMU error model the estimators use (METHODS.md I3).

    ω_meas = S_w ω + b_w + v_w,    a_meas = S_a a + b_a + v_a,
    v ~ N(0, R),  R = diag(σ_w² I₃, σ_a² I₃)

Deterministic part: an :class:`~weldsense.imu.calibration.ImuCalibration`
(b_w, b_a, S_w⁻¹, S_a⁻¹), applied by :meth:`SensorModel.correct`.  Stochastic part:
continuous noise densities (ASL/Kalibr convention, as in mav0/imu0/sensor.yaml);
per-sample standard deviations follow as σ = density · √rate, and the bias random
walks as variance growth per second.  The simulator's generator
(``weldsense.sim.imu_model.ImuErrorModel``) uses the same symbols.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import ConfigError
from .calibration import ImuCalibration


@dataclass
class ImuNoise:
    """Noise densities (SI): gyro rad/s/√Hz, accelerometer m/s²/√Hz, random walks per √s.

    Defaults are a typical consumer MEMS IMU (e.g. BMI/ICM class).
    gyro_bias_sigma: initial gyro bias uncertainty (rad/s, 1σ) before any calibration.
    """

    gyro_noise_density: float = 1.7e-4
    acc_noise_density: float = 2.0e-3
    gyro_random_walk: float = 2.0e-5
    acc_random_walk: float = 3.0e-4
    gyro_bias_sigma: float = np.deg2rad(0.5)

    def __post_init__(self):
        for k in (
            "gyro_noise_density",
            "acc_noise_density",
            "gyro_random_walk",
            "acc_random_walk",
            "gyro_bias_sigma",
        ):
            v = getattr(self, k)
            if not (v >= 0 and np.isfinite(v)):
                raise ConfigError(f"IMU noise: {k} must be a finite number >= 0, got {v!r}")

    @classmethod
    def from_sensor(cls, sensor) -> ImuNoise:
        """From a session's ``ImuSensor`` (mav0/imu0/sensor.yaml); missing values keep the defaults."""
        kw = {}
        for ours, theirs in (
            ("gyro_noise_density", "gyroscope_noise_density"),
            ("acc_noise_density", "accelerometer_noise_density"),
            ("gyro_random_walk", "gyroscope_random_walk"),
            ("acc_random_walk", "accelerometer_random_walk"),
        ):
            v = getattr(sensor, theirs, None)
            if v is not None:
                kw[ours] = float(v)
        return cls(**kw)

    def sigmas(self, rate_hz: float):
        """Per-sample white-noise standard deviations (σ_w rad/s, σ_a m/s²) at a sampling rate."""
        s = np.sqrt(float(rate_hz))
        return self.gyro_noise_density * s, self.acc_noise_density * s

    def measurement_covariance(self, rate_hz: float) -> np.ndarray:
        """R = diag(σ_w² I₃, σ_a² I₃), 6x6 (I3)."""
        sw, sa = self.sigmas(rate_hz)
        return np.diag([sw**2] * 3 + [sa**2] * 3)

    def bias_process_covariance(self, dt: float) -> np.ndarray:
        """Q_b = diag(K_w² I₃, K_a² I₃) · dt: growth of the bias covariance over a step."""
        return np.diag([self.gyro_random_walk**2] * 3 + [self.acc_random_walk**2] * 3) * float(dt)


@dataclass
class SensorModel:
    """Calibration + noise: what an estimator needs to know about its IMU."""

    calibration: ImuCalibration = field(default_factory=ImuCalibration)
    noise: ImuNoise = field(default_factory=ImuNoise)

    def correct(self, gyr, acc):
        """Raw samples -> ω = G (ω_meas − b_w), a = C (a_meas − b_a)."""
        return self.calibration.apply(gyr, acc)

    def predict_measurement(self, omega, f):
        """The noise-free forward model: S_w ω + b_w, S_a f + b_a (S = inverse of the calibration matrices)."""
        c = self.calibration
        S_w = np.linalg.inv(c.gyro_scale)
        S_a = np.linalg.inv(c.acc_matrix)
        return np.asarray(omega, float) @ S_w.T + c.gyro_bias, np.asarray(
            f, float
        ) @ S_a.T + c.acc_bias
