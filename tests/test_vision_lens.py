"""The tracker's compiled undistortion against OpenCV's."""

import cv2
import numpy as np

from weldsense.vision import kernels

K = np.array([[610.0, 0.0, 322.0], [0.0, 605.0, 238.0], [0.0, 0.0, 1.0]])
DIST = np.array([-0.207, 0.032, -0.00048, 0.00034, 0.0173])  # strong barrel, as a cheap USB lens
LENS = (K[0, 0], K[1, 1], K[0, 2], K[1, 2], *DIST)


def test_undistortion_is_opencvs_and_nearly_inverts_the_distortion():
    rng = np.random.default_rng(3)
    uv = rng.uniform([20.0, 20.0], [620.0, 460.0], (200, 2))
    und = np.array([kernels.undistort_px(u, v, *LENS) for u, v in uv])
    ref = cv2.undistortPoints(uv.reshape(-1, 1, 2), K, DIST, None, None, K).reshape(-1, 2)
    np.testing.assert_allclose(und, ref, atol=1e-9)  # OpenCV's own five iterations
    # distorted again by OpenCV's model: back within 0.003 px of where it came from
    x = np.linalg.solve(K, np.column_stack([und, np.ones(len(und))]).T).T
    back, _ = cv2.projectPoints(x, np.zeros(3), np.zeros(3), K, DIST)
    np.testing.assert_allclose(back.reshape(-1, 2), uv, atol=0.003)


def test_the_trackers_rays_and_axis_plane_equal_opencvs_undistortion():
    """The tracker's rays (compiled lens) and the plane through two of them against the
    camera model's rays (cv2.undistortPoints), for a camera with a pose."""
    from weldsense.geometry.camera import CameraModel
    from weldsense.vision.silhouette import SilhouetteTracker

    rng = np.random.default_rng(6)
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.array([0.3, -1.2, 0.4]))[0]
    T[:3, 3] = [0.05, -0.4, 0.1]
    cam = CameraModel.from_intrinsics(K[0, 0], K[1, 1], K[0, 2], K[1, 2], DIST, 640, 480, T_WC=T)
    tr = SilhouetteTracker(cam)
    for _ in range(20):
        c = rng.uniform([100.0, 80.0], [540.0, 400.0])
        th = rng.uniform(0.0, np.pi)
        e = np.array([np.cos(th), np.sin(th)])
        ends = np.array([c - 60.0 * e, c + 60.0 * e])
        rays = np.column_stack([cam.undistort_points(ends), np.ones(2)]) @ T[:3, :3].T
        np.testing.assert_allclose(tr._ray(ends[0]), rays[0], atol=1e-9)
        d = rays[0]
        np.testing.assert_allclose(tr._ray_world(ends[0]), d / np.linalg.norm(d), atol=1e-12)
        if d[1] * T[1, 3] >= 0:
            assert tr._tip_world(ends[0]) is None  # the side plane y = 0 is behind the camera on this ray
        n = np.cross(rays[0], rays[1])
        np.testing.assert_allclose(tr._axis_plane(c[0], c[1], e, 60.0), n / np.linalg.norm(n), atol=1e-9)
    # a camera beside the side plane looking at it (z_C along +Y_W, slightly turned): every
    # ray meets y = 0 at the camera centre plus the ray scaled to it
    T[:3, :3] = cv2.Rodrigues(np.array([0.05, -0.1, 0.08]))[0] @ np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])
    cam = CameraModel.from_intrinsics(K[0, 0], K[1, 1], K[0, 2], K[1, 2], DIST, 640, 480, T_WC=T)
    tr = SilhouetteTracker(cam)
    for uv in rng.uniform([20.0, 20.0], [620.0, 460.0], (20, 2)):
        d = np.r_[cam.undistort_points(uv[None])[0], 1.0] @ T[:3, :3].T
        np.testing.assert_allclose(tr._tip_world(uv), T[:3, 3] - T[1, 3] / d[1] * d, atol=1e-12)


def test_the_camera_models_projection_is_opencvs():
    """CameraModel.project_camera (numpy, no Jacobian) gives cv2.projectPoints's pixels, over
    the whole field of a strongly distorted lens, behind the camera and at Z = 0 too."""
    from weldsense.geometry.camera import CameraModel

    rng = np.random.default_rng(8)
    p = np.column_stack([rng.uniform(-0.8, 0.8, (500, 2)), rng.uniform(0.05, 3.0, 500)])
    p[:, :2] *= p[:, 2:]
    p[:5, 2] = 0.0
    p[5:10, 2] *= -1.0
    for dist in (DIST, np.zeros(5), np.array([0.1, -0.3, 0.002, -0.001, 0.2])):
        cam = CameraModel(K=K, dist=dist)
        ref, _ = cv2.projectPoints(p, np.zeros(3), np.zeros(3), K, dist)
        np.testing.assert_allclose(cam.project_camera(p), ref.reshape(-1, 2), rtol=1e-12, atol=1e-9)
    assert cam.project_camera(np.zeros((0, 3))).shape == (0, 2)
