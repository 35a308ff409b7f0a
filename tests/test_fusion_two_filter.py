"""The offline two-filter smoother of the orientation and gyro bias (fusion.two_filter).

Against closed forms: the reversed pass integrates back to the start exactly (scipy
``Rotation`` as the reference), and the combination of two estimates is their
information-weighted mean; on simulated passes against truth: the smoothed work angle
before the causal filter has learned the heading, and the bias at 10 s.
"""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from weldsense import pipeline
from weldsense.fusion import FusionSettings
from weldsense.fusion import layout as L
from weldsense.fusion.synthetic import observations_from_sim_truth
from weldsense.fusion.two_filter import combine, combine_reference, reverse_imu, reverse_rows
from weldsense.geometry import quantities as Q
from weldsense.geometry import quaternion as quat
from weldsense.session.reader import load_session


def _integrate(q0, t, gyr, interval_mean):
    """q_k = q_{k−1} ⊗ exp(ω Δt/2) with ω the interval's mean (sample k) or the trapezoid."""
    q = [np.asarray(q0, float)]
    for k in range(1, len(t)):
        w = gyr[k] if interval_mean else 0.5 * (gyr[k - 1] + gyr[k])
        q.append(quat.normalize(quat.multiply(q[-1], quat.exp(0.5 * w * (t[k] - t[k - 1])))))
    return np.array(q)


