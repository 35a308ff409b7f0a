"""Chessboard calibration (METHODS.md V1): Zhang's method through OpenCV.

Corners: ``cv2.findChessboardCorners`` (falling back to the sector-based
``cv2.findChessboardCornersSB``), refined with ``cv2.cornerSubPix``.  Intrinsics
and Brown-Conrady distortion (k1, k2, p1, p2, k3) from
``cv2.calibrateCameraExtended``, which also gives each view's RMS reprojection
error.  Views where the board is not found are rejected and listed; fewer than
three usable views raise :class:`weldsense.errors.CalibrationError`.

The result is written as OpenCV FileStorage YAML (``camera_matrix``,
``distortion_coefficients``, ``image_width``, ``image_height``,
``avg_reprojection_error``, ``per_view_reprojection_errors``) that
``cv2.FileStorage`` reads back.  No file I/O happens in :func:`calibrate`
except reading image paths when paths (not arrays) are given.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from ..errors import CalibrationError
from ..geometry.camera import CameraModel

#: cornerSubPix stopping rule: 30 iterations or a move below 0.1 px (OpenCV's own test).
SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 30, 0.1)


@dataclass
class CalibrationResult:
    """What :func:`calibrate` found.  Lengths in metres, errors in pixels."""

    camera: CameraModel
    rms: float  # overall RMS reprojection error (px), as cv2.calibrateCamera returns it
    per_view_errors: np.ndarray  # (V,) RMS reprojection error of each used view (px)
    used: list[str]  # names of the views used, in order
    rejected: list[str]  # names of the views where the board was not found
    rvecs: list[np.ndarray] = field(default_factory=list)  # board -> camera rotation vectors
    tvecs: list[np.ndarray] = field(default_factory=list)  # board -> camera translations (m)
    corners: list[np.ndarray] = field(default_factory=list)  # (N,2) refined corners per used view
    board: tuple[int, int] = (9, 6)
    square_m: float = 0.025


def parse_board(text: str) -> tuple[int, int]:
    """'9x6' -> (9, 6): inner corners per row x per column."""
    try:
        a, b = (int(s) for s in str(text).lower().split("x"))
    except ValueError:
        raise CalibrationError(f"--board {text!r}: expected inner corners as COLSxROWS, e.g. 9x6") from None
    if a < 2 or b < 2:
        raise CalibrationError(f"--board {text!r}: need at least 2x2 inner corners")
    return a, b


def board_points(board: tuple[int, int], square_m: float) -> np.ndarray:
    """Board corner coordinates (N, 3), row by row: point j*cols + i = (i s, j s, 0)."""
    cols, rows = board
    ii, jj = np.meshgrid(np.arange(cols), np.arange(rows))
    p = np.zeros((rows * cols, 3), np.float32)
    p[:, 0] = ii.ravel() * square_m
    p[:, 1] = jj.ravel() * square_m
    return p


def to_gray(image: np.ndarray) -> np.ndarray:
    """uint8 grayscale view of a grayscale or BGR frame."""
    img = np.asarray(image)
    if img.ndim == 3 and img.shape[2] == 3:
        return cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    if img.ndim == 3 and img.shape[2] == 4:
        return cv2.cvtColor(img, cv2.COLOR_BGRA2GRAY)
    if img.ndim == 3 and img.shape[2] == 1:
        return img[:, :, 0]
    if img.ndim != 2:
        raise CalibrationError(f"image of shape {img.shape}: expected HxW or HxWx3")
    if img.dtype != np.uint8:
        img = cv2.normalize(img.astype(np.float32), None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    return img


def find_corners(image: np.ndarray, board: tuple[int, int], win: tuple[int, int] = (5, 5)) -> np.ndarray | None:
    """Refined inner corners (N, 2) float32 in OpenCV's order, or None when not found."""
    gray = to_gray(image)
    found, corners = cv2.findChessboardCorners(gray, board, None)
    if found:
        corners = cv2.cornerSubPix(gray, corners, win, (-1, -1), SUBPIX_CRITERIA)
        return corners.reshape(-1, 2)
    found, corners = cv2.findChessboardCornersSB(gray, board, flags=cv2.CALIB_CB_ACCURACY)
    if found:
        return corners.reshape(-1, 2).astype(np.float32)
    return None


