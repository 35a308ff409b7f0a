"""Projecting 3-D polygons through the distorted camera for drawing (with clipping).

Radial distortion folds back far outside the image (the polynomial is not
monotonic), so polygons are clipped in the *undistorted* normalised image plane to
a box a little larger than the image before their (densified) edges go through
:meth:`CameraModel.project_camera`.  Pixel coordinates come out at the
supersampled resolution: u_ss = ss·u + (ss - 1)/2, which keeps the pixel centres
of the final, area-downsampled image where the camera model puts them.
"""

from __future__ import annotations

import numpy as np

from ..geometry import pose
from ..geometry.camera import CameraModel

NEAR = 0.02  # m


def _clip(poly, axis, limit, keep_less):
    """Sutherland-Hodgman against one line x[axis] <= limit (or >=)."""
    out = []
    n = len(poly)
    for i in range(n):
        a, b = poly[i], poly[(i + 1) % n]
        ina = a[axis] <= limit if keep_less else a[axis] >= limit
        inb = b[axis] <= limit if keep_less else b[axis] >= limit
        if ina:
            out.append(a)
        if ina != inb:
            s = (limit - a[axis]) / (b[axis] - a[axis])
            out.append(a + s * (b - a))
    return out


class Projector:
    """Camera-frame geometry -> supersampled pixel polygons ready for cv2.fillPoly."""

    def __init__(self, camera: CameraModel, ss: int = 2):
        self.camera = camera
        self.ss = ss
        self.T_CW = camera.T_CW
        self.center_W = camera.T_WC[:3, 3].copy()
        # normalised-plane box: the image border undistorted, 15 % margin, kept inside the
        # radius where the distortion polynomial is still monotonic
        w, h = camera.width, camera.height
        border = np.concatenate(
            [
                np.column_stack([np.linspace(0, w, 50), np.zeros(50)]),
                np.column_stack([np.linspace(0, w, 50), np.full(50, h)]),
                np.column_stack([np.zeros(50), np.linspace(0, h, 50)]),
                np.column_stack([np.full(50, w), np.linspace(0, h, 50)]),
            ]
        )
        xy = camera.undistort_points(border)
        bx, by = 1.15 * np.abs(xy[:, 0]).max(), 1.15 * np.abs(xy[:, 1]).max()
        r = np.linspace(0.0, 3.0, 3001)
        k1, k2, _, _, k3 = camera.dist
        rd = r * (1 + k1 * r**2 + k2 * r**4 + k3 * r**6)
        bad = np.nonzero(np.diff(rd) <= 0)[0]
        r_max = 0.95 * r[bad[0]] if bad.size else 3.0
        scale = min(1.0, r_max / np.hypot(bx, by))
        self.box = (bx * scale, by * scale)

    def to_camera(self, p_W):
        return pose.apply(self.T_CW, p_W)

    def pixels(self, p_C):
        """Camera-frame points (all in front, inside the box) -> supersampled pixels (N, 2)."""
        uv = self.camera.project_camera(p_C)
        return self.ss * uv + 0.5 * (self.ss - 1)

    def inside(self, p_C):
        p = np.asarray(p_C, dtype=float).reshape(-1, 3)
        z = p[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            ok = (z > NEAR) & (np.abs(p[:, 0] / z) < self.box[0]) & (np.abs(p[:, 1] / z) < self.box[1])
        return ok

    def polygon(self, p_C, max_step=0.01):
        """Clip a planar polygon (camera frame) and return its supersampled pixel outline or None."""
        p = np.asarray(p_C, dtype=float)
        if np.all(self.inside(p)):
            pts = list(p)
            # in the normalised plane, to densify
            q = [np.array([a[0] / a[2], a[1] / a[2]]) for a in pts]
        else:
            poly = _clip(list(p), 2, NEAR, keep_less=False)
            if len(poly) < 3:
                return None
            q = [np.array([a[0] / a[2], a[1] / a[2]]) for a in poly]
            bx, by = self.box
            for axis, lim in ((0, bx), (1, by)):
                q = _clip(q, axis, lim, True)
                if len(q) < 3:
                    return None
                q = _clip(q, axis, -lim, False)
                if len(q) < 3:
                    return None
        # densify edges so the distortion bends them
        dense = []
        for i in range(len(q)):
            a, b = q[i], q[(i + 1) % len(q)]
            n = max(1, int(np.ceil(np.linalg.norm(b - a) / max_step)))
            s = np.arange(n)[:, None] / n
            dense.append(a + s * (b - a))
        xy = np.concatenate(dense)
        return self.pixels(np.column_stack([xy, np.ones(len(xy))]))
