"""V1 + V2 on the simulator's chessboard sessions: intrinsics, T_WC and the homography H_P."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
import yaml

from weldsense.geometry import pose
from weldsense.geometry.camera import CameraModel
from weldsense.vision.calibration import calibrate
from weldsense.vision.plane import R_WB_SIDE, orient_corners, plane_from_view


def _truth(root):
    t = yaml.safe_load((root / "sim_truth.yaml").read_text())
    T_WC = np.array(t["camera"]["T_WC"]["data"]).reshape(4, 4)
    T_WB = np.array(t["T_WB_plane"]["data"]).reshape(4, 4)
    return t, T_WC, T_WB


@pytest.fixture(scope="module", params=[1, 2])
def board_session(request, sim_session):
    root = sim_session("chessboard", seed=request.param, board_views=12)
    frames = sorted((root / "mav0" / "cam0" / "data").glob("*.png"))
    images = [cv2.imread(str(f), cv2.IMREAD_ANYCOLOR) for f in frames]
    return root, images


def test_intrinsics_and_pose_against_truth(board_session):
    root, images = board_session
    t, T_WC, T_WB = _truth(root)
    r = calibrate(images, (9, 6), 0.025)
    fx, fy, cx, cy = t["camera"]["intrinsics"]
    cam = r.camera
    for got, want in ((cam.fx, fx), (cam.fy, fy), (cam.cx, cx), (cam.cy, cy)):
        assert abs(got / want - 1) < 0.005
    # the sim's plane view lies in y = 0 with board x along +X_W, y along -Z_W (our convention)
    np.testing.assert_allclose(T_WB[:3, :3], R_WB_SIDE, atol=1e-9)
    k = t["plane_view_frame"]
    plane = plane_from_view(cam, images[k], (9, 6), 0.025, origin_W=T_WB[:3, 3])
    d = pose.inverse(T_WC) @ plane.T_WC
    assert np.linalg.norm(d[:3, 3]) < 1e-3
    ang = math.degrees(math.acos(np.clip((np.trace(d[:3, :3]) - 1) / 2, -1, 1)))
    assert ang < 0.2
    # H_P: plane points seen through the true camera map back to their (x, z) within 1 mm
    true_cam = CameraModel.from_intrinsics(fx, fy, cx, cy, t["camera"]["distortion_coefficients"], 640, 480, T_WC)
    P = np.array([[x, 0.0, z] for x in np.linspace(-0.06, 0.10, 5) for z in np.linspace(0.04, 0.16, 4)])
    xz = plane.image_to_plane(true_cam.project(P))
    np.testing.assert_allclose(xz, P[:, [0, 2]], atol=1e-3)
    # and the rectified view is metric: 2000 px/m
    rect = plane.rectify(images[k], px_per_m=2000.0)
    assert rect.shape[:2] == (480, 600)


def test_corner_order_is_normalised():
    c = np.array([[x * 10.0, y * 10.0] for y in range(6) for x in range(9)])
    np.testing.assert_array_equal(orient_corners(c[::-1], (9, 6)), c)
    np.testing.assert_array_equal(orient_corners(c, (9, 6)), c)


def test_cli_plane_writes_T_WS_into_the_session(board_session, tmp_path, capsys):
    import shutil

    from weldsense.cli import main
    from weldsense.session.reader import read_camera

    root, _ = board_session
    t, T_WC, T_WB = _truth(root)
    sess = tmp_path / "s"
    shutil.copytree(root, sess)
    (sess / "mav0" / "cam0" / "sensor.yaml").unlink()  # no camera yet: the CLI writes it
    o = T_WB[:3, 3] * 1000
    code = main(["calibrate", "--session", str(sess), "--plane-frame", str(t["plane_view_frame"]),
                 f"--plane-origin={o[0]},{o[1]},{o[2]}", "--out", str(tmp_path / "cam.yaml")])
    assert code == 0, capsys.readouterr().err
    cam = read_camera(sess)
    assert cam is not None and cam.T_WC is not None
    assert np.linalg.norm(cam.T_WC[:3, 3] - T_WC[:3, 3]) < 1e-3