def _load(item, name):
    if isinstance(item, np.ndarray):
        return item
    img = cv2.imread(str(item), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise CalibrationError(f"{name}: cannot read the image (missing or not an image file)")
    return img


def calibrate(
    images,
    board: tuple[int, int] = (9, 6),
    square_m: float = 0.025,
    names: list[str] | None = None,
    flags: int = 0,
    win: tuple[int, int] = (5, 5),
) -> CalibrationResult:
    """Zhang calibration from chessboard views.

    ``images``: arrays (grayscale or BGR uint8) or image paths.  ``board``: inner
    corners (cols, rows).  ``square_m``: square side in metres.  ``flags``: cv2
    calibration flags (0 = fx, fy, cx, cy and k1, k2, p1, p2, k3 all free).
    """
    images = list(images)
    if names is None:
        names = [str(x) if not isinstance(x, np.ndarray) else f"view {i}" for i, x in enumerate(images)]
    obj = board_points(board, square_m)
    obj_pts, img_pts, used, rejected = [], [], [], []
    size = None
    for item, name in zip(images, names, strict=True):
        img = _load(item, name)
        h, w = img.shape[:2]
        if size is None:
            size = (w, h)
        elif size != (w, h):
            raise CalibrationError(f"{name}: image is {w}x{h}, the first view was {size[0]}x{size[1]}")
        c = find_corners(img, board, win)
        if c is None:
            rejected.append(name)
            continue
        obj_pts.append(obj)
        img_pts.append(c.reshape(-1, 1, 2))
        used.append(name)
    if len(used) < 3:
        raise CalibrationError(
            f"only {len(used)} of {len(images)} views show a {board[0]}x{board[1]} board "
            f"(need at least 3); not found in: {', '.join(rejected) or 'none'}"
        )
    rms, K, dist, rvecs, tvecs, _, _, per_view = cv2.calibrateCameraExtended(
        obj_pts, img_pts, size, None, None, flags=flags
    )
    cam = CameraModel(K=K, dist=dist.ravel(), width=size[0], height=size[1])
    return CalibrationResult(
        camera=cam,
        rms=float(rms),
        per_view_errors=np.asarray(per_view, float).ravel(),
        used=used,
        rejected=rejected,
        rvecs=[np.asarray(r, float).ravel() for r in rvecs],
        tvecs=[np.asarray(t, float).ravel() for t in tvecs],
        corners=[p.reshape(-1, 2) for p in img_pts],
        board=tuple(board),
        square_m=float(square_m),
    )


# -- files ---------------------------------------------------------------------------------------
def write_opencv_yaml(path, result: CalibrationResult) -> Path:
    """OpenCV FileStorage YAML of a calibration (readable by cv2.FileStorage)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    cam = result.camera
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    if not fs.isOpened():
        raise CalibrationError(f"{path}: cannot open for writing")
    fs.write("image_width", int(cam.width))
    fs.write("image_height", int(cam.height))
    fs.write("camera_matrix", cam.K)
    fs.write("distortion_coefficients", cam.dist.reshape(1, 5))
    fs.write("avg_reprojection_error", float(result.rms))
    fs.write("per_view_reprojection_errors", np.asarray(result.per_view_errors, float).reshape(-1, 1))
    fs.write("board_width", int(result.board[0]))
    fs.write("board_height", int(result.board[1]))
    fs.write("square_size_m", float(result.square_m))
    fs.release()
    return path


def read_opencv_yaml(path) -> CameraModel:
    """CameraModel from an OpenCV FileStorage YAML written by :func:`write_opencv_yaml` (or OpenCV)."""
    path = Path(path)
    if not path.is_file():
        raise CalibrationError(f"{path}: no such camera file")
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    try:
        K = fs.getNode("camera_matrix").mat()
        d = fs.getNode("distortion_coefficients").mat()
        w = fs.getNode("image_width").real()
        h = fs.getNode("image_height").real()
    finally:
        fs.release()
    if K is None or K.shape != (3, 3):
        raise CalibrationError(f"{path}: camera_matrix missing or not 3x3")
    if d is None:
        d = np.zeros(5)
    return CameraModel(K=K, dist=d.ravel(), width=int(w or 0), height=int(h or 0))
