"""Work plane and camera pose from one chessboard view (METHODS.md V2).

Board -> world convention (the default, used by ``weldsense calibrate --plane``)
---------------------------------------------------------------------------------
The board lies in the **side plane y = 0** of W, the plane the torch moves in,
seen by the camera from the -Y side.  Board point (i s, j s, 0) (OpenCV's corner
order, row by row, ``i`` along a row of ``cols`` corners) maps to

    p_W = origin_W + i s X_W - j s Z_W          (board x -> +X_W, board y -> -Z_W,
                                                 board z = x × y -> +Y_W)

so R_WB = [[1, 0, 0], [0, 0, 1], [0, -1, 0]] and ``origin_W`` is the board's
first inner corner (``--plane-origin X,Y,Z`` in mm).  OpenCV may report a board's
corners in either of two orders (a 180° turn); :func:`orient_corners` picks the
one whose rows run left -> right in the image (camera upright, which the side
view is), so the first corner is the top-left one.

From the view: T_CB by ``cv2.solvePnP`` (iterative, refined by
``cv2.solvePnPRefineLM``), then T_WC = T_WB T_CB⁻¹.  The frontal-parallel map
H_P (V2) is the homography from *undistorted* pixels to metric plane coordinates
(x_W, z_W) (m), from ``cv2.findHomography`` on the undistorted corners;
:meth:`PlaneMap.rectify` undistorts the image and warps it with
``cv2.warpPerspective`` to a metric, frontal-parallel view.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ..errors import CalibrationError
from ..geometry import pose
from ..geometry.camera import CameraModel
from .calibration import board_points, find_corners

#: board axes in W: columns are board x, y, z expressed in W (side plane y = 0, see module doc).
R_WB_SIDE = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


def board_pose_W(origin_W, R_WB=R_WB_SIDE) -> np.ndarray:
    """T_WB: the board's pose in W (origin = first inner corner)."""
    return pose.make(np.asarray(R_WB, float), np.asarray(origin_W, float).ravel())


def orient_corners(corners: np.ndarray, board: tuple[int, int]) -> np.ndarray:
    """Corners reordered (if needed, a 180° turn) so the board rows run left -> right in the image."""
    c = np.asarray(corners, float).reshape(-1, 2)
    cols, rows = board
    grid = c.reshape(rows, cols, 2)
    row_dir = (grid[:, -1] - grid[:, 0]).mean(axis=0)
    if row_dir[0] < 0:
        c = c[::-1].copy()
    return c


@dataclass
class PlaneMap:
    """The side plane seen by a calibrated camera: T_WC and H_P (undistorted px -> (x_W, z_W) m)."""

    camera: CameraModel
    T_WC: np.ndarray
    H_P: np.ndarray
    reprojection_rms: float = float("nan")  # px, of the board corners under T_WC

    def image_to_plane(self, uv) -> np.ndarray:
        """Distorted pixels (N,2) -> plane coordinates (N,2) = (x_W, z_W) in m, via H_P."""
        uv = np.asarray(uv, float).reshape(-1, 1, 2)
        und = cv2.undistortPoints(uv, self.camera.K, self.camera.dist, P=self.camera.K)
        return cv2.perspectiveTransform(und, self.H_P).reshape(-1, 2)

    def rectify(self, image, px_per_m: float = 2000.0, x_range=(-0.05, 0.25), z_range=(-0.02, 0.22)):
        """Frontal-parallel metric view: undistort, then warpPerspective by S H_P.

        Output pixel (c, r) shows the plane point x_W = x_range[0] + c / px_per_m,
        z_W = z_range[1] - r / px_per_m (z up in the picture).
        """
        und = cv2.undistort(image, self.camera.K, self.camera.dist)
        S = np.array([[px_per_m, 0, -x_range[0] * px_per_m], [0, -px_per_m, z_range[1] * px_per_m], [0, 0, 1]])
        size = (int(round((x_range[1] - x_range[0]) * px_per_m)), int(round((z_range[1] - z_range[0]) * px_per_m)))
        return cv2.warpPerspective(und, S @ self.H_P, size)


