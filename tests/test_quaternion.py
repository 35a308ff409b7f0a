"""Quaternion library (METHODS.md I1) against scipy Rotation on seeded random cases."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from weldsense.geometry import quaternion as quat
from weldsense.geometry import quaternion_nb as qnb


def _wxyz(r):
    return r.as_quat()[..., [3, 0, 1, 2]]


def _rot(q):
    return Rotation.from_quat(np.asarray(q)[..., [1, 2, 3, 0]])


def _cases(n=400, seed=0):
    """Random unit quaternions in both hemispheres plus rotations within 1e-6 rad of ±180°."""
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    axis = rng.normal(size=(50, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    ang = np.pi - rng.uniform(0, 1e-6, 50) * rng.choice([-1, 1], 50)
    near180 = np.column_stack([np.cos(ang / 2), axis * np.sin(ang / 2)[:, None]])
    near180[::2] *= -1.0  # the w < 0 hemisphere too
    return np.vstack([q, near180])


def _same_rotation(p, q, atol=1e-9):
    return np.all(quat.angle_between(p, q) < atol)


def test_cases_cover_both_hemispheres_and_180():
    q = _cases()
    assert (q[:, 0] < 0).sum() > 100 and (q[:, 0] > 0).sum() > 100
    assert np.any(np.abs(q[:, 0]) < 1e-6)


def test_multiply_matches_scipy_composition():
    p, q = _cases(seed=1), _cases(seed=2)
    got = quat.multiply(p, q)
    want = _wxyz(_rot(p) * _rot(q))
    assert _same_rotation(got, want, 1e-7)
    got_nb = np.array([qnb.multiply(a, b) for a, b in zip(p, q, strict=True)])
    np.testing.assert_allclose(got_nb, got, atol=1e-15)
    got_s = np.array([qnb.mul_s(*a, *b) for a, b in zip(p, q, strict=True)])
    np.testing.assert_allclose(got_s, got, atol=1e-15)


def test_rotate_matrix_and_inverse_match_scipy():
    q = _cases(seed=3)
    v = np.random.default_rng(4).normal(size=(len(q), 3))
    want = _rot(q).apply(v)
    np.testing.assert_allclose(quat.rotate(q, v), want, atol=1e-12)
    np.testing.assert_allclose(quat.to_matrix(q), _rot(q).as_matrix(), atol=1e-12)
    np.testing.assert_allclose(quat.rotate_inverse(q, want), v, atol=1e-12)
    nb = np.array([qnb.rotate(a, b) for a, b in zip(q, v, strict=True)])
    np.testing.assert_allclose(nb, want, atol=1e-12)
    nbi = np.array([qnb.rotate_inverse(a, b) for a, b in zip(q, want, strict=True)])
    np.testing.assert_allclose(nbi, v, atol=1e-12)
    np.testing.assert_allclose(qnb.to_matrix(q[7]), _rot(q[7]).as_matrix(), atol=1e-12)


def test_from_matrix_round_trip_near_180():
    q = _cases(seed=5)
    back = quat.from_matrix(_rot(q).as_matrix())
    assert np.all(back[:, 0] >= 0)
    assert _same_rotation(back, q, 1e-7)


def test_rotvec_round_trip_and_scipy():
    q = _cases(seed=6)
    r = quat.to_rotvec(q)
    assert np.all(np.linalg.norm(r, axis=1) <= np.pi + 1e-12)
    # the rotation vector is unique except at exactly 180°, so compare rotations
    assert _same_rotation(quat.from_rotvec(r), q, 1e-7)
    want = _rot(q[:400]).as_rotvec()
    np.testing.assert_allclose(r[:400], want, atol=1e-9)
    assert _same_rotation(quat.from_rotvec(want), q[:400], 1e-9)
    nb = np.array([qnb.from_rotvec(x) for x in want])
    np.testing.assert_allclose(nb, quat.from_rotvec(want), atol=1e-14)


def test_exp_log_inverse_and_tiny_angles():
    rng = np.random.default_rng(7)
    v = rng.normal(size=(200, 3)) * np.logspace(-14, 0.19, 200)[:, None]  # |v| up to ~π/2
    np.testing.assert_allclose(quat.log(quat.exp(v)), v, rtol=1e-9, atol=1e-18)
    np.testing.assert_allclose(quat.norm(quat.exp(v)), 1.0, atol=1e-15)
    nb_log = np.array([qnb.log(qnb.exp(x)) for x in v])
    np.testing.assert_allclose(nb_log, v, rtol=1e-9, atol=1e-18)


def test_conjugate_is_inverse_and_normalize_hemisphere():
    q = _cases(seed=8)
    ident = quat.multiply(q, quat.conjugate(q))
    np.testing.assert_allclose(ident, np.tile(quat.IDENTITY, (len(q), 1)), atol=1e-12)
    n = quat.normalize(3.0 * q)
    assert np.all(n[:, 0] >= 0) and _same_rotation(n, q, 1e-7)
    np.testing.assert_allclose(qnb.normalize(3.0 * q[0]), q[0], atol=1e-15)  # nb keeps the sign
    np.testing.assert_allclose(qnb.conjugate(q[0]), quat.conjugate(q[0]))


def test_slerp_matches_scipy():
    from scipy.spatial.transform import Slerp

    p, q = _cases(60, seed=9)[:60], _cases(60, seed=10)[:60]
    t = np.linspace(0, 1, 60)
    got = quat.slerp(p, q, t)
    want = np.array(
        [_wxyz(Slerp([0, 1], _rot(np.stack([a, b])))(tt)) for a, b, tt in zip(p, q, t, strict=True)]
    )
    assert _same_rotation(got, want, 1e-7)
    assert _same_rotation(quat.slerp(p, q, 0.0), p, 1e-9)
    assert _same_rotation(quat.slerp(p, q, 1.0), q, 1e-7)


def test_from_two_vectors():
    rng = np.random.default_rng(11)
    u, v = rng.normal(size=(100, 3)), rng.normal(size=(100, 3))
    q = quat.from_two_vectors(u, v)
    r = quat.rotate(q, u / np.linalg.norm(u, axis=1, keepdims=True))
    np.testing.assert_allclose(r, v / np.linalg.norm(v, axis=1, keepdims=True), atol=1e-12)
    for a in ([1.0, 0, 0], [0, 0, 1.0]):  # antiparallel
        a = np.array(a)
        np.testing.assert_allclose(quat.rotate(quat.from_two_vectors(a, -a), a), -a, atol=1e-12)


def _coning(t, beta, big_omega):
    """Closed-form coning: q(t) = Rz(Ωt) ⊗ Rx(β) ⊗ Rz(-Ωt), body rate Ω (R_BCᵀ e_z - e_z)."""
    a = np.column_stack([np.cos(big_omega * t / 2), 0 * t, 0 * t, np.sin(big_omega * t / 2)])
    b = np.array([np.cos(beta / 2), np.sin(beta / 2), 0, 0])
    c = quat.conjugate(a)
    bc = quat.multiply(b, c)
    q = quat.multiply(a, bc)
    w = big_omega * (quat.rotate_inverse(bc, np.array([0, 0, 1.0])) - np.array([0, 0, 1.0]))
    return q, w


def _integration_error(dt, method):
    t = np.arange(0, 20 + dt / 2, dt)
    q_true, w = _coning(t, np.deg2rad(20), 2 * np.pi * 2.0)
    q = quat.integrate_gyro(q_true[0], w[:-1], dt, method=method)
    return np.max(quat.angle_between(q, q_true)), q, q_true, w


@pytest.mark.parametrize("method,order", [("exp", 1), ("coning", 2), ("magnus4", 4)])
def test_gyro_integration_order_on_closed_form_coning(method, order):
    e1 = _integration_error(0.01, method)[0]
    e2 = _integration_error(0.005, method)[0]
    measured = np.log2(e1 / e2)
    assert abs(measured - order) < 0.35, (method, e1, e2, measured)


def test_gyro_integration_matches_scipy_and_numba():
    dt = 0.005
    e_exp, q_exp, q_true, w = _integration_error(dt, "exp")
    assert _integration_error(dt, "magnus4")[0] < e_exp / 1000
    # scipy reference for the plain exp integration: compose rotation vectors ω_k dt
    ref = _rot(q_true[0])
    for rv in w[:300] * dt:
        ref = ref * Rotation.from_rotvec(rv)
    assert quat.angle_between(q_exp[300], _wxyz(ref)) < 1e-10
    nb = qnb.integrate_gyro(q_true[0].copy(), np.ascontiguousarray(w[:-1]), dt)
    np.testing.assert_allclose(nb, q_exp, atol=1e-14)
    step = qnb.integrate_step(q_true[0].copy(), w[0].copy(), dt)
    np.testing.assert_allclose(step, q_exp[1], atol=1e-15)
    with pytest.raises(ValueError, match="method"):
        quat.integrate_gyro(q_true[0], w, dt, method="euler")


def test_numba_exp_series_branch_matches_sin_cos():
    # both sides of the Taylor threshold |v| = 0.02, against the closed form in long double
    for a in np.concatenate(
        [np.logspace(-12, np.log10(0.0199999), 40), np.linspace(0.02, 0.5, 20)]
    ):
        v = a * np.array([0.6, -0.48, 0.64])
        w, x, y, z = qnb.exp_s(*v)
        al = np.longdouble(a)
        assert abs(w - float(np.cos(al))) < 2e-16
        assert abs(x - float(np.sin(al) / al * np.longdouble(v[0]))) < 2e-16
