"""The tracker's compiled lens (distortion and its inverse) against OpenCV."""

import cv2
import numpy as np

from weldsense.vision import kernels

K = np.array([[610.0, 0.0, 322.0], [0.0, 605.0, 238.0], [0.0, 0.0, 1.0]])
DIST = np.array([-0.207, 0.032, -0.00048, 0.00034, 0.0173])  # strong barrel, as a cheap USB lens
LENS = (K[0, 0], K[1, 1], K[0, 2], K[1, 2], *DIST)


def test_distortion_equals_opencv():
    rng = np.random.default_rng(2)
    uv = rng.uniform([0.0, 0.0], [640.0, 480.0], (200, 2))
    x = np.linalg.solve(K, np.column_stack([uv, np.ones(len(uv))]).T).T
    ref, _ = cv2.projectPoints(x, np.zeros(3), np.zeros(3), K, DIST)
    got = np.array([kernels.distort_px(u, v, *LENS) for u, v in uv])
    np.testing.assert_allclose(got, ref.reshape(-1, 2), atol=1e-9)


def test_undistortion_inverts_the_distortion_and_matches_opencv():
    rng = np.random.default_rng(3)
    uv = rng.uniform([20.0, 20.0], [620.0, 460.0], (200, 2))
    und = np.array([kernels.undistort_px(u, v, *LENS) for u, v in uv])
    back = np.array([kernels.distort_px(u, v, *LENS) for u, v in und])
    np.testing.assert_allclose(back, uv, atol=1e-8)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-14)
    ref = cv2.undistortPoints(uv.reshape(-1, 1, 2), K, DIST, None, None, K, crit).reshape(-1, 2)
    np.testing.assert_allclose(und, ref, atol=1e-6)



def test_the_compiled_axis_plane_equals_opencvs_undistortion():
    rng = np.random.default_rng(6)
    R = cv2.Rodrigues(np.array([0.3, -1.2, 0.4]))[0]
    for _ in range(20):
        c = rng.uniform([100.0, 80.0], [540.0, 400.0])
        th = rng.uniform(0.0, np.pi)
        e = np.array([np.cos(th), np.sin(th)])
        ends = np.array([c - 60.0 * e, c + 60.0 * e])
        xy = cv2.undistortPoints(ends.reshape(-1, 1, 2), K, DIST, None, None, None,
                                 (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-14)).reshape(-1, 2)
        n = np.cross(np.r_[xy[0], 1.0], np.r_[xy[1], 1.0])
        ref = R @ (n / np.linalg.norm(n))
        got = np.array(kernels.axis_plane(c[0], c[1], e[0], e[1], 60.0, np.ascontiguousarray(R), *LENS))
        np.testing.assert_allclose(got, ref, atol=1e-9)
