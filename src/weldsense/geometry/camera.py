"""Pinhole camera with Brown-Conrady (radial-tangential) distortion, METHODS.md V1.

Intrinsics K = [[fx, s, cx], [0, fy, cy], [0, 0, 1]], distortion in OpenCV order
(k1, k2, p1, p2, k3).  ``T_WC`` is the camera pose in the world (camera -> world),
camera frame in OpenCV convention (x right, y down, z forward).  Re-exported as
``weldsense.vision.CameraModel``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from . import pose


@dataclass
class CameraModel:
    """Intrinsics, distortion, image size and (optionally) the camera's pose in W."""

    K: np.ndarray
    dist: np.ndarray = field(default_factory=lambda: np.zeros(5))
    width: int = 640
    height: int = 480
    T_WC: np.ndarray | None = None

    def __post_init__(self):
        self.K = np.asarray(self.K, dtype=float).reshape(3, 3)
        d = np.zeros(5)
        src = np.asarray(self.dist, dtype=float).ravel()
        d[: min(5, src.size)] = src[:5]
        self.dist = d
        if self.T_WC is not None:
            self.T_WC = np.asarray(self.T_WC, dtype=float).reshape(4, 4)

    # -- construction -------------------------------------------------------------
    @classmethod
    def from_intrinsics(cls, fx, fy, cx, cy, dist=(), width=640, height=480, T_WC=None):
        K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
        return cls(K=K, dist=np.asarray(dist, float), width=width, height=height, T_WC=T_WC)

    @property
    def fx(self):
        return float(self.K[0, 0])

    @property
    def fy(self):
        return float(self.K[1, 1])

    @property
    def cx(self):
        return float(self.K[0, 2])

    @property
    def cy(self):
        return float(self.K[1, 2])

    @property
    def T_CW(self):
        if self.T_WC is None:
            raise ValueError("camera pose T_WC is unknown (no T_WS in cam0/sensor.yaml)")
        return pose.inverse(self.T_WC)

    # -- projection -----------------------------------------------------------------
    def project_camera(self, p_C):
        """Distorted pixel coordinates (N, 2) of points given in the camera frame.

        OpenCV's model, in its own order of operations (so the pixels are
        ``cv2.projectPoints``'s, which also computes a Jacobian nobody here needs, at
        about 20 times the cost):

            x = X / Z,  y = Y / Z  (as X · (1/Z); Z = 0 -> 1),  r² = x² + y²
            x_d = x (1 + k1 r² + k2 r⁴ + k3 r⁶) + 2 p1 x y + p2 (r² + 2 x²)
            y_d = y (1 + k1 r² + k2 r⁴ + k3 r⁶) + p1 (r² + 2 y²) + 2 p2 x y
            u = fx x_d + cx,  v = fy y_d + cy
        """
        p = np.asarray(p_C, dtype=float).reshape(-1, 3)
        z = p[:, 2]
        iz = 1.0 / np.where(z != 0, z, 1.0)
        x = p[:, 0] * iz
        y = p[:, 1] * iz
        r2 = x * x + y * y
        r4 = r2 * r2
        k1, k2, p1, p2, k3 = self.dist
        cdist = 1 + k1 * r2 + k2 * r4 + k3 * (r4 * r2)
        a1 = 2 * x * y
        xd = x * cdist + p1 * a1 + p2 * (r2 + 2 * x * x)
        yd = y * cdist + p1 * (r2 + 2 * y * y) + p2 * a1
        uv = np.empty((len(p), 2))
        uv[:, 0] = xd * self.K[0, 0] + self.K[0, 2]
        uv[:, 1] = yd * self.K[1, 1] + self.K[1, 2]
        return uv

    def project(self, p_W):
        """Distorted pixel coordinates (N, 2) of world points (needs T_WC)."""
        return self.project_camera(pose.apply(self.T_CW, p_W))

    def undistort_points(self, uv):
        """Distorted pixels (N, 2) -> normalised undistorted image coordinates (N, 2)."""
        uv = np.asarray(uv, dtype=float).reshape(-1, 1, 2)
        return cv2.undistortPoints(uv, self.K, self.dist).reshape(-1, 2)

    def ray_world(self, uv):
        """Unit rays (N, 3) in W through distorted pixels, and the camera centre in W."""
        xy = self.undistort_points(uv)
        d_C = np.column_stack([xy, np.ones(len(xy))])
        d_C /= np.linalg.norm(d_C, axis=1, keepdims=True)
        R = self.T_WC[:3, :3]
        return d_C @ R.T, self.T_WC[:3, 3].copy()
