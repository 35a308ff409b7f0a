"""The compiled fusion equations against the plain-numpy reference and closed forms."""

import numpy as np
import pytest

from weldsense.fusion import layout as L
from weldsense.fusion import reference as ref
from weldsense.fusion.estimator import Geometry, new_state, pack_coefficients
from weldsense.fusion.kernels import (
    att_propagate,
    att_update,
    gravity_update,
    predict_angle,
    project,
    tip_propagate,
)
from weldsense.fusion.settings import FusionSettings
from weldsense.fusion.synthetic import side_camera
from weldsense.geometry import quaternion as quat


def _random_state(rng):
    s = new_state()
    s[L.Q : L.Q + 4] = quat.normalize(rng.standard_normal(4))
    s[L.BG : L.BG + 3] = 0.01 * rng.standard_normal(3)
    A = rng.standard_normal((6, 6)) * 0.05
    s[L.PA : L.PA + 36] = (A @ A.T + 1e-4 * np.eye(6)).ravel()
    for i in range(3):
        B = rng.standard_normal((3, 3)) * 0.01
        s[L.PP + 9 * i : L.PP + 9 * i + 9] = (B @ B.T + 1e-6 * np.eye(3)).ravel()
        s[L.P + i], s[L.V + i], s[L.BA + i] = rng.standard_normal(3) * 0.01
    return s


@pytest.fixture(scope="module")
def coeffs():
    return pack_coefficients(FusionSettings(), Geometry(camera=side_camera()))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_propagation_matches_reference(coeffs, seed):
    rng = np.random.default_rng(seed)
    s = _random_state(rng)
    w = rng.standard_normal(3)
    dt = 0.005
    s_nb = s.copy()
    att_propagate(s_nb, coeffs, w[0], w[1], w[2], dt)
    s_ref = ref.att_propagate(s, coeffs, w, dt)
    np.testing.assert_allclose(s_nb[: L.PA + 36], s_ref[: L.PA + 36], atol=1e-13, rtol=1e-11)
    u = rng.standard_normal(3)
    s_nb2 = s.copy()
    tip_propagate(s_nb2, coeffs, u[0], u[1], u[2], dt)
    s_ref2 = ref.tip_propagate(s, coeffs, u, dt)
    np.testing.assert_allclose(s_nb2[L.P : L.PP + 27], s_ref2[L.P : L.PP + 27], atol=1e-14, rtol=1e-11)


@pytest.mark.parametrize("seed", [3, 4])
def test_gravity_and_joseph_update_match_reference(coeffs, seed):
    rng = np.random.default_rng(seed)
    s = _random_state(rng)
    up_T = quat.to_matrix(s[L.Q : L.Q + 4]).T @ [0, 0, 9.81]
    f = up_T + 0.1 * rng.standard_normal(3)
    s_nb = s.copy()
    nis_nb = gravity_update(s_nb, coeffs, f[0], f[1], f[2])
    s_ref, nis_ref = ref.gravity_update(s, coeffs, f)
    assert nis_nb == pytest.approx(nis_ref, rel=1e-10)
    np.testing.assert_allclose(s_nb[: L.PA + 36], s_ref[: L.PA + 36], atol=1e-12)
    # a generic 2-d measurement through the same Joseph update
    H = rng.standard_normal((2, 6))
    y = 0.01 * rng.standard_normal(2)
    R = np.diag([1e-4, 2e-4])
    s_nb = s.copy()
    nis_nb = att_update(s_nb, H, y, R, 0.0)
    s_ref, nis_ref = ref.att_update(s, H, y, R, 0.0)
    assert nis_nb == pytest.approx(nis_ref, rel=1e-10)
    np.testing.assert_allclose(s_nb[: L.PA + 36], s_ref[: L.PA + 36], atol=1e-12)
    P = s_nb[L.PA : L.PA + 36].reshape(6, 6)
    assert np.allclose(P, P.T) and np.linalg.eigvalsh(P).min() > 0


def test_gate_rejects_an_outlier_without_touching_the_state(coeffs):
    rng = np.random.default_rng(5)
    s = _random_state(rng)
    before = s.copy()
    H = np.zeros((1, 6))
    H[0, 0] = 1.0
    nis = att_update(s, H, np.array([10.0]), np.eye(1) * 1e-4, coeffs[L.C_CHI1])
    assert nis > coeffs[L.C_CHI1]
    np.testing.assert_array_equal(s, before)


def test_projection_matches_opencv(coeffs):
    cam = side_camera()
    rng = np.random.default_rng(6)
    pts = np.column_stack([rng.uniform(-0.1, 0.15, 20), rng.uniform(-0.05, 0.05, 20), rng.uniform(-0.05, 0.2, 20)])
    uv = cam.project(pts)
    uv_nb = np.array([project(coeffs, *p) for p in pts])
    np.testing.assert_allclose(uv_nb, uv, atol=1e-6)


def test_predicted_angle_is_the_projected_axis(coeffs):
    cam = side_camera()
    q = quat.from_rotvec([0.3, -0.2, 0.1])
    tip = np.array([0.02, 0.0, 0.004])
    a = quat.rotate(q, [0, 0, 1.0])
    uv = cam.project(np.vstack([tip, tip - 0.2 * a]))
    d = uv[0] - uv[1]
    assert predict_angle(coeffs, *q, *tip) == pytest.approx(np.arctan2(d[1], d[0]), abs=1e-9)
