"""The fusion estimator on closed-form trajectories: live = batch, split = unsplit, accuracy."""

import numpy as np
import pytest

from weldsense.fusion import FusionEstimator, FusionSettings, Geometry, observations_to_rows
from weldsense.fusion import layout as L
from weldsense.fusion.kernels import hmm_step
from weldsense.fusion.synthetic import make_run
from weldsense.geometry import quantities as Q
from weldsense.geometry import quaternion as quat


def _geometry(r, marker=False):
    return Geometry(R_TS=r.R_TS, t_TS=r.t_TS, torch_length_m=r.torch_length_m, camera=r.camera, marker=marker)


@pytest.fixture(scope="module")
def run_side():
    return make_run(duration_s=12.0, seed=11)


# the default, and the bias-rate state forced on in silhouette mode (default: marker mode only)
SETTINGS = [FusionSettings(), FusionSettings(bias_rate_pose_only=0.0)]


@pytest.mark.parametrize("st", SETTINGS, ids=["default", "bias-rate"])
def test_live_equals_batch(run_side, st):
    r = run_side
    rows = observations_to_rows(r.observations, r.latency_s)
    batch = FusionEstimator(st, _geometry(r)).run(r.t, r.gyr, r.acc, rows)
    live = FusionEstimator(st, _geometry(r))
    out = np.empty((len(r.t), L.N_ROW))
    j = 0
    for k in range(len(r.t)):
        out[k] = live.update_imu(r.t[k], r.gyr[k], r.acc[k])
        tn = r.t[k + 1] if k + 1 < len(r.t) else np.inf
        while j < len(rows) and rows[j, L.O_T] < tn:
            pair = r.observations[int(np.argmin([abs(s - r.latency_s - rows[j, L.O_T]) for s, _ in r.observations]))]
            live.update_vision(pair[1], rows[j, L.O_T])
            j += 1
    np.testing.assert_allclose(out[:, L.R_Q : L.R_Q + 4], batch.q_WT, atol=1e-12)
    np.testing.assert_allclose(out[:, L.R_TIP : L.R_TIP + 3], batch.tip_W, atol=1e-12)
    np.testing.assert_allclose(out[:, L.R_BD : L.R_BD + 3], batch.gyro_bias_rate_S @ live.R_ST, atol=1e-15)
    # diagnostics: the covariance diagonal of [δθ, δb, δḃ]; the rate's variance only with the rate state
    assert batch.p_diag.shape == (len(r.t), L.NE) and np.isfinite(batch.p_diag).all()
    assert (batch.p_diag[-1, 6:] > 0).all() == (st.bias_rate_pose_only == 0.0)


def test_stamps_one_ulp_apart_give_the_same_estimates(run_side):
    # the same clock computed two ways (t_ns / 1e9 and t_ns * 1e-9) differs by an ulp; the
    # decimated gravity update must fire on the same samples, so the outputs are identical
    r = run_side
    t_ns = np.round(r.t * 1e9).astype(np.int64)
    a = FusionEstimator(FusionSettings(), _geometry(r), use_vision=False).run(t_ns / 1e9, r.gyr, r.acc)
    b = FusionEstimator(FusionSettings(), _geometry(r), use_vision=False).run(t_ns * 1e-9, r.gyr, r.acc)
    assert np.any(t_ns / 1e9 != t_ns * 1e-9)
    np.testing.assert_allclose(a.q_WT, b.q_WT, atol=1e-9)


@pytest.mark.parametrize("st", SETTINGS, ids=["default", "bias-rate"])
def test_split_run_equals_unsplit(run_side, st):
    r = run_side
    rows = observations_to_rows(r.observations, r.latency_s)
    full = FusionEstimator(st, _geometry(r)).run(r.t, r.gyr, r.acc, rows)
    k = len(r.t) // 2
    first = FusionEstimator(st, _geometry(r))
    a = first.run(r.t[:k], r.gyr[:k], r.acc[:k], rows[rows[:, L.O_T] < r.t[k]])
    saved = first.get_state()
    second = FusionEstimator(st, _geometry(r))
    second.set_state(saved)
    b = second.run(r.t[k:], r.gyr[k:], r.acc[k:], rows[rows[:, L.O_T] >= r.t[k]])
    np.testing.assert_array_equal(np.vstack([a.q_WT, b.q_WT]), full.q_WT)
    np.testing.assert_array_equal(np.vstack([a.gyro_bias_S, b.gyro_bias_S]), full.gyro_bias_S)
    np.testing.assert_array_equal(np.vstack([a.gyro_bias_rate_S, b.gyro_bias_rate_S]), full.gyro_bias_rate_S)
    np.testing.assert_array_equal(np.vstack([a.p_diag, b.p_diag]), full.p_diag)
    with pytest.raises(ValueError):
        second.set_state(np.zeros(3))


def _errors(r, out, t_from=3.0):
    m = r.t > t_from
    tr = np.degrees(Q.travel_angle(out.q_WT) - Q.travel_angle(r.q_WT))[m]
    wk = np.degrees(Q.work_angle(out.q_WT) - Q.work_angle(r.q_WT))[m]
    return np.sqrt(np.mean(tr**2)), np.sqrt(np.mean(wk**2))