@pytest.mark.parametrize("interval_mean", [True, False])
def test_the_reversed_pass_integrates_back_to_the_start(interval_mean):
    rng = np.random.default_rng(11)
    n = 400
    t = np.cumsum(np.r_[0.0, rng.uniform(0.004, 0.006, n - 1)])  # uneven sampling
    gyr = np.cumsum(rng.normal(0.0, 0.05, (n, 3)), axis=0)  # rad/s, a wandering rate
    # forward truth with scipy: R_k = R_{k−1} · exp(ω Δt)
    R = [Rotation.from_euler("xyz", [0.3, -0.2, 1.1])]
    for k in range(1, n):
        w = gyr[k] if interval_mean else 0.5 * (gyr[k - 1] + gyr[k])
        R.append(R[-1] * Rotation.from_rotvec(w * (t[k] - t[k - 1])))
    q_end = np.roll(R[-1].as_quat(), 1)  # scipy's [x, y, z, w] -> [w, x, y, z]
    tau, g, a = reverse_imu(t, gyr, np.zeros((n, 3)), interval_mean)
    assert np.all(np.diff(tau) > 0) and tau[0] == -t[-1] and tau[-1] == -t[0]
    back = _integrate(q_end, tau, g, interval_mean)  # back[j] is the instant t_{N−1−j}
    for j in (1, n // 2, n - 1):
        ref = np.roll(R[n - 1 - j].as_quat(), 1)
        assert np.degrees(quat.angle_between(back[j], ref)) < 1e-9


def test_a_gyro_bias_is_minus_the_bias_played_backwards():
    t = np.arange(0.0, 1.0, 0.005)
    b = np.array([0.01, -0.02, 0.005])
    _, g, _ = reverse_imu(t, np.tile(b, (len(t), 1)), np.zeros((len(t), 3)))
    np.testing.assert_array_equal(g, np.tile(-b, (len(t), 1)))


def test_the_reversed_frames_keep_their_content_at_minus_their_time():
    rows = np.arange(3 * L.N_OBS, dtype=float).reshape(3, L.N_OBS)
    r = reverse_rows(rows)
    np.testing.assert_array_equal(r[:, L.O_T], -rows[::-1, L.O_T])
    np.testing.assert_array_equal(r[:, L.O_ANGLE], rows[::-1, L.O_ANGLE])


def _spd(rng, scale):
    A = rng.normal(size=(3, 3))
    return scale * (A @ A.T + 0.5 * np.eye(3))


def _row(q, b, P, C, init=2.0):
    r = np.full(L.N_ROW, np.nan)
    r[L.R_Q : L.R_Q + 4] = q
    r[L.R_BG : L.R_BG + 3] = b
    r[L.R_PDIAG : L.R_PDIAG + 3] = np.diag(P)
    r[L.R_PDIAG + 3 : L.R_PDIAG + 6] = np.diag(C)
    r[L.R_POFF : L.R_POFF + 3] = P[0, 1], P[0, 2], P[1, 2]
    r[L.R_POFF + 3 : L.R_POFF + 6] = C[0, 1], C[0, 2], C[1, 2]
    r[L.R_INIT] = init
    return r


@pytest.mark.parametrize("combine", [combine, combine_reference])
def test_two_estimates_combine_to_their_information_weighted_mean(combine):
    rng = np.random.default_rng(5)
    fwd, bwd, want_d, want_b, qf_all = [], [], [], [], []
    for _ in range(20):
        qf = quat.normalize(rng.normal(size=4))
        d = rng.normal(0.0, 0.01, 3)  # the backward estimate, δ away from the forward's (in T)
        qb = quat.multiply(qf, quat.exp(0.5 * d))
        Pf, Pb = _spd(rng, 1e-4), _spd(rng, 1e-4)
        Cf, Cb = _spd(rng, 1e-6), _spd(rng, 1e-6)
        bf, bb = rng.normal(0.0, 0.01, 3), rng.normal(0.0, 0.01, 3)
        fwd.append(_row(qf, bf, Pf, Cf))
        bwd.append(_row(qb, -bb, Pb, Cb))  # the backward filter carries −b
        Wf, Wb = np.linalg.inv(Pf), np.linalg.inv(Pb)
        want_d.append(np.linalg.inv(Wf + Wb) @ (Wb @ d))
        Vf, Vb = np.linalg.inv(Cf), np.linalg.inv(Cb)
        want_b.append(np.linalg.inv(Vf + Vb) @ (Vf @ bf + Vb @ bb))
        qf_all.append(qf)
    sm = combine(np.array(fwd), np.array(bwd))
    assert (sm.source == 2).all()
    got_d = quat.to_rotvec(quat.multiply(quat.conjugate(np.array(qf_all)), sm.q_WT))
    np.testing.assert_allclose(got_d, np.array(want_d), atol=1e-12)
    np.testing.assert_allclose(sm.gyro_bias_T, np.array(want_b), atol=1e-15)


@pytest.mark.parametrize("combine", [combine, combine_reference])
def test_equal_certainty_meets_half_way_and_a_filter_without_heading_is_not_used(combine):
    rng = np.random.default_rng(8)
    qf = quat.normalize(rng.normal(size=4))
    qb = quat.normalize(quat.multiply(qf, quat.exp(0.5 * np.array([0.02, -0.01, 0.03]))))
    P = 1e-4 * np.eye(3)
    C = 1e-6 * np.eye(3)
    b = np.array([0.001, 0.002, 0.003])
    rows_f = np.array([_row(qf, b, P, C, 2.0), _row(qf, b, P, C, 1.0), _row(qf, b, P, C, 1.0)])
    rows_b = np.array([_row(qb, -3 * b, P, C, 2.0), _row(qb, -3 * b, P, C, 2.0), _row(qb, -3 * b, P, C, 0.0)])
    sm = combine(rows_f, rows_b)
    assert sm.source.tolist() == [2, 1, 0]
    assert np.degrees(quat.angle_between(sm.q_WT[0], quat.slerp(qf, qb, 0.5))) < 1e-9
    np.testing.assert_allclose(sm.gyro_bias_T[0], 2 * b, atol=1e-15)
    # forward without heading: the backward filter alone; neither: the forward filter's
    np.testing.assert_allclose(sm.q_WT[1], qb, atol=1e-15)
    np.testing.assert_allclose(sm.gyro_bias_T[1], 3 * b, atol=1e-15)
    np.testing.assert_allclose(sm.q_WT[2], qf, atol=1e-15)


def _work_err(s, df, t_lo, t_hi):
    tt = (df.t_ns.to_numpy() - s.t0_ns) * 1e-9
    qt = quat.normalize(np.column_stack([np.interp(tt, s.truth.t, s.truth.q[:, i]) for i in range(4)]))
    m = (tt > t_lo) & (tt < t_hi)
    e = df.work_angle_deg.to_numpy() - np.degrees(Q.work_angle(qt))
    return float(np.sqrt(np.mean(e[m] ** 2)))


def test_the_compiled_combination_equals_the_numpy_reference():
    rng = np.random.default_rng(21)
    rows = []
    for _ in range(2):
        side = []
        for _ in range(300):
            q = quat.normalize(rng.normal(size=4))
            side.append(_row(q, rng.normal(0.0, 0.01, 3), _spd(rng, 1e-3), _spd(rng, 1e-6), float(rng.integers(0, 3))))
        rows.append(np.array(side))
    a, b = combine(*rows), combine_reference(*rows)
    assert set(a.source.tolist()) == {0, 1, 2}
    np.testing.assert_array_equal(a.source, b.source)
    np.testing.assert_allclose(a.q_WT, b.q_WT, atol=1e-12)
    np.testing.assert_allclose(a.gyro_bias_T, b.gyro_bias_T, atol=1e-14)
    # two filters that agree to within 0.0001-1° (as they do): the compiled loop's series for the
    # rotation angle, against the reference's logarithm
    fwd, bwd = [], []
    for _ in range(300):
        q = quat.normalize(rng.normal(size=4))
        d = quat.from_rotvec(rng.normal(size=3) * 10.0 ** rng.uniform(-6, -1.8))
        fwd.append(_row(q, rng.normal(0.0, 0.01, 3), _spd(rng, 1e-3), _spd(rng, 1e-6), 2.0))
        bwd.append(_row(quat.multiply(q, d), rng.normal(0.0, 0.01, 3), _spd(rng, 1e-3), _spd(rng, 1e-6), 2.0))
    a, b = combine(np.array(fwd), np.array(bwd)), combine_reference(np.array(fwd), np.array(bwd))
    np.testing.assert_allclose(a.q_WT, b.q_WT, atol=1e-15, rtol=0)


# an accelerometer without bias, scale or misalignment errors: the work angle's information
# is then unbiased, and what remains is how fast each estimate gets it
CALIBRATED_ACC = dict(acc_bias_m_s2=(0.0, 0.0), acc_scale_frac=(0.0, 0.0), acc_misalign_rad=(0.0, 0.0))


def test_the_smoothed_work_angle_needs_no_seconds_to_learn_the_heading(sim_session):
    """A side view sees the heading, hence the work angle, only through perspective and the
    gravity tilt; the causal filter takes seconds to learn it, the backward run brings the
    whole pass's evidence to its start.  Measured (ideal tracker, 12 s, scored after 3 s),
    seeds 1 / 4 / 6: causal 0.146 / 0.521 / 0.336°, smoothed 0.180 / 0.186 / 0.134°
    (seeds 1–8: causal 0.11–0.70°, smoothed 0.10–0.36°).  With the simulator's usual
    accelerometer errors both filters converge to the tilt those errors imply (0.6–0.8°
    of work angle on seeds 6 and 7), which no smoother removes."""
    e_s, e_c = [], []
    for seed in (1, 4, 6):
        s = load_session(sim_session("gtaw-side", seed=seed, duration_s=12.0, frames="none", **CALIBRATED_ACC))
        obs = observations_from_sim_truth(s, seed=seed)
        smooth = pipeline.process(s, observations=obs)
        causal = pipeline.process(s, observations=obs, settings=FusionSettings(smooth_orientation=0))
        assert smooth.summary["orientation_smoothed_fraction"] > 0.95
        e_s.append(_work_err(s, smooth.estimates, 3.0, 12.0))
        e_c.append(_work_err(s, causal.estimates, 3.0, 12.0))
    e_s, e_c = np.array(e_s), np.array(e_c)
    assert (e_s <= 0.4).all() and (e_s <= e_c + 0.05).all(), (e_s, e_c)
    assert e_s.mean() < 0.7 * e_c.mean(), (e_s, e_c)


def test_without_vision_the_causal_filter_is_kept(sim_session):
    s = load_session(sim_session("gtaw-side", seed=4, duration_s=12.0))
    a = pipeline.process(s, sensors=("imu",)).estimates
    b = pipeline.process(s, sensors=("imu",), settings=FusionSettings(smooth_orientation=0)).estimates
    np.testing.assert_array_equal(a.q_w.to_numpy(), b.q_w.to_numpy())


def test_a_decimated_output_has_the_full_rate_rows_smoothed(sim_session):
    """``process(rate_hz=...)`` keeps every stride-th row; the backward run is aligned to them,
    so they are exactly the full-rate output's rows at the same instants."""
    s = load_session(sim_session("gtaw-side", seed=4, duration_s=12.0))
    obs = observations_from_sim_truth(s, seed=4)
    full = pipeline.process(s, observations=obs).estimates
    dec = pipeline.process(s, observations=obs, rate_hz=50).estimates
    stride = int(round(s.imu_sensor.rate_hz / 50))
    assert stride > 1 and len(dec) == len(full.iloc[::stride])
    ref = full.iloc[::stride]
    np.testing.assert_array_equal(dec.t_ns.to_numpy(), ref.t_ns.to_numpy())
    for col in ("q_w", "q_x", "q_y", "q_z", "gyro_bias_x_rad_s"):
        np.testing.assert_allclose(dec[col].to_numpy(), ref[col].to_numpy(), atol=1e-12, rtol=0, err_msg=col)


@pytest.mark.parametrize("interval_mean", [True, False])
def test_the_reversed_pass_a_span_at_a_time_is_the_whole_reversal(interval_mean):
    from weldsense.fusion.two_filter import _reversed_span

    rng = np.random.default_rng(5)
    n = 101
    t = np.cumsum(rng.uniform(0.004, 0.006, n))
    gyr, acc = rng.normal(size=(n, 3)), rng.normal(size=(n, 3))
    tau, g, a = reverse_imu(t, gyr, acc, interval_mean)
    bt, bg, ba = np.empty(40), np.empty((40, 3)), np.empty((40, 3))
    for lo, hi in ((0, 1), (0, 37), (1, 38), (38, 77), (77, 101), (100, 101)):
        _reversed_span(t, gyr, acc, lo, hi, interval_mean, bt, bg, ba)
        np.testing.assert_array_equal(bt[: hi - lo], tau[lo:hi])
        np.testing.assert_array_equal(bg[: hi - lo], g[lo:hi])
        np.testing.assert_array_equal(ba[: hi - lo], a[lo:hi])


def test_the_smoother_in_chunks_and_in_place_gives_the_same_rows():
    from weldsense.fusion import Geometry
    from weldsense.fusion.estimator import FusionEstimator
    from weldsense.fusion.synthetic import make_run
    from weldsense.fusion.two_filter import smooth_orientation
    from weldsense.pipeline import observations_to_rows

    r = make_run(duration_s=6.0, rate_hz=200.0, seed=3)
    rows = observations_to_rows(r.observations, r.latency_s)
    g = Geometry(R_TS=r.R_TS, t_TS=r.t_TS, torch_length_m=r.torch_length_m, camera=r.camera)
    est = FusionEstimator(FusionSettings(), g)
    fo = est.run(r.t, r.gyr, r.acc, rows)
    final = est.get_state()

    def factory():
        return FusionEstimator(FusionSettings(), g)

    whole = smooth_orientation(factory, r.t, r.gyr, r.acc, rows, fo.rows, final)
    assert np.mean(whole.source == 2) > 0.9
    chunked = smooth_orientation(factory, r.t, r.gyr, r.acc, rows, fo.rows, final, chunk=97)
    np.testing.assert_array_equal(chunked.q_WT, whole.q_WT)
    np.testing.assert_array_equal(chunked.gyro_bias_T, whole.gyro_bias_T)
    fwd = fo.rows.copy()
    inplace = smooth_orientation(factory, r.t, r.gyr, r.acc, rows, fwd, final, chunk=97, in_place=True)
    np.testing.assert_array_equal(fwd[:, L.R_Q : L.R_Q + 4], whole.q_WT)
    np.testing.assert_array_equal(inplace.gyro_bias_T, whole.gyro_bias_T)
    others = np.setdiff1d(np.arange(L.N_ROW), np.r_[L.R_Q : L.R_Q + 4, L.R_BG : L.R_BG + 3])
    np.testing.assert_array_equal(fwd[:, others], fo.rows[:, others])  # only q and b are written
    with pytest.raises(ValueError, match="C-contiguous"):
        smooth_orientation(factory, r.t, r.gyr, r.acc, rows, fo.rows[::2], final, in_place=True)


def test_the_frames_the_causal_gate_rejected_do_not_reach_the_backward_filter():
    """gate_rejected: frames tried and not used (D_NIS finite, D_USED 0) — not those without an
    innovation (too low a quality) nor an ambiguous frame left unresolved (D_BRANCH −1).
    reverse_rows turns the rejected ones into frames without a usable observation."""
    from weldsense.fusion.two_filter import gate_rejected

    d = np.full((5, L.N_DIAG), np.nan)
    d[:, L.D_USED] = [1.0, 0.0, 0.0, 0.0, 0.0]
    d[:, L.D_NIS] = [0.5, 25.0, np.nan, 0.3, 30.0]
    d[3, L.D_BRANCH] = -1.0  # ambiguous, unresolved
    d[4, L.D_BRANCH] = 0.0  # ambiguous, resolved, then rejected by the gate
    rej = gate_rejected(d)
    assert rej.tolist() == [False, True, False, False, True]
    rows = np.tile(np.arange(L.N_OBS, dtype=float) + 1.0, (5, 1))
    rows[:, L.O_T] = np.arange(5) * 0.1
    rows[:, L.O_KIND] = 2.0
    back = reverse_rows(rows, rej)
    np.testing.assert_array_equal(back[:, L.O_T], -rows[::-1, L.O_T])
    assert back[:, L.O_KIND].tolist() == [0.0, 2.0, 2.0, 0.0, 2.0]
    assert back[:, L.O_QUAL].tolist() == [0.0, rows[0, L.O_QUAL], rows[0, L.O_QUAL], 0.0, rows[0, L.O_QUAL]]
    np.testing.assert_array_equal(back[:, L.O_QWT:], rows[::-1, L.O_QWT:])  # their content kept


def test_wrong_frames_at_the_end_do_not_pull_the_smoothed_orientation(sim_session, monkeypatch):
    """The last second of a marker pass holds poses turned 7° about the vertical (a far
    marker locked on its other IPPE solution).  The causal filter, settled, rejects them; the
    backward filter starts there with its own heading prior and would take them, then carry
    them back over the pass.  Scored over the 5 s before them against the clean pass:
    measured 0.087° (clean 0.029°; the backward filter has a second less to learn its heading
    in), 0.311° with the rejected frames given to the backward filter."""
    from weldsense.fusion import two_filter

    s = load_session(sim_session("gmaw-marker", seed=3, duration_s=12.0, frames="none"))
    clean = observations_from_sim_truth(s, seed=3)
    bad, t_end = [], max(t for t, o in clean if o is not None)
    turn = quat.to_matrix(quat.from_rotvec(np.radians(7.0) * np.array([0.0, 0.0, 1.0])))
    for t, o in clean:
        if o is not None and t > t_end - 1.0:
            o = type(o)(**{**o.__dict__, "pose_WT": np.block([[turn @ o.pose_WT[:3, :3], o.pose_WT[:3, 3:]],
                                                             [np.zeros((1, 3)), np.ones((1, 1))]])})
        bad.append((t, o))
    lo, hi = t_end - 6.0, t_end - 1.0
    e_clean = _work_err(s, pipeline.process(s, observations=clean).estimates, lo, hi)
    e_bad = _work_err(s, pipeline.process(s, observations=bad).estimates, lo, hi)
    assert e_bad < e_clean + 0.1, (e_bad, e_clean)
    # ... and it is the rejected frames kept from the backward filter that hold it
    monkeypatch.setattr(two_filter, "gate_rejected", lambda d: np.zeros(len(d), bool))
    e_all = _work_err(s, pipeline.process(s, observations=bad).estimates, lo, hi)
    assert e_all > e_clean + 0.2, (e_all, e_clean)
