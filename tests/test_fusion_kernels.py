"""The compiled fusion equations against the plain-numpy reference and closed forms."""

import numpy as np
import pytest

from weldsense.fusion import layout as L
from weldsense.fusion import reference as ref
from weldsense.fusion.estimator import Geometry, new_state, pack_coefficients
from weldsense.fusion.kernels import (
    _marker_rot_noise,
    att_propagate,
    att_update,
    gravity_update,
    imu_step,
    lever_acceleration,
    marker_branch,
    marker_tip,
    predict_angle,
    project,
    rot_innovation,
    tip_noise_xz,
    tip_propagate,
    zero_rate_update,
)
from weldsense.fusion.settings import FusionSettings
from weldsense.fusion.synthetic import side_camera
from weldsense.geometry import quaternion as quat

NP = L.PA + L.NE * L.NE  # end of the attitude filter in the state


def _random_state(rng):
    s = new_state()
    s[L.Q : L.Q + 4] = quat.normalize(rng.standard_normal(4))
    s[L.BG : L.BG + 3] = 0.01 * rng.standard_normal(3)
    s[L.BD : L.BD + 3] = 1e-3 * rng.standard_normal(3)
    A = rng.standard_normal((L.NE, L.NE)) * 0.05
    s[L.PA : NP] = (A @ A.T + 1e-4 * np.eye(L.NE)).ravel()
    for i in range(3):
        B = rng.standard_normal((3, 3)) * 0.01
        s[L.PP + 9 * i : L.PP + 9 * i + 9] = (B @ B.T + 1e-6 * np.eye(3)).ravel()
        s[L.P + i], s[L.V + i], s[L.BA + i] = rng.standard_normal(3) * 0.01
    return s


@pytest.fixture(scope="module")
def coeffs():
    # a bias-rate walk well above the default, so every term of Q is exercised
    return pack_coefficients(FusionSettings(gyro_bias_rate_walk=0.05, bias_rate_pose_only=0.0), Geometry(camera=side_camera()))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_propagation_matches_reference(coeffs, seed):
    rng = np.random.default_rng(seed)
    s = _random_state(rng)
    w = rng.standard_normal(3)
    dt = 0.005
    s_nb = s.copy()
    att_propagate(s_nb, coeffs, w[0], w[1], w[2], dt)
    s_ref = ref.att_propagate(s, coeffs, w, dt)
    np.testing.assert_allclose(s_nb[:NP], s_ref[:NP], atol=1e-13, rtol=1e-11)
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
    np.testing.assert_allclose(s_nb[:NP], s_ref[:NP], atol=1e-12)
    # a generic 2-d measurement through the same Joseph update
    H = rng.standard_normal((2, L.NE))
    y = 0.01 * rng.standard_normal(2)
    R = np.diag([1e-4, 2e-4])
    s_nb = s.copy()
    nis_nb = att_update(s_nb, H, y, R, 0.0)
    s_ref, nis_ref = ref.att_update(s, H, y, R, 0.0)
    assert nis_nb == pytest.approx(nis_ref, rel=1e-10)
    np.testing.assert_allclose(s_nb[:NP], s_ref[:NP], atol=1e-12)
    P = s_nb[L.PA : NP].reshape(L.NE, L.NE)
    assert np.allclose(P, P.T) and np.linalg.eigvalsh(P).min() > 0


def test_propagation_q_is_the_discretised_bias_rate_walk(coeffs):
    """Q's b–ḃ block is the exact discretisation of db/dt = ḃ + w_b, dḃ/dt = w_ḃ (Van Loan)."""
    from scipy.linalg import expm

    dt = 0.005
    sbw, sbd = coeffs[L.C_BIAS_WALK], coeffs[L.C_BIAS_RATE_WALK]
    # continuous model of one axis [b, ḃ]: A = [[0, 1], [0, 0]], G Gᵀ = diag(σ_bw², σ_bd²)
    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    W = np.diag([sbw**2, sbd**2])
    M = expm(np.block([[-A, W], [np.zeros((2, 2)), A.T]]) * dt)
    Phi = M[2:, 2:].T
    Qd = Phi @ M[:2, 2:]
    s = new_state()  # P = 0: one step from zero gives Q itself
    att_propagate(s, coeffs, 0.3, -0.2, 0.1, dt)
    P = s[L.PA : NP].reshape(L.NE, L.NE)
    for i in range(3):
        blk = P[np.ix_([3 + i, 6 + i], [3 + i, 6 + i])]
        np.testing.assert_allclose(blk, Qd, rtol=1e-9, atol=1e-18)
    np.testing.assert_allclose(np.diag(P)[:3], coeffs[L.C_GYRO_NOISE] ** 2 * dt, rtol=1e-12)


