"""The simulated rig: where the camera stands, how the IMU is mounted on the torch."""

from __future__ import annotations

import numpy as np

from ..geometry import pose
from ..geometry.camera import CameraModel
from .scenarios import Scenario, draw


def _rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _ry(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def look_at(center, target, up=(0.0, 0.0, 1.0)):
    """T_WC of an OpenCV camera at ``center`` looking at ``target`` (x right, y down, z forward)."""
    c = np.asarray(center, dtype=float)
    z = np.asarray(target, dtype=float) - c
    z /= np.linalg.norm(z)
    x = np.cross(z, np.asarray(up, dtype=float))
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return pose.make(np.column_stack([x, y, z]), c)


def mounting(scn: Scenario, rng: np.random.Generator) -> np.ndarray:
    """T_TS: IMU rotated θ about X_T (METHODS.md I2) plus small tilts, at the tail with a lever arm.

    R_TS = Rx(±θ) · Ry(α) · Rz(β),   t_TS = (0, ±lateral, -lever)
    """
    deg = np.pi / 180.0
    roll = draw(rng, scn.mount_roll_deg) * (1.0 if rng.random() < 0.5 else -1.0)
    a = draw(rng, scn.mount_tilt_deg) * (1.0 if rng.random() < 0.5 else -1.0)
    b = draw(rng, scn.mount_tilt_deg) * (1.0 if rng.random() < 0.5 else -1.0)
    lever = draw(rng, scn.lever_arm_m)
    lateral = draw(rng, scn.lever_lateral_m) * (1.0 if rng.random() < 0.5 else -1.0)
    R = _rx(roll * deg) @ _ry(a * deg) @ _rz(b * deg)
    return pose.make(R, [0.0, lateral, -lever])


def camera(scn: Scenario, rng: np.random.Generator, target) -> CameraModel:
    """A camera on the -Y side looking along +Y at the side plane y = 0, slightly from above."""
    deg = np.pi / 180.0
    fx = draw(rng, scn.fx_px)
    fy = fx * draw(rng, scn.fy_over_fx)
    cx = scn.width / 2.0 + draw(rng, scn.cx_offset_px)
    cy = scn.height / 2.0 + draw(rng, scn.cy_offset_px)
    dist = [draw(rng, getattr(scn, k)) for k in ("k1", "k2", "p1", "p2", "k3")]
    d = draw(rng, scn.camera_distance_m)
    el = draw(rng, scn.camera_elevation_deg) * deg
    yaw = draw(rng, scn.camera_yaw_deg) * deg
    f = np.array([np.sin(yaw) * np.cos(el), np.cos(yaw) * np.cos(el), -np.sin(el)])
    target = np.asarray(target, dtype=float)
    T_WC = look_at(target - d * f, target)
    return CameraModel.from_intrinsics(fx, fy, cx, cy, dist, scn.width, scn.height, T_WC)


def marker_pose(length: float, radius: float, process: str) -> np.ndarray:
    """T_TM of the marker plate clipped to the torch body, facing -Y_T (the camera side).

    Marker frame (OpenCV ArUco): x right, y up on the printed face, z out of the face.
    x_M = -X_T, y_M = -Z_T (toward the handle), z_M = -Y_T; centre on the body, a few mm
    off the surface, between the nozzle and the glove.
    """
    R = np.column_stack([[-1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, -1.0, 0.0]])
    z = -0.36 * length
    return pose.make(R, [0.0, -(1.2 * radius + 0.004), z])
