"""Camera-IMU time offset and IMU mounting, estimated from the data."""

import numpy as np
import pytest
import yaml

from weldsense.fusion import FusionEstimator, FusionSettings, Geometry
from weldsense.fusion.mounting import mounting_from_poses
from weldsense.fusion.synthetic import make_run, observations_from_sim_truth
from weldsense.fusion.time_offset import estimate_time_offset, refine_time_offset_filter
from weldsense.geometry import quaternion as quat
from weldsense.session.reader import load_session


def _refine(r, marker):
    g = Geometry(R_TS=r.R_TS, t_TS=r.t_TS, torch_length_m=r.torch_length_m, camera=r.camera, marker=marker)
    tau, curve = refine_time_offset_filter(lambda: FusionEstimator(FusionSettings(), g), r.t, r.gyr, r.acc, r.observations, -0.02, 0.12)
    return tau


@pytest.mark.parametrize("seed,latency,marker", [(41, 0.034, False), (42, 0.052, True)])
def test_time_offset_synthetic(seed, latency, marker):
    r = make_run(duration_s=10.0, seed=seed, latency_s=latency, marker=marker)
    tau = _refine(r, marker)
    assert abs(tau - latency) < 0.003


@pytest.mark.parametrize("scenario,seed", [("gtaw-side", 6), ("gmaw-marker", 7)])
def test_time_offset_on_simulator_sessions(sim_session, scenario, seed):
    path = sim_session(scenario, seed=seed, duration_s=12.0, frames="none")
    s = load_session(path)
    truth = yaml.safe_load((path / "sim_truth.yaml").read_text())
    obs = observations_from_sim_truth(s, seed=seed)
    T = s.imu_sensor.T_BS
    g = Geometry(R_TS=T[:3, :3], t_TS=T[:3, 3], torch_length_m=s.rig.torch_length_m, camera=s.camera, marker=scenario == "gmaw-marker")
    coarse = estimate_time_offset(s.imu.t, s.imu.gyr, obs)
    tau, _ = refine_time_offset_filter(lambda: FusionEstimator(FusionSettings(), g), s.imu.t, s.imu.gyr, s.imu.acc, obs, -0.02, 0.2)
    lat = truth["camera"]["latency_s"]
    assert abs(tau - lat) < 0.003
    assert abs(coarse.offset_s - lat) < 0.03  # the cross-correlation is the coarse stage


def test_time_offset_without_motion_reports_no_information():
    r = make_run(duration_s=4.0, seed=43, rest_s=10.0)  # never moves
    to = estimate_time_offset(r.t, r.gyr, r.observations)
    assert to.quality < 0.2


@pytest.mark.parametrize("seed", [51, 52])
def test_mounting_from_marker_poses(seed):
    R_TS = quat.to_matrix(quat.from_rotvec(np.random.default_rng(seed).normal(0, 0.6, 3)))
    r = make_run(duration_s=10.0, seed=seed, marker=True, R_TS=R_TS)
    poses = [(st - r.latency_s, ob.pose_WT[:3, :3]) for st, ob in r.observations if ob is not None]
    m = mounting_from_poses(r.t, r.gyr, poses)
    err = np.degrees(quat.angle_between(quat.from_matrix(m.R_TS), quat.from_matrix(R_TS)))
    assert err < 2.0


@pytest.mark.parametrize("seed", [2])
def test_time_offset_dropouts_real_tracker(sim_session, seed):
    """Frames lost to flashes/occlusion/smoke: only good, adjacent frames count, τ ≥ 0.
    14 s with most frames lost, within 3 ms (seeds 1-6 measured: 0.4-2.5 ms off)."""
    from weldsense.pipeline import process

    path = sim_session("dropouts", seed=seed, duration_s=14.0)
    truth = yaml.safe_load((path / "sim_truth.yaml").read_text())["camera"]["latency_s"]
    sm = process(load_session(path)).summary
    assert sm["time_offset_s"] >= 0.0
    err = abs(sm["time_offset_s"] - truth)
    # a few hundred good frame pairs pin τ to the target (the frames' capture jitter is 2 ms)
    assert err < 0.003, sm["time_offset_method"]
    assert 0.0 <= sm["time_offset_filter_used_fraction"] <= 1.0
    se = sm["time_offset_crosscorr_std_s"]
    assert se is None or se > 0.0


