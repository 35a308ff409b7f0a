"""Typed, in-memory view of a session folder (DESIGN.md §4), SI units.

Times in memory are float64 seconds from the session start, which is the first
IMU timestamp (``t0_ns``); the files keep int64 nanoseconds on the IMU clock.
Readers and writers live beside this file; nothing here does I/O.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..geometry.camera import CameraModel


@dataclass
class ImuData:
    """IMU samples in the sensor frame S.  t (N,) s, gyr (N,3) rad/s, acc (N,3) m/s²."""

    t: np.ndarray
    gyr: np.ndarray
    acc: np.ndarray
    t_ns: np.ndarray  # (N,) int64, as in the file
    mag: np.ndarray | None = None  # (M,3) µT in S, on its own stamps
    t_mag: np.ndarray | None = None  # (M,) s
    t_mag_ns: np.ndarray | None = None  # (M,) int64, as in mav0/mag0/data.csv

    @property
    def rate_hz(self) -> float:
        if len(self.t) < 2:
            return float("nan")
        return float((len(self.t) - 1) / (self.t[-1] - self.t[0]))


@dataclass
class ImuSensor:
    """mav0/imu0/sensor.yaml: mounting T_BS (= T_TS, IMU pose in the torch frame) and noise."""

    T_BS: np.ndarray | None = None  # None: mounting unknown, to be estimated
    rate_hz: float | None = None
    gyroscope_noise_density: float | None = None  # rad/s/√Hz
    gyroscope_random_walk: float | None = None  # rad/s²/√Hz
    accelerometer_noise_density: float | None = None  # m/s²/√Hz
    accelerometer_random_walk: float | None = None  # m/s³/√Hz
    extra: dict[str, Any] = field(default_factory=dict)


@dataclass
class GroundTruth:
    """state_groundtruth_estimate0: tip p in W (m), q_WT, tip velocity, gyro/acc bias."""

    t: np.ndarray
    t_ns: np.ndarray
    p: np.ndarray  # (N,3)
    q: np.ndarray  # (N,4) q_WT [w,x,y,z]
    v: np.ndarray  # (N,3)
    b_w: np.ndarray  # (N,3) rad/s, in S
    b_a: np.ndarray  # (N,3) m/s², in S
    # Optional per-row flag (e.g. BROAD's "movement": the samples to score), read from
    # state_groundtruth_estimate0/movement.csv; None when absent.  Truth may hold NaN
    # (reference unavailable at that instant, e.g. an optical dropout).
    movement: np.ndarray | None = None  # (N,) bool


@dataclass
class MarkerSpec:
    dictionary: str = "DICT_4X4_50"
    id: int = 7
    size_m: float = 0.030
    T_TM: np.ndarray = field(default_factory=lambda: np.eye(4))  # marker pose in the torch frame


@dataclass
class ElectrodeSpec:
    """weld.yaml ``torch.electrode``: what stands beyond the cup or nozzle (the tracker's tip).

    GTAW: the tungsten (radius, ground point's length); GMAW: the wire stub (point 0).
    A field left None takes the process's usual value (vision.settings.electrode_defaults).
    """

    radius_m: float | None = None  # m, electrode / wire radius
    point_m: float | None = None  # m, length of the ground point (cone to the apex); 0 = blunt
    stickout_max_m: float | None = None  # m, the longest stick-out beyond the cup / nozzle


@dataclass
class Rig:
    """weld.yaml: process, procedure, torch geometry, vision mode."""

    process: str = "GTAW"
    procedure: str = "gtaw-flat-butt"
    torch_length_m: float = 0.20
    torch_radius_m: float = 0.010
    vision_mode: str = "silhouette"
    marker: MarkerSpec | None = None
    welder: str | None = None
    electrode: ElectrodeSpec | None = None  # torch.electrode, None: the process's usual one
    # torch.body_end_to_tip_m: measured on the torch, along its axis from the front of its dark
    # body (the head, where a ceramic cup starts) to the electrode's tip; None: not stated
    body_end_to_tip_m: float | None = None
    extra: dict[str, Any] = field(default_factory=dict)  # keys not listed in DESIGN.md §4


@dataclass
class Session:
    """A loaded session.  ``frames()`` decodes images lazily, in capture order."""

    path: Path
    rig: Rig
    imu: ImuData
    imu_sensor: ImuSensor
    camera: CameraModel | None = None
    frame_t_ns: np.ndarray | None = None  # (F,) int64 cam0 stamps (capture time as received)
    truth: GroundTruth | None = None
    t0_ns: int = 0
    _frame_reader: Any = None  # callable(start, stop) -> iterator of (t, image); set by the reader

    @property
    def frame_t(self) -> np.ndarray:
        """Frame stamps in s from the session start (empty when there is no camera)."""
        if self.frame_t_ns is None:
            return np.zeros(0)
        return (self.frame_t_ns - self.t0_ns).astype(np.float64) / 1e9

    @property
    def n_frames(self) -> int:
        return 0 if self.frame_t_ns is None else len(self.frame_t_ns)

    def frames(self, start: int = 0, stop: int | None = None) -> Iterator[tuple[float, np.ndarray]]:
        """Yield (t, image) with t in s from session start; image uint8 HxW or HxWx3 (BGR)."""
        if self._frame_reader is None:
            return iter(())
        return self._frame_reader(start, stop)
