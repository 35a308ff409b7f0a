"""Fusion of IMU and vision: the error-state Kalman filter over q_WT and the gyro bias,
the tip filter, the camera–IMU time offset, the IMU mounting and sensor health (X1)."""

from .estimator import FusionEstimator, FusionOutput, Geometry, observations_to_rows
from .settings import FLAG_NAMES, Flags, FusionSettings

__all__ = ["FusionEstimator", "FusionOutput", "Geometry", "FusionSettings", "Flags", "FLAG_NAMES", "observations_to_rows"]
