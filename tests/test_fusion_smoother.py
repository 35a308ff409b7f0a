"""The offline tip smoother: compiled == numpy reference == the model's least-squares solution."""

import numpy as np
import pytest

from weldsense.fusion.smoother import hermite_eval, rts_axis, rts_axis_reference, smooth_tip


def _data(n=40, seed=3, duplicate=True):
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.02, 0.05, n))
    if duplicate:
        t[7] = t[6]  # two frames with one stamp
    z = 0.004 * t + 0.001 * np.sin(3 * t) + 2e-4 * rng.standard_normal(n)
    r = (rng.uniform(1e-4, 4e-4, n)) ** 2
    return t, z, r


def _wls(t, z, r, qa, v0_var):
    """Smoothed means as the minimiser of the model's negative log posterior (dense)."""
    n = len(t)
    rows, rhs, w = [], [], []
    # prior on p_0, v_0
    e = np.zeros(2 * n)
    e[0] = 1
    rows.append(e), rhs.append(z[0]), w.append(1 / r[0])
    e = np.zeros(2 * n)
    e[1] = 1
    rows.append(e), rhs.append(0.0), w.append(1 / v0_var)
    J, y, W = [np.array(rows)], [np.array(rhs)], [np.diag(w)]
    for k in range(1, n):
        dt = t[k] - t[k - 1]
        # x_k − F x_{k−1} = w_k ~ N(0, Q)
        A = np.zeros((2, 2 * n))
        A[:, 2 * k : 2 * k + 2] = np.eye(2)
        A[:, 2 * k - 2 : 2 * k] = -np.array([[1, dt], [0, 1]])
        Q = np.broadcast_to(qa, (n,))[k] ** 2 * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]])
        J.append(A), y.append(np.zeros(2)), W.append(np.linalg.inv(Q))
        m = np.zeros((1, 2 * n))
        m[0, 2 * k] = 1
        J.append(m), y.append(np.array([z[k]])), W.append(np.array([[1 / r[k]]]))
    Jm = np.vstack(J)
    from scipy.linalg import block_diag

    Wm = block_diag(*W)
    x = np.linalg.solve(Jm.T @ Wm @ Jm, Jm.T @ Wm @ np.concatenate(y))
    return x.reshape(n, 2)


@pytest.mark.parametrize("raised", [False, True], ids=["one density", "raised over frames 12-19"])
def test_compiled_equals_reference_and_least_squares(raised):
    t, z, r = _data()
    v0 = 0.02**2
    qa = np.full(len(t), 0.005)
    if raised:
        qa[12:20] *= 16.0  # a maneuver's intervals (_rts_adaptive)
    out = np.empty((len(t), 4))
    rts_axis(t, z, r, qa, v0, out)
    ref = rts_axis_reference(t, z, r, qa, v0)
    np.testing.assert_allclose(out, ref, rtol=1e-9, atol=1e-15)
    t, z, r = _data(duplicate=False)
    rts_axis(t, z, r, qa, v0, out)
    ls = _wls(t, z, r, qa, v0)
    np.testing.assert_allclose(out[:, 0], ls[:, 0], atol=1e-8)  # m, against 2e-4 m noise
    np.testing.assert_allclose(out[:, 1], ls[:, 1], atol=1e-6)  # m/s
    # the smoothed variance is below the measurement's: it uses the frames on both sides
    assert np.all(out[1:-1, 2] < r[1:-1])


def _strike(seed, stop=True):
    """30 fps tip heights of a torch brought down 13 mm at 25 mm/s and stopped (0.5 s ramp into
    a rest at 2 mm; without ``stop`` a steady 4 mm/s travel): 0.05 mm noise, r claimed 6x
    larger (a placement's shared offset in it, as the pipeline's tips carry)."""
    rng = np.random.default_rng(seed)
    tf = np.arange(0.0, 4.0, 1 / 30)
    if stop:
        truth = np.where(tf < 1.5, 15e-3, np.where(tf < 2.02, 15e-3 - 0.025 * (tf - 1.5), 2e-3))
    else:
        truth = 0.004 * tf
    z = truth + 5e-5 * rng.standard_normal(len(tf))
    return tf, truth, z, np.full(len(tf), (3e-4) ** 2)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_a_stop_the_density_cannot_follow_is_smoothed_with_more(seed):
    """The torch lowered and stopped to strike the arc: at the hand's density (0.01 m/s²/√Hz,
    the travel's) the smoothed track rounds the corners by 0.65 mm; the maneuver test flags
    them (10-13 times the pass's typical window statistic, against at most 3.7 on a steady
    travel) and the density raised there brings the track within half of that.  A steady
    travel is left alone (nothing flagged, the same track to the bit)."""
    from weldsense.fusion.smoother import _rts_adaptive, maneuvers

    tf, truth, z, r = _strike(seed)
    plain, adapt = np.empty((len(tf), 4)), None
    rts_axis(tf, z, r, np.full(len(tf), 0.01), 1e-4, plain)
    flag, _ = maneuvers(tf, z, r, plain[:, 0], 0.3, 5.0)
    corners = (np.abs(tf - 1.5) < 0.1) | (np.abs(tf - 2.02) < 0.1)
    assert flag[corners].mean() > 0.5 and not flag[(tf > 2.8) | (tf < 0.8)].any()
    adapt = _rts_adaptive(tf, z, r, 0.01, 1e-4, (0.3, 5.0, (2.0, 4.0, 8.0, 16.0, 32.0), 1.0))
    e_plain, e_adapt = np.abs(plain[:, 0] - truth)[corners].max(), np.abs(adapt[:, 0] - truth)[corners].max()
    assert e_plain > 5e-4 and e_adapt < 0.5 * e_plain, (e_plain, e_adapt)
    tf, truth, z, r = _strike(seed, stop=False)
    rts_axis(tf, z, r, np.full(len(tf), 0.01), 1e-4, plain)
    assert not maneuvers(tf, z, r, plain[:, 0], 0.3, 5.0)[0].any()
    np.testing.assert_array_equal(_rts_adaptive(tf, z, r, 0.01, 1e-4, (0.3, 5.0, (2.0, 4.0), 1.0)), plain)