def test_the_bias_rate_state_is_used_only_where_it_is_observable():
    st = FusionSettings(gyro_bias_rate_walk=3e-5)
    cam = side_camera()
    assert pack_coefficients(st, Geometry(camera=cam, marker=True))[L.C_BIAS_RATE_WALK] == 3e-5
    assert pack_coefficients(st, Geometry(camera=cam, marker=False))[L.C_BIAS_RATE_WALK] == 0.0
    assert pack_coefficients(st, Geometry(camera=cam, marker=True), use_vision=False)[L.C_BIAS_RATE_WALK] == 0.0
    st_all = FusionSettings(gyro_bias_rate_walk=3e-5, bias_rate_pose_only=0.0)
    assert pack_coefficients(st_all, Geometry(camera=cam, marker=False))[L.C_BIAS_RATE_WALK] == 3e-5


def test_zero_bias_rate_walk_is_the_6_state_filter():
    """gyro_bias_rate_walk = 0: the 9-state kernels reproduce the [δθ, δb] filter step by step."""
    c = pack_coefficients(FusionSettings(gyro_bias_rate_walk=0.0), Geometry(camera=side_camera()))
    rng = np.random.default_rng(8)
    q = quat.normalize(rng.standard_normal(4))
    b = 0.01 * rng.standard_normal(3)
    A = rng.standard_normal((6, 6)) * 0.05
    P6 = A @ A.T + 1e-4 * np.eye(6)
    s = new_state()
    s[L.Q : L.Q + 4] = q
    s[L.BG : L.BG + 3] = b
    P9 = np.zeros((L.NE, L.NE))
    P9[:6, :6] = P6
    s[L.PA : NP] = P9.ravel()
    for k in range(200):
        w = rng.standard_normal(3)
        att_propagate(s, c, w[0], w[1], w[2], 0.005)
        q, b, P6 = ref.att_propagate_6state(q, b, P6, c, w, 0.005)
        if k % 10 == 9:
            h = quat.to_matrix(q).T @ [0, 0, 1.0]
            f = 9.81 * h + 0.1 * rng.standard_normal(3)
            n = np.linalg.norm(f)
            gravity_update(s, c, f[0], f[1], f[2])
            R = np.eye(3) * (c[L.C_ACC_DIR] ** 2 + (abs(n - c[L.C_G]) / c[L.C_G]) ** 2)
            q, b, P6, _ = ref.att_update_6state(q, b, P6, ref.gravity_H(h)[:, :6], f / n - h, R, c[L.C_CHI2], keep_off=h)
        if k % 25 == 24:
            z = b + 0.002 * rng.standard_normal(3)
            zero_rate_update(s, c, z[0], z[1], z[2])
            H = np.hstack([np.zeros((3, 3)), np.eye(3)])
            q, b, P6, _ = ref.att_update_6state(q, b, P6, H, z - b, np.eye(3) * c[L.C_ZR_NOISE] ** 2, c[L.C_CHI3])
    P = s[L.PA : NP].reshape(L.NE, L.NE)
    np.testing.assert_allclose(s[L.Q : L.Q + 4], q, atol=1e-12)
    np.testing.assert_allclose(s[L.BG : L.BG + 3], b, atol=1e-13)
    np.testing.assert_allclose(P[:6, :6], P6, atol=1e-13, rtol=1e-9)
    # the rate state never moves and never gains covariance
    assert np.all(s[L.BD : L.BD + 3] == 0.0)
    assert np.all(P[6:, :] == 0.0) and np.all(P[:, 6:] == 0.0)


def test_gate_rejects_an_outlier_without_touching_the_state(coeffs):
    rng = np.random.default_rng(5)
    s = _random_state(rng)
    before = s.copy()
    H = np.zeros((1, L.NE))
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