def test_standard_errors_closed_form():
    """The jackknife over windows and the curvature's Gauss–Newton error, on costs whose
    answers are known in closed form."""
    from weldsense.fusion.time_offset import curvature_std, jackknife_std

    taus = np.arange(0.0, 0.1, 0.001)
    # equal parabolas per window: the summed minimum is the mean of the window minima, and
    # the jackknife of a mean is the sample std / √W
    m = np.array([0.040, 0.043, 0.047, 0.041, 0.044])
    per = (taus[:, None] - m[None, :]) ** 2
    assert jackknife_std(taus, per) == pytest.approx(np.std(m, ddof=1) / np.sqrt(len(m)), rel=1e-6)
    assert jackknife_std(taus, per[:, :2]) == np.inf  # two windows: no error estimate
    # y = τ x + ε: J(τ) = ½ Σ (y − τ x)², Var(τ̂) = σ̂² / Σx², σ̂² = Σ r² / (n − 1)
    rng = np.random.default_rng(5)
    x = rng.normal(0.0, 30.0, 400)
    y = 0.05 * x + rng.normal(0.0, 0.2, 400)
    J = np.array([0.5 * np.sum((y - tau * x) ** 2) for tau in taus])
    t_hat = np.sum(x * y) / np.sum(x * x)
    want = np.sqrt(np.sum((y - t_hat * x) ** 2) / 399 / np.sum(x * x))
    assert curvature_std(taus, J, int(np.argmin(J)), 400, 1) == pytest.approx(want, rel=0.02)
    assert curvature_std(taus, -J, int(np.argmin(-J)), 400, 1) == np.inf  # not a minimum



def test_ambiguity_flags_two_equal_minima_and_flat_curves():
    from weldsense.fusion.time_offset import is_ambiguous

    taus = np.arange(0.0, 0.2, 0.001)
    one = 1.0 + 100.0 * (taus - 0.05) ** 2
    two = np.minimum(one, 1.001 + 100.0 * (taus - 0.15) ** 2)  # 0.1 % worse: indistinguishable
    far = np.minimum(one, 2.0 + 100.0 * (taus - 0.15) ** 2)  # twice the residual: rejected
    assert not is_ambiguous(taus, one, 200, 8, 0.066)
    assert is_ambiguous(taus, two, 200, 8, 0.066)
    assert not is_ambiguous(taus, far, 200, 8, 0.066)
    assert is_ambiguous(taus, np.ones_like(taus), 200, 8, 0.066)  # flat: no information


def test_filter_refinement_searches_only_late_offsets():
    r = make_run(duration_s=6.0, seed=44, latency_s=0.04)
    g = Geometry(R_TS=r.R_TS, t_TS=r.t_TS, torch_length_m=r.torch_length_m, camera=r.camera, marker=False)
    tau, curve = refine_time_offset_filter(lambda: FusionEstimator(FusionSettings(), g), r.t, r.gyr, r.acc, r.observations, -0.05, 0.1, step=0.01)
    assert curve[0, 0] == 0.0 and tau >= 0.0  # a stamp is the arrival time: capture is never later
    assert curve.shape[1] == 3 and np.all((curve[:, 2] >= 0) & (curve[:, 2] <= 1))