@pytest.mark.parametrize("seed,marker", [(21, False), (22, False), (23, True)])
def test_fused_angles_beat_imu_alone(seed, marker):
    r = make_run(duration_s=12.0, seed=seed, marker=marker)
    rows = observations_to_rows(r.observations, r.latency_s)
    fused = FusionEstimator(FusionSettings(), _geometry(r, marker)).run(r.t, r.gyr, r.acc, rows)
    imu = FusionEstimator(FusionSettings(), _geometry(r), use_vision=False).run(r.t, r.gyr, r.acc)
    tr, wk = _errors(r, fused)
    tr_i, wk_i = _errors(r, imu)
    assert tr < 0.5 and wk < 1.0
    assert tr < 0.5 * tr_i  # (the synthetic torch is built with the IMU-only heading convention, so
    # IMU-only work angle is unrealistically good here; the simulator comparison is in the benchmark)
    # gyro bias (drifting by ~0.01 deg/s every second here) tracked after 10 s
    e = np.degrees(fused.gyro_bias_S[r.t > 10] - r.b_S[r.t > 10])
    rms = np.sqrt(np.mean(e**2, axis=0))
    if marker:  # the full orientation is seen: every bias axis is observable
        assert rms.max() < 0.08
    assert np.linalg.norm(rms) < np.degrees(np.linalg.norm(r.b_S[-1] - r.b_S[0]))  # better than "no drift"


def test_rows_through_a_dropout_and_error_at_its_end():
    drop = (5.0, 7.0)
    r = make_run(duration_s=10.0, seed=31, dropouts=[drop])
    rows = observations_to_rows(r.observations, r.latency_s)
    out = FusionEstimator(FusionSettings(), _geometry(r)).run(r.t, r.gyr, r.acc, rows)
    assert len(out.t) == len(r.t) and np.isfinite(out.q_WT).all()
    inside = (r.t > drop[0] + 0.6) & (r.t < drop[1])
    assert not out.flag("vision_ok")[inside].any()
    assert out.flag("vision_ok")[(r.t > 8.5)].all()
    k = np.searchsorted(r.t, drop[1] + r.latency_s)
    ang = np.degrees(quat.angle_between(out.q_WT[k], r.q_WT[k]))
    assert ang < 1.0
    assert np.isfinite(out.tip_W[inside]).all()


def test_health_hmm_is_sticky_and_recovers():
    s = np.zeros(L.N_STATE)
    s[L.HV : L.HV + 3] = [1.0, 0.0, 0.0]
    hmm_step(s, L.HV, 0.98, 2)  # one outlier
    assert s[L.HV] > 0.5
    for _ in range(10):
        hmm_step(s, L.HV, 0.98, 2)
    assert s[L.HV + 2] > 0.9
    n = 0
    while s[L.HV] < 0.5:
        hmm_step(s, L.HV, 0.98, 0)
        n += 1
    assert 2 <= n <= 10  # hysteresis: a few good frames, not one


def test_imu_health_drops_while_the_gyro_saturates():
    r = make_run(duration_s=8.0, seed=61)
    gyr = r.gyr.copy()
    bad = (r.t > 4.0) & (r.t < 5.5)
    gyr[bad, 0] = 40.0  # beyond the 2000 deg/s range
    out = FusionEstimator(FusionSettings(), _geometry(r)).run(r.t, gyr, r.acc, observations_to_rows(r.observations, r.latency_s))
    ok = out.flag("imu_ok")
    assert ok[(r.t > 2.0) & (r.t < 4.0)].all()
    assert not ok[(r.t > 4.5) & (r.t < 5.5)].any()


def test_tips_the_tracker_could_only_place_vaguely_are_not_used():
    """A tip with tip_sigma_px above tip_max_sigma_px (here 40 mm off) neither seeds nor moves the tip."""
    import dataclasses

    r = make_run(duration_s=6.0, seed=12)
    g = _geometry(r)
    good = [(st, ob) for st, ob in r.observations]
    vague = []
    for k, (st, ob) in enumerate(good):
        if ob is None:
            vague.append((st, ob))
            continue
        far = k % 2 == 0  # every other frame: the tip placed 40 mm up the torch, sigma 20 px
        tip = np.asarray(ob.tip_W) + (np.array([0.0, 0.0, 0.04]) if far else 0.0)
        vague.append((st, dataclasses.replace(ob, tip_W=tip, diagnostics={"tip_sigma_px": 20.0 if far else 0.7, "tip_quality": 1.0})))
    rows = observations_to_rows(vague, r.latency_s)
    used = FusionEstimator(FusionSettings(), g).run(r.t, r.gyr, r.acc, rows)
    every = FusionEstimator(FusionSettings(tip_max_sigma_px=0.0), g).run(r.t, r.gyr, r.acc, rows)
    m = used.t > 2.0
    z_used = used.tip_W[m, 2]
    z_every = every.tip_W[m, 2]
    ref = r.p_tip[m, 2]  # truth at the IMU samples
    assert np.nanmax(np.abs(z_used - ref)) < 0.004  # the vague tips did not pull it
    assert np.nanmean(z_every - ref) > 0.005  # using them all biases the tip upwards
