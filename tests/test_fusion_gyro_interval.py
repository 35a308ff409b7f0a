"""Gyro sample k as the mean rate over (t_{k-1}, t_k] (gyro_interval_mean = 1) integrates exactly.

Closed form: a rotation about a fixed axis (world up) with ω(t) = a + b t turns by
∫ω dt = a T + b T²/2.  Samples holding each interval's mean rate integrate to it
exactly with ω_k alone; the trapezoid (ω_{k-1} + ω_k)/2 lags by half a sample (b Δt/2
per step).  Gravity carries no heading information and the heading-decoupled gravity
update leaves this rotation alone; the rest detector is switched off (rest_gyr_std = 0).
"""

import numpy as np
import pytest

from weldsense.fusion.estimator import FusionEstimator
from weldsense.fusion.settings import FusionSettings


def _yaw_after(interval_mean, a=0.3, b=0.8, rate=200.0, T=2.0):
    t = np.arange(0.0, T + 0.5 / rate, 1.0 / rate)
    w_mean = np.empty_like(t)
    w_mean[0] = a
    w_mean[1:] = a + b * 0.5 * (t[1:] + t[:-1])  # mean of a + b t over (t_{k-1}, t_k]
    est = FusionEstimator(FusionSettings(gyro_interval_mean=interval_mean, rest_gyr_std=0.0), use_vision=False)
    q0 = None
    for k in range(len(t)):
        row = est.update_imu(t[k], np.array([0.0, 0.0, w_mean[k]]), np.array([0.0, 0.0, 9.81]))
        if q0 is None:
            q0 = row[:4].copy()
    q = row[:4]
    # relative rotation q0* ⊗ q is about z: its angle
    w = q0[0] * q[0] + q0[1:] @ q[1:]
    z = q0[0] * q[3] - q[0] * q0[3] + (q0[1] * q[2] - q0[2] * q[1]) * -1.0
    return 2.0 * np.arctan2(z, w), a * T + 0.5 * b * T * T, 1.0 / rate, b, T


def test_interval_mean_samples_integrate_exactly():
    yaw, truth, dt, b, T = _yaw_after(1.0)
    assert yaw == pytest.approx(truth, abs=1e-9)
    yaw_trap, *_ = _yaw_after(0.0)
    # the trapezoid on interval means lags by about b Δt T / 2 (minus the first step)
    assert abs(yaw_trap - truth) > 0.5 * b * dt * T / 2