@pytest.mark.parametrize("m", [1, 3])
def test_compiled_cost_equals_the_numpy_reference(m):
    """The grid search runs the compiled window fits; they equal the numpy reference _cost."""
    from weldsense.fusion.time_offset import _cost, _cost_nb, gyro_integral

    rng = np.random.default_rng(11)
    t = np.arange(0.0, 12.0, 0.005)
    gyr = np.column_stack([np.sin(1.3 * t), 0.5 * np.cos(0.7 * t), 0.2 * np.sin(2.1 * t + 1)]) + 0.01 * rng.standard_normal((len(t), 3))
    G = gyro_integral(t, gyr)
    ta = np.arange(0.5, 11.5, 1 / 30)
    tb = ta + 1 / 30
    c = rng.standard_normal((3, m))
    dsig = (np.column_stack([np.interp(tb - 0.04, t, G[:, i]) - np.interp(ta - 0.04, t, G[:, i]) for i in range(3)]) @ c
            + 0.002 * rng.standard_normal((len(ta), m)))
    dsig[::37] += 0.05  # a few jumps for the Huber weights to meet
    wid = np.floor((ta - ta[0]) / 4.0).astype(int)
    win = [np.flatnonzero(wid == w) for w in np.unique(wid)]
    w0 = np.array([w[0] for w in win])
    w1 = np.array([w[-1] + 1 for w in win])
    for tau in (0.0, 0.0371, 0.04, 0.113):
        ref = _cost(tau, t, G, ta, tb, dsig, win)
        got = _cost_nb(tau, t, G, ta, tb, dsig, w0, w1, 4, np.empty(len(w0)))
        assert got == pytest.approx(ref, rel=1e-9, abs=1e-15)


def test_gyro_integral_of_interval_means_is_exact():
    """Samples that are interval means (the simulator's and most MEMS IMUs' convention) sum to
    the exact integral; the trapezoid over them lags by half a sample."""
    from weldsense.fusion.time_offset import gyro_integral

    t = np.arange(0.0, 2.0, 0.005)
    w = np.zeros((len(t), 3))
    w[1:, 0] = np.diff(np.sin(3 * t)) / np.diff(t)  # mean of 3 cos(3t) over (t_{k-1}, t_k]
    G = gyro_integral(t, w)
    assert np.allclose(G[:, 0], np.sin(3 * t), atol=1e-12)
    lag = gyro_integral(t, w, interval_mean=False)[:, 0]
    half = np.sin(3 * (t - 0.0025)) - np.sin(3 * (t[1] - 0.0025)) + lag[1]  # the integral half a sample late
    assert np.abs(lag - half)[1:].max() < 0.2 * np.abs(lag - np.sin(3 * t))[1:].max()


def test_choice_of_offset_trusts_the_cross_correlation_only_where_the_filter_agrees():
    from weldsense.fusion.time_offset import choose_time_offset

    # the filter used most frames: its curve decides
    assert choose_time_offset(0.048, 0.8, 0.161, 0.9, False) == (0.048, "filter innovations", True)
    # vision mostly lost: a clear cross-correlation that agrees with the filter's curve is used ...
    tau, method, confident = choose_time_offset(0.046, 0.3, 0.049, 0.5, False, 0.001)
    assert (tau, confident) == (0.049, True) and method == "cross-correlation"
    # ... one that does not (161 vs 43 ms: one of them is wrong) and is vague is not, and
    # nothing is confident
    tau, method, confident = choose_time_offset(0.043, 0.3, 0.161, 0.5, False, 0.02)
    assert (tau, confident) == (0.043, False) and "uncertain" in method
    # a sharp one that disagrees outweighs a filter that used few frames
    tau, method, confident = choose_time_offset(0.15, 0.3, 0.05, 0.8, False, 0.0008)
    assert (tau, confident) == (0.05, True) and method == "cross-correlation"
    # agreeing but vague, or of unknown error: used, said uncertain
    tau, method, confident = choose_time_offset(0.052, 0.3, 0.05, 0.8, False, 0.003)
    assert tau == 0.05 and not confident and "standard error 3.0 ms" in method
    assert choose_time_offset(0.052, 0.3, 0.05, 0.8, False)[1:] == ("cross-correlation (standard error unknown: uncertain)", False)