@pytest.mark.parametrize("seed", [5, 6])
def test_tip_noise_shares_along_and_across_by_the_axis_direction(seed):
    """The silhouette tip's x / z variances equal the diagonal of the side-plane covariance
    (numpy reference) and reduce to the isotropic case for equal stds."""
    rng = np.random.default_rng(seed)
    for _ in range(20):
        a = rng.standard_normal(3)
        a /= np.linalg.norm(a)
        r2, s_al, s_ac = 1e-7 * rng.random(), 1e-3 * rng.random(), 1e-4 * rng.random()
        np.testing.assert_allclose(tip_noise_xz(r2, s_al, s_ac, a[0], a[2]), ref.tip_noise_xz(r2, s_al, s_ac, a), rtol=1e-12)
        np.testing.assert_allclose(tip_noise_xz(r2, s_al, s_al, a[0], a[2]), (r2 + s_al**2, r2 + s_al**2), rtol=1e-12)
    # a torch upright on the side plane: its x is known across the axis, its z along it
    rx, rz = tip_noise_xz(0.0, 2e-3, 1e-4, 0.0, -1.0)
    assert rx == pytest.approx(1e-8) and rz == pytest.approx(4e-6)


@pytest.mark.parametrize("seed", [7, 8])
def test_marker_tip_from_the_origin_and_the_filters_attitude(seed):
    """z = p_M − R̂ t and its variance σ_M² + diag(M P_θθ Mᵀ) against the numpy reference,
    whose M is a finite difference of z over the attitude error."""
    rng = np.random.default_rng(seed)
    s = _random_state(rng)
    o = np.full(L.N_OBS, np.nan)
    o[L.O_PM : L.O_PM + 3] = rng.normal(0.0, 0.1, 3)
    o[L.O_SPM : L.O_SPM + 3] = 1e-4 * (1.0 + rng.random(3))
    o[L.O_TM : L.O_TM + 3] = [0.0, -0.016, -0.072] + 0.01 * rng.standard_normal(3)
    out = marker_tip(s, o)
    P = s[L.PA : L.PA + L.NE * L.NE].reshape(L.NE, L.NE)[:3, :3]
    z, var = ref.marker_tip(s[L.Q : L.Q + 4], o[L.O_PM : L.O_PM + 3], o[L.O_SPM : L.O_SPM + 3], o[L.O_TM : L.O_TM + 3], P)
    np.testing.assert_allclose(out[:3], z, atol=1e-12)
    np.testing.assert_allclose(out[3:], var, rtol=1e-5)
    assert (np.asarray(out[3:]) > o[L.O_SPM : L.O_SPM + 3] ** 2).all()  # the attitude's share adds


@pytest.mark.parametrize("seed", [0, 1])
def test_lever_acceleration_matches_reference(coeffs, seed):
    rng = np.random.default_rng(seed)
    w0, w1, cent = rng.standard_normal(3), rng.standard_normal(3), rng.standard_normal(3)
    got = lever_acceleration(coeffs, *w0, *w1, 0.02, *cent)
    np.testing.assert_allclose(got, ref.lever_acceleration(coeffs, w0, w1, 0.02, cent), atol=1e-12)


