"""V1 calibration against OpenCV's published numbers on its own sample views; CLI and files."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from weldsense.errors import CalibrationError
from weldsense.vision import calibration as C

# OpenCV's Python calibration test on samples/data/left*.jpg (see ../shared/data/README.md)
OPENCV_RMS = 0.196334638034
OPENCV_K = np.array([[532.80992189, 0.0, 342.4952186], [0.0, 532.93346422, 233.8879292], [0.0, 0.0, 1.0]])
OPENCV_DIST = np.array([-0.281325576, 0.0291130406, 0.0012123433, -0.000140825372, 0.154865844])


@pytest.fixture(scope="module")
def left_views(shared_data):
    files = sorted((shared_data / "calib" / "opencv-left").glob("left*.jpg"))
    assert len(files) == 13
    return files


@pytest.fixture(scope="module")
def left_result(left_views):
    return C.calibrate(left_views, (9, 6), 1.0)


def test_matches_opencv_published_numbers(left_result):
    r = left_result
    assert abs(r.rms - OPENCV_RMS) < 0.01
    assert np.abs(r.camera.K - OPENCV_K).sum() < 10
    assert np.abs(r.camera.dist - OPENCV_DIST).sum() < 0.05
    assert len(r.used) == 13 and r.rejected == []
    assert r.per_view_errors.shape == (13,)
    # the overall RMS is the pooled per-view RMS (all views have 54 corners)
    assert np.sqrt(np.mean(r.per_view_errors**2)) == pytest.approx(r.rms, rel=1e-6)


def test_square_size_scales_only_the_extrinsics(left_views, left_result):
    r = C.calibrate(left_views[:6], (9, 6), 0.025)
    r1 = C.calibrate(left_views[:6], (9, 6), 1.0)
    np.testing.assert_allclose(r.camera.K, r1.camera.K, rtol=1e-6)
    np.testing.assert_allclose(r.tvecs[0], 0.025 * r1.tvecs[0], rtol=1e-5)


def test_rejects_views_without_board_and_lists_them(left_views):
    blank = np.full((480, 640), 128, np.uint8)
    r = C.calibrate([*left_views[:4], blank], (9, 6), 0.025, names=[*map(str, left_views[:4]), "blank"])
    assert r.rejected == ["blank"]
    assert len(r.used) == 4


def test_too_few_views_is_a_clear_error(left_views):
    blank = np.full((480, 640), 128, np.uint8)
    with pytest.raises(CalibrationError, match="only 2 of 3 views"):
        C.calibrate([left_views[0], left_views[1], blank], (9, 6), 0.025)


def test_yaml_roundtrip_readable_by_opencv(tmp_path, left_result):
    p = C.write_opencv_yaml(tmp_path / "camera.yaml", left_result)
    fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_READ)
    np.testing.assert_allclose(fs.getNode("camera_matrix").mat(), left_result.camera.K)
    np.testing.assert_allclose(fs.getNode("distortion_coefficients").mat().ravel(), left_result.camera.dist)
    assert int(fs.getNode("image_width").real()) == 640 and int(fs.getNode("image_height").real()) == 480
    assert fs.getNode("avg_reprojection_error").real() == pytest.approx(left_result.rms)
    assert fs.getNode("per_view_reprojection_errors").mat().size == 13
    fs.release()
    cam = C.read_opencv_yaml(p)
    np.testing.assert_allclose(cam.K, left_result.camera.K)


def _cli(capsys, *argv):
    from weldsense.cli import main

    code = main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_cli_calibrate_writes_yaml_and_refuses_overwrite(tmp_path, shared_data, capsys):
    glob = str(shared_data / "calib" / "opencv-left" / "left*.jpg")
    out = tmp_path / "camera.yaml"
    argv = ["calibrate", "--images", glob, "--square-mm", "25", "--out", str(out), "--debug-dir", str(tmp_path / "dbg")]
    code, so, se = _cli(capsys, *argv)
    assert code == 0, se
    assert "RMS 0.19" in so
    assert C.read_opencv_yaml(out).width == 640
    assert len(list((tmp_path / "dbg").glob("corners_*.png"))) == 13
    code, so, se = _cli(capsys, *argv)
    assert code == 2 and "exists" in se and len(se.strip().splitlines()) == 1
    code, so, se = _cli(capsys, "calibrate", "--images", str(tmp_path / "none*.png"))
    assert code == 2 and "no file matches" in se


def test_cli_help_has_example(capsys):
    from weldsense.cli import main

    with pytest.raises(SystemExit) as e:
        main(["calibrate", "--help"])
    assert e.value.code == 0
    text = capsys.readouterr().out
    assert "example:" in text and "--plane-origin" in text