def plane_from_view(
    camera: CameraModel,
    image: np.ndarray | None = None,
    board: tuple[int, int] = (9, 6),
    square_m: float = 0.025,
    origin_W=(0.0, 0.0, 0.0),
    R_WB=R_WB_SIDE,
    corners: np.ndarray | None = None,
) -> PlaneMap:
    """T_WC and H_P from one view of a board lying in a known plane (see module doc)."""
    if corners is None:
        if image is None:
            raise CalibrationError("plane view: give an image or its corners")
        corners = find_corners(image, board)
        if corners is None:
            raise CalibrationError(f"plane view: no {board[0]}x{board[1]} chessboard found in the image")
    uv = orient_corners(corners, board)
    obj = board_points(board, square_m).astype(float)
    ok, rvec, tvec = cv2.solvePnP(obj, uv, camera.K, camera.dist, flags=cv2.SOLVEPNP_ITERATIVE)
    if not ok:
        raise CalibrationError("plane view: solvePnP failed on the board corners")
    rvec, tvec = cv2.solvePnPRefineLM(obj, uv, camera.K, camera.dist, rvec, tvec)
    proj, _ = cv2.projectPoints(obj, rvec, tvec, camera.K, camera.dist)
    rms = float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - uv) ** 2, axis=1))))
    T_CB = pose.make(cv2.Rodrigues(rvec)[0], tvec.ravel())
    T_WB = board_pose_W(origin_W, R_WB)
    T_WC = T_WB @ pose.inverse(T_CB)
    # H_P: undistorted pixels -> plane (x_W, z_W).  Board (bx, by) -> W (x0 + bx, z0 - by) for
    # the side plane; in general take the W coordinates of the corners along the plane's axes.
    p_W = pose.apply(T_WB, obj)
    plane_xy = p_W[:, [0, 2]]
    und = cv2.undistortPoints(uv.reshape(-1, 1, 2), camera.K, camera.dist, P=camera.K).reshape(-1, 2)
    H, _ = cv2.findHomography(und, plane_xy, 0)
    if H is None:
        raise CalibrationError("plane view: homography is degenerate")
    return PlaneMap(camera=camera, T_WC=T_WC, H_P=H, reprojection_rms=rms)


def ray_plane_y0(camera: CameraModel, uv) -> np.ndarray | None:
    """Point of the side plane y = 0 of W seen at distorted pixel uv (ray-plane intersection)."""
    d, c = camera.ray_world(np.asarray(uv, float).reshape(1, 2))
    return hit_y0(c, d[0])


def hit_y0(c, d) -> np.ndarray | None:
    """The ray c + λ d (λ > 0) meets the plane y = 0 at c + λ d, λ = −c_y / d_y (None: parallel
    or behind); c and d are any three-element sequences."""
    if abs(d[1]) < 1e-12:
        return None
    lam = -c[1] / d[1]
    if lam <= 0:
        return None
    return np.array([c[0] + lam * d[0], 0.0, c[2] + lam * d[2]])


#: above this many mm along the seam per mm the tip is off the side plane (a camera about 6°
#: off square to the seam), ``calibrate --plane`` and the report advise turning it square
TRAVEL_LEAK_ADVICE = 0.1
#: above this many mm in height per mm off the side plane (looking down about 27° on the seam),
#: they advise lowering the camera
HEIGHT_LEAK_ADVICE = 0.5


