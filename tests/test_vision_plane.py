"""V1 + V2 on the simulator's chessboard sessions: intrinsics, T_WC and the homography H_P."""

from __future__ import annotations

import math
import re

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
    # and it says how the camera sees the seam: the view of the true camera, within the pose's error
    from weldsense.vision.plane import view_geometry

    line = next(x for x in capsys.readouterr().out.splitlines() if x.startswith("view of the seam"))
    true_cam = CameraModel.from_intrinsics(*t["camera"]["intrinsics"], t["camera"]["distortion_coefficients"], 640, 480, T_WC)
    want = view_geometry(true_cam)
    got = [float(x) for x in re.findall(r"(-?[0-9.]+)(?= mm away|°,| px/mm|° off| mm along| mm in)", line)]
    want = [1000 * want.distance_m, want.px_per_mm, want.look_down_deg, abs(want.yaw_deg), want.travel_leak, want.height_leak]
    # printed to 1 mm, 0.01 px/mm, 0.1°, 0.01; the estimated pose within 1 mm and 0.2°
    assert np.all(np.abs(np.subtract(got, want)) <= [1.5, 0.01, 0.25, 0.25, 0.01, 0.01]), (got, want)


def _looking_at(center, target, dist=(-0.12, 0.08, 0.0, 0.0, 0.01)):
    from weldsense.sim.rig import look_at

    return CameraModel.from_intrinsics(600.0, 601.0, 322.0, 238.0, list(dist), 640, 480, look_at(center, target))


@pytest.mark.parametrize("yaw_deg,height,side", [(0.0, 0.15, -1), (15.0, 0.15, -1), (-8.0, 0.3, -1), (10.0, 0.2, 1)])
def test_view_geometry_against_its_closed_form_and_a_tip_off_the_plane(yaw_deg, height, side):
    """The view of the seam point the principal ray looks at (P on y = 0, z = 0), in closed
    form — from either side of the seam; and what it claims a tip off the side plane costs,
    against the tracker's own cast of that tip's pixel onto the plane."""
    from weldsense.vision.plane import ray_plane_y0, view_geometry

    C = np.array([0.03, side * 0.42, height])
    P = np.array([C[0] + 0.42 * math.tan(math.radians(yaw_deg)), 0.0, 0.0])
    cam = _looking_at(C, P)
    v = view_geometry(cam)
    r = P - C
    np.testing.assert_allclose(v.point_W, P, atol=1e-9)
    assert v.distance_m == pytest.approx(np.linalg.norm(r), rel=1e-9)
    assert v.px_per_mm == pytest.approx(600.5 / np.linalg.norm(r) / 1000.0, rel=1e-9)
    assert v.yaw_deg == pytest.approx(yaw_deg, abs=1e-6)
    assert v.look_down_deg == pytest.approx(math.degrees(math.asin(height / np.linalg.norm(r))), abs=1e-6)
    assert v.travel_leak == pytest.approx(math.tan(math.radians(abs(yaw_deg))), abs=1e-9)
    assert v.height_leak == pytest.approx(height / 0.42, rel=1e-9)
    # a tip 1 mm off the plane (either side), seen through the lens, cast back onto y = 0
    for dy in (0.001, -0.001):
        tip = P + np.array([0.0, dy, 0.0])
        on_plane = ray_plane_y0(cam, cam.project(tip[None])[0])
        moved = on_plane - tip
        assert abs(moved[0]) == pytest.approx(v.travel_leak * 1e-3, abs=2e-6)
        assert abs(moved[2]) == pytest.approx(v.height_leak * 1e-3, rel=0.005)


def test_view_geometry_advice_and_where_it_has_no_answer():
    from weldsense.vision.plane import view_geometry

    square = view_geometry(_looking_at([0.0, -0.42, 0.15], [0.01, 0.0, 0.0]))
    assert square.advice() is None
    yawed = view_geometry(_looking_at([0.0, -0.42, 0.15], [0.42 * math.tan(math.radians(12.0)), 0.0, 0.0]))
    assert "12° off square" in yawed.advice() and "lower" not in yawed.advice()
    high = view_geometry(_looking_at([0.0, -0.30, 0.25], [0.0, 0.0, 0.0]))
    assert "lower the camera" in high.advice() and "off square" not in high.advice()
    assert "looking down 39.8°" in high.describe()
    assert view_geometry(CameraModel.from_intrinsics(600.0, 600.0, 320.0, 240.0, [0.0] * 5, 640, 480)) is None
    # looking away from the side plane: its principal ray never meets it
    assert view_geometry(_looking_at([0.0, -0.42, 0.15], [0.0, -0.9, 0.1])) is None