@pytest.mark.parametrize("interval_mean", [True, False])
def test_gravity_update_sees_gravity_through_a_trembling_lever(interval_mean):
    """A torch still at its tip, trembling about it at 10 Hz (±0.3°, α up to 12 rad/s²) with
    the IMU 0.2 m up the handle: the accelerometer shows gravity plus α × r + ω × (ω × r),
    several degrees off gravity even averaged over a gravity window.  With the lever's
    accelerations removed (closed-form motion, exact gyro and accelerometer samples), the
    filter's tilt stays on the truth; without, it wanders by the leftover swing."""
    rate, f_t, amp = 200.0, 10.0, np.radians(0.3)
    t = np.arange(0.0, 4.0, 1.0 / rate)
    axis = np.array([1.0, 0.0, 0.0])  # trembling about X_T through the tip
    r = np.array([0.0, 0.0, -0.2])

    def angle(tt):
        return amp * np.sin(2 * np.pi * f_t * tt)

    def rate_at(tt):
        return amp * 2 * np.pi * f_t * np.cos(2 * np.pi * f_t * tt)

    def acc_at(tt):
        return -amp * (2 * np.pi * f_t) ** 2 * np.sin(2 * np.pi * f_t * tt)

    up_T = []
    gyr, acc = [], []
    dt = 1.0 / rate
    for k, tk in enumerate(t):
        q = quat.from_rotvec(angle(tk) * axis)  # q_WT (tilt 0 at rest)
        if interval_mean and k > 0:  # mean rate over (t_{k-1}, t_k]
            w = (angle(tk) - angle(tk - dt)) / dt * axis
        else:
            w = rate_at(tk) * axis
        a_W = quat.rotate(q, np.cross(acc_at(tk) * axis, r) + np.cross(rate_at(tk) * axis, np.cross(rate_at(tk) * axis, r)))
        f_T = quat.rotate_inverse(q, a_W + np.array([0.0, 0.0, 9.81]))
        gyr.append(w)
        acc.append(f_T)
        up_T.append(quat.rotate_inverse(q, np.array([0.0, 0.0, 1.0])))
    gyr, acc, up_T = np.array(gyr), np.array(acc), np.array(up_T)
    errs = {}
    for lever in (1.0, 0.0):
        st = FusionSettings(gravity_lever_arm=lever, gyro_interval_mean=interval_mean, init_bias_std=1e-6, gyro_bias_walk=1e-9)
        c = pack_coefficients(st, Geometry(t_TS=r), use_vision=False)
        s = new_state()
        row = np.zeros(L.N_ROW)
        e = []
        for k in range(len(t)):
            imu_step(s, c, t[k], *gyr[k], *acc[k], row)
            h = quat.rotate_inverse(s[L.Q : L.Q + 4], np.array([0.0, 0.0, 1.0]))
            e.append(np.degrees(np.arccos(np.clip(h @ up_T[k], -1.0, 1.0))))
        errs[lever] = np.sqrt(np.mean(np.square(e[len(e) // 2 :])))
    assert errs[1.0] < 0.05, errs  # the tilt held to hundredths of a degree
    assert errs[0.0] > 5 * errs[1.0], errs


@pytest.mark.parametrize("seed", [5, 6])
def test_the_ambiguous_marker_branch_matches_reference(seed):
    """marker_branch's NIS of both IPPE candidates and its pick against the full-matrix
    reference; the pick is the candidate near the prediction when the two are 20° apart, and
    none when the prediction is too vague to tell them apart (or both are far off)."""
    rng = np.random.default_rng(seed)
    s = _random_state(rng)
    P = 1e-5 * np.eye(L.NE)  # a settled attitude: 0.18° std
    s[L.PA : NP] = P.ravel()
    q = s[L.Q : L.Q + 4]
    near = quat.multiply(q, quat.from_rotvec(0.003 * rng.standard_normal(3)))
    axis = rng.standard_normal(3)
    far = quat.multiply(q, quat.from_rotvec(np.radians(20.0) * axis / np.linalg.norm(axis)))
    H = np.hstack([np.eye(3), np.zeros((3, L.NE - 3))])
    R = np.diag([0.004, 0.005, 0.006]) ** 2
    gate = 16.27  # χ²₃ at 0.999
    for qa, qb, want in ((near, far, 0), (far, near, 1)):
        ya, yb = rot_innovation(*q, *qa), rot_innovation(*q, *qb)
        np.testing.assert_allclose(ya, ref.rot_innovation(q, qa), atol=1e-12)
        pick, na, nb = marker_branch(s, H, ya, R, yb, R, gate)
        pr, na_r, nb_r = ref.marker_branch(s, H, ya, R, yb, R, gate)
        assert pick == pr == want
        assert na == pytest.approx(na_r, rel=1e-10) and nb == pytest.approx(nb_r, rel=1e-10)
    # closed form with no prediction uncertainty: NIS = Σ y_i² / σ_i²
    s0 = s.copy()
    s0[L.PA : NP] = 0.0
    y = rot_innovation(*q, *near)
    _, n0, _ = marker_branch(s0, H, y, R, y, R, gate)
    assert n0 == pytest.approx(float(np.sum(y**2 / np.diag(R))), rel=1e-12)
    # a vague prediction (10° std): both pass, unresolved; both far off: unresolved
    s[L.PA : NP] = (np.radians(10.0) ** 2 * np.eye(L.NE)).ravel()
    assert marker_branch(s, H, rot_innovation(*q, *near), R, rot_innovation(*q, *far), R, gate)[0] == -1
    s[L.PA : NP] = P.ravel()
    other = quat.multiply(q, quat.from_rotvec(np.radians(-20.0) * axis / np.linalg.norm(axis)))
    assert marker_branch(s, H, rot_innovation(*q, *other), R, rot_innovation(*q, *far), R, gate)[0] == -1


@pytest.mark.parametrize("seed", [3, 4])
def test_a_marker_pose_counts_with_its_whole_rotation_covariance(coeffs, seed):
    """A far marker's rotation covariance is far from diagonal in any torch axes.  From the
    tracker's pose_cov (in W) to the filter's R: R = R_WTᵀ C_W R_WT / q², all of it; the
    update along its weak direction is then the closed form P (P + R)⁻¹ y, and its diagonal
    alone would have moved the state about three times as far there.  A C that is not positive
    definite falls back to its diagonal; degraded vision counts ×4."""
    from weldsense.fusion.estimator import observations_to_rows
    from weldsense.geometry import pose
    from weldsense.vision.observation import Observation

    rng = np.random.default_rng(seed)
    U = np.linalg.qr(rng.standard_normal((3, 3)))[0]
    lam = np.radians([0.09, 1.3, 12.0]) ** 2  # principal stds at 0.7 m
    C_W = U @ np.diag(lam) @ U.T
    R_WT = quat.to_matrix(quat.normalize(rng.standard_normal(4)))
    cov = np.zeros((6, 6))
    cov[:3, :3], cov[3:, 3:] = C_W, 1e-8 * np.eye(3)
    ob = Observation(t=1.0, axis_uv=np.array([1.0, 0.0]), angle_rad=0.0, tip_uv=np.zeros(2), tail_uv=np.zeros(2),
                     tip_W=np.zeros(3), pose_WT=pose.make(R_WT, np.zeros(3)), pose_cov=cov, quality=0.9)
    row = observations_to_rows([ob])[0]
    s = new_state()
    s[L.HV : L.HV + 3] = [1.0, 0.0, 0.0]
    C_T = R_WT.T @ C_W @ R_WT
    for qf in (1.0, 0.5):
        np.testing.assert_allclose(_marker_rot_noise(s, coeffs, row, L.O_SROT, L.O_SROTC, qf), C_T / qf**2, rtol=1e-9)
    # the update along the weak direction w (in T): the closed form, and far less than the diagonal's
    s = _random_state(rng)
    s[L.HV : L.HV + 3] = [1.0, 0.0, 0.0]
    P = np.zeros((L.NE, L.NE))
    P[:3, :3] = np.radians(0.5) ** 2 * np.eye(3)
    P[3:6, 3:6] = 1e-8 * np.eye(3)
    s[L.PA : NP] = P.ravel()
    w = R_WT.T @ U[:, 2]
    y = np.radians(2.0) * w
    H = np.hstack([np.eye(3), np.zeros((3, L.NE - 3))])
    R = _marker_rot_noise(s, coeffs, row, L.O_SROT, L.O_SROTC, 1.0)
    s1 = s.copy()
    att_update(s1, H, y, R, 0.0)
    moved = 2.0 * quat.log(quat.multiply(quat.conjugate(s[L.Q : L.Q + 4]), s1[L.Q : L.Q + 4]))
    np.testing.assert_allclose(moved, P[:3, :3] @ np.linalg.solve(P[:3, :3] + C_T, y), atol=1e-9)
    s2 = s.copy()
    att_update(s2, H, y, np.diag(np.diag(R)), 0.0)
    moved_diag = 2.0 * quat.log(quat.multiply(quat.conjugate(s[L.Q : L.Q + 4]), s2[L.Q : L.Q + 4]))
    assert abs(moved_diag @ w) > 2.0 * abs(moved @ w), (moved_diag @ w, moved @ w)
    # not positive definite: the diagonal alone; degraded vision: ×4
    bad = row.copy()
    bad[L.O_SROTC] = 2.0 * bad[L.O_SROT] * bad[L.O_SROT + 1]
    np.testing.assert_allclose(_marker_rot_noise(s, coeffs, bad, L.O_SROT, L.O_SROTC, 1.0), np.diag(np.diag(C_T)), rtol=1e-9)
    s[L.HV : L.HV + 3] = [0.2, 0.7, 0.1]
    np.testing.assert_allclose(_marker_rot_noise(s, coeffs, row, L.O_SROT, L.O_SROTC, 1.0), 4.0 * C_T, rtol=1e-9)