@dataclass(frozen=True)
class ViewGeometry:
    """How a calibrated camera sees the seam, and what the side-plane model costs there.

    A silhouette tip is put where its ray meets the side plane y = 0; a tip δy off the plane
    (the aim's wander, the torch's lean out of it) is seen there displaced by

        δp = −δy (r_x, r_z) / r_y        (r = P − C, the ray from the camera centre C)

    so ``travel_leak`` = |r_x / r_y| mm along the seam and ``height_leak`` = |r_z / r_y| mm in
    height per mm off the plane: tan(yaw) and, at the seam, tan(look-down) over cos(yaw).  A
    marker's pose measures the depth, so neither applies in marker mode.
    """

    point_W: tuple[float, float, float]  # m, where it is evaluated: the seam below the principal ray's hit
    distance_m: float  # |P − C|
    px_per_mm: float  # image scale there: f̄ / Z_C
    look_down_deg: float  # the ray's angle below horizontal
    yaw_deg: float  # its horizontal angle off square to the seam, + toward the travel direction (+x)
    travel_leak: float  # |r_x / r_y|, mm along the seam per mm off the side plane
    height_leak: float  # |r_z / r_y|, mm in height per mm off the side plane

    def as_dict(self) -> dict:
        return {
            "point_mm": [1000.0 * v for v in self.point_W],
            "distance_mm": 1000.0 * self.distance_m,
            "px_per_mm": self.px_per_mm,
            "look_down_deg": self.look_down_deg,
            "yaw_deg": self.yaw_deg,
            "travel_mm_per_mm_off_plane": self.travel_leak,
            "height_mm_per_mm_off_plane": self.height_leak,
        }

    def describe(self) -> str:
        """One line for a person setting the camera up."""
        x = 1000.0 * self.point_W[0]
        return (f"view of the seam at x {x:.0f} mm: {1000.0 * self.distance_m:.0f} mm away, {self.px_per_mm:.2f} px/mm, "
                f"looking down {self.look_down_deg:.1f}°, {abs(self.yaw_deg):.1f}° off square to the seam; a tip 1 mm off "
                f"the side plane reads {self.travel_leak:.2f} mm along the seam and {self.height_leak:.2f} mm in height")

    def summary(self, marker: bool = False) -> dict:
        """``as_dict`` with the one-line description and, in silhouette mode, the advice (a
        marker's pose measures the tip's depth: no side plane to leak) — summary.json's and
        the live page's ``camera_view``."""
        return {**self.as_dict(), "description": self.describe(), "advice": None if marker else self.advice()}

    def advice(self) -> str | None:
        """What to change where the view leaks much of the tip's wander off the side plane into
        the travel or the height (None: nothing)."""
        tips = []
        if self.travel_leak > TRAVEL_LEAK_ADVICE:
            tips.append(f"the camera looks {abs(self.yaw_deg):.0f}° off square to the seam, so the tip's wander off the "
                        f"seam goes into its position along it ({self.travel_leak:.2f} mm per mm) and the travel speed: "
                        "turn the camera to face the seam square")
        if self.height_leak > HEIGHT_LEAK_ADVICE:
            tips.append(f"the camera looks down {self.look_down_deg:.0f}° on the seam, so the tip's wander off the seam "
                        f"goes into its height ({self.height_leak:.2f} mm per mm) and the CTWD: lower the camera toward "
                        "the work's height")
        return "; ".join(tips) if tips else None


def view_geometry(camera: CameraModel) -> ViewGeometry | None:
    """The view of the seam (the line y = 0, z = 0 of W) below where the principal ray meets
    the side plane (see :class:`ViewGeometry`); None without the camera's pose, or where the
    principal ray does not meet the plane in front of the camera or runs along it."""
    if camera.T_WC is None:
        return None
    hit = ray_plane_y0(camera, [camera.cx, camera.cy])
    if hit is None:
        return None
    p = np.array([hit[0], 0.0, 0.0])
    r = p - camera.T_WC[:3, 3]
    z_c = float(pose.apply(camera.T_CW, p)[2])
    if not (z_c > 0 and abs(r[1]) > 1e-9):
        return None
    dist = float(np.linalg.norm(r))
    return ViewGeometry(
        point_W=(float(p[0]), 0.0, 0.0),
        distance_m=dist,
        px_per_mm=0.5 * (camera.fx + camera.fy) / z_c / 1000.0,
        look_down_deg=float(np.degrees(np.arcsin(np.clip(-r[2] / dist, -1.0, 1.0)))),
        yaw_deg=float(np.degrees(np.arctan2(r[0], abs(r[1])))),
        travel_leak=float(abs(r[0] / r[1])),
        height_leak=float(abs(r[2] / r[1])),
    )