def test_hermite_is_exact_on_cubics_and_respects_gaps():
    t = np.array([0.0, 0.1, 0.25, 2.0, 2.1])
    f = lambda x: 0.3 * x**3 - x**2 + 0.5 * x + 1.0  # noqa: E731
    df = lambda x: 0.9 * x**2 - 2 * x + 0.5  # noqa: E731
    tq = np.linspace(-0.1, 2.2, 300)
    pos, vel = np.empty(len(tq)), np.empty(len(tq))
    hermite_eval(t, f(t), df(t), tq, 1.0, pos, vel)
    inside = ((tq >= 0) & (tq <= 0.25)) | ((tq >= 2.0) & (tq <= 2.1))
    np.testing.assert_allclose(pos[inside], f(tq[inside]), atol=1e-12)
    np.testing.assert_allclose(vel[inside], df(tq[inside]), atol=1e-10)
    assert np.isnan(pos[~inside]).all()  # before, after, and across the 1.75 s gap


@pytest.mark.parametrize("seed", [1, 2])
def test_smoothed_speed_beats_the_causal_filter_on_a_hand_trajectory(seed):
    """30 fps tips with 0.2 mm noise of a tip moving at 4 mm/s with a 1 Hz wobble."""
    rng = np.random.default_rng(seed)
    tf = np.arange(0, 12, 1 / 30)
    x = lambda tt: 0.004 * tt + 0.0008 * np.sin(2 * np.pi * 1.0 * tt)  # noqa: E731
    v = lambda tt: 0.004 + 0.0008 * 2 * np.pi * np.cos(2 * np.pi * tt)  # noqa: E731
    z = np.column_stack([x(tf) + 2e-4 * rng.standard_normal(len(tf)), np.full(len(tf), np.nan), np.zeros(len(tf))])
    r = np.column_stack([np.full(len(tf), 4e-8), np.full(len(tf), np.nan), np.full(len(tf), 4e-8)])
    ti = np.arange(0, 12, 1 / 200)
    pos, vel = smooth_tip(tf, z, r, ti, 0.005, 3.0)
    assert np.isnan(pos[:, 1]).all() and np.isfinite(pos[ti <= tf[-1], 0]).all()
    m = (ti > 2) & (ti < 11)
    err_s = np.sqrt(np.mean((vel[m, 0] - v(ti[m])) ** 2))
    # the forward pass alone (a causal filter of the same model) on the same tips
    vf = _forward_velocity(tf, z[:, 0], r[:, 0], 0.005)
    err_f = np.sqrt(np.mean((np.interp(ti[m], tf, vf) - v(ti[m])) ** 2))
    assert err_s < 0.6 * err_f, (err_s, err_f)
    assert err_s < 1.5e-3  # m/s, on a 5 mm/s peak-to-peak wobble


def _forward_velocity(t, z, r, qa):
    p, vv, a, b, d = z[0], 0.0, r[0], 0.0, 0.02**2
    out = [vv]
    for k in range(1, len(t)):
        dt = t[k] - t[k - 1]
        p += dt * vv
        a, b, d = a + 2 * dt * b + dt * dt * d + qa**2 * dt**3 / 3, b + dt * d + qa**2 * dt**2 / 2, d + qa**2 * dt
        S = a + r[k]
        k0, k1 = a / S, b / S
        y = z[k] - p
        p, vv = p + k0 * y, vv + k1 * y
        a, b, d = (1 - k0) * a, (1 - k0) * b, d - k1 * b
        out.append(vv)
    return np.array(out)
