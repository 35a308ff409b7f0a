"""Attitude filter (src/weldsense/imu/attitude.py) on closed-form motions and on BROAD."""

from __future__ import annotations

import numpy as np
import pytest

from weldsense.errors import ConfigError
from weldsense.geometry import quaternion as quat
from weldsense.imu import attitude as att

G = 9.81
EZ = np.array([0.0, 0.0, 1.0])


def inclination(q_est, q_ref):
    """BROAD's inclination error 2 acos √(w² + z²) of q_est ⊗ q_ref* (rad)."""
    e = quat.multiply(q_est, quat.conjugate(q_ref))
    return 2.0 * np.arccos(np.clip(np.sqrt(e[..., 0] ** 2 + e[..., 3] ** 2), 0.0, 1.0))


def heading(q_est, q_ref):
    e = quat.multiply(q_est, quat.conjugate(q_ref))
    return 2.0 * np.arctan(np.abs(e[..., 3] / e[..., 0]))


def motion(
    rate_hz=100.0,
    duration_s=40.0,
    rest_s=8.0,
    seed=0,
    bias_dps=(0.6, -0.4, 0.3),
    gyr_noise=0.004,
    acc_noise=0.03,
    mag_field=None,
    amp_deg=40.0,
    acc_amp=1.0,
):
    """Closed-form motion: rest, then smooth rotation (sums of sines) and translation.

    q(t) = exp(φ(t)/2), φ a sum of sinusoids with seeded phases (heading included);
    body rate ω_k = 2 log(q_{k-1}* ⊗ q_k) / Ts, the rotation over the step ending at t_k
    (the filter's output k is the orientation after sample k);
    specific force f = R(t)ᵀ (p''(t) + g e_z), p'' closed form.  Bias and noise seeded.
    """
    rng = np.random.default_rng(seed)
    dt = 1.0 / rate_hz
    t = np.arange(int(duration_s * rate_hz) + 1) * dt
    ramp = np.clip((t - rest_s) / 2.0, 0.0, 1.0)  # motion fades in after the rest
    ramp = ramp * ramp * (3 - 2 * ramp)
    freqs = np.array([[0.13, 0.31], [0.17, 0.23], [0.07, 0.19]])
    ph = rng.uniform(0, 2 * np.pi, (3, 2))
    amp = np.deg2rad(amp_deg)
    phi = np.stack(
        [
            amp
            * ramp
            * (
                np.sin(2 * np.pi * freqs[i, 0] * t + ph[i, 0])
                + 0.5 * np.sin(2 * np.pi * freqs[i, 1] * t + ph[i, 1])
            )
            for i in range(3)
        ],
        axis=1,
    )
    phi[:, 2] *= 3.0  # larger heading swings
    q0 = quat.from_rotvec(np.deg2rad([10.0, -20.0, 30.0]))
    q = quat.multiply(q0, quat.from_rotvec(phi))
    w = 2.0 * quat.log(quat.multiply(quat.conjugate(q[:-1]), q[1:])) / dt
    w = np.vstack([w[:1], w])
    # position p = A sin(2π f t) per axis (during motion), p'' closed form
    fa = np.array([0.5, 0.7, 0.9])
    acc_w = (
        -acc_amp
        * (2 * np.pi * fa) ** 2
        / (2 * np.pi * fa).max() ** 2
        * ramp[:, None]
        * np.sin(2 * np.pi * fa * t[:, None] + ph[:, :1].T)
    )
    f_w = acc_w + G * EZ
    acc = quat.rotate_inverse(q, f_w)
    b = np.deg2rad(np.asarray(bias_dps))
    gyr = w + b + gyr_noise * rng.standard_normal(w.shape)
    acc = acc + acc_noise * rng.standard_normal(acc.shape)
    out = dict(t=t, q=q, gyr=gyr, acc=acc, bias=b, rate=rate_hz, rest_s=rest_s)
    if mag_field is not None:
        out["mag"] = quat.rotate_inverse(
            q, np.asarray(mag_field, float)
        ) + 0.2 * rng.standard_normal(acc.shape)
    return out


@pytest.mark.parametrize("gyro_forward", [False, True])
def test_numba_batch_equals_python_reference_and_per_sample(gyro_forward):
    m = motion(duration_s=14.0, rest_s=5.0, mag_field=[0.0, 20.0, -40.0], seed=3)
    n = len(m["t"])
    s = att.AttitudeSettings(mag=True, gyro_forward=gyro_forward)
    acc = m["acc"].copy()
    acc[900:1300] += np.array([4.0, 0.0, 2.0])  # a sustained push: rejection, then recovery
    m["acc"] = acc
    a = att.AttitudeFilter(s).update_batch(m["gyr"], m["acc"], 0.01, mag=m["mag"])
    b = att.AttitudeFilter(s).update_batch(m["gyr"], m["acc"], 0.01, mag=m["mag"], reference=True)
    np.testing.assert_allclose(a.q, b.q, atol=1e-12, rtol=0)
    np.testing.assert_allclose(a.bias, b.bias, atol=1e-12, rtol=0)
    np.testing.assert_array_equal(a.flags, b.flags)
    # the run visited every branch: start-up, rest, motion, rejection, magnetometer
    for flag in (att.RECOVERING, att.AT_REST, att.ACC_REJECTED, att.MAG_USED):
        assert np.any(a.flags & flag), flag
    assert np.any((a.flags & (att.AT_REST | att.RECOVERING)) == 0)
    f = att.AttitudeFilter(s)
    per = np.array([f.update(m["gyr"][k], m["acc"][k], 0.01, mag=m["mag"][k]) for k in range(n)])
    np.testing.assert_array_equal(per, a.q)
    assert f.flags == a.flags[-1]


@pytest.mark.parametrize("gyro_forward", [False, True])
def test_split_run_equals_unsplit_run(gyro_forward):
    m = motion(duration_s=20.0, seed=4)
    s = att.AttitudeSettings(gyro_forward=gyro_forward)
    whole = att.AttitudeFilter(s).update_batch(m["gyr"], m["acc"], 0.01)
    f1 = att.AttitudeFilter(s)
    k = 1234
    first = f1.update_batch(m["gyr"][:k], m["acc"][:k], 0.01)
    f2 = att.AttitudeFilter(s)
    f2.set_state(f1.get_state())
    second = f2.update_batch(m["gyr"][k:], m["acc"][k:], 0.01)
    np.testing.assert_array_equal(np.vstack([first.q, second.q]), whole.q)
    np.testing.assert_array_equal(np.vstack([first.bias, second.bias]), whole.bias)
    with pytest.raises(ConfigError, match="state"):
        f2.set_state(att.AttitudeState(np.zeros(3)))


def test_gyro_forward_indexing_matches_integrate_gyro():
    """gyro_forward=True: sample k covers [t_k, t_k+1], as quaternion.integrate_gyro (I1)."""
    m = motion(duration_s=10.0, seed=10, gyr_noise=0.0, bias_dps=(0, 0, 0))
    w_fwd = np.vstack([m["gyr"][1:], m["gyr"][-1:]])  # the same motion, forward-indexed
    off = dict(motion_bias=False, rest_bias=False)
    a = att.AttitudeFilter(att.AttitudeSettings(gyro_forward=True, **off)).update_batch(
        w_fwd, m["acc"], 0.01
    )
    b = att.AttitudeFilter(att.AttitudeSettings(**off)).update_batch(m["gyr"], m["acc"], 0.01)
    assert quat.angle_between(a.q, b.q).max() < 1e-9


def test_tilt_under_one_degree_and_bias_converges_at_rest():
    m = motion(seed=5)
    res = att.AttitudeFilter().update_batch(m["gyr"], m["acc"], 1.0 / m["rate"])
    inc = np.rad2deg(inclination(res.q, m["q"]))
    after_start = m["t"] > 3.5
    assert inc[after_start].max() < 1.0
    assert np.sqrt(np.mean(inc[after_start] ** 2)) < 0.5
    # rest detected during the rest phase (after rest_min_t) and not in motion
    rest_phase = (m["t"] > 2.0) & (m["t"] < m["rest_s"])
    assert res.rest[rest_phase].mean() > 0.95
    assert res.rest[m["t"] > m["rest_s"] + 3].mean() < 0.05
    # the bias estimate converges during the rest phase
    k_end = np.searchsorted(m["t"], m["rest_s"]) - 1
    err_dps = np.rad2deg(np.abs(res.bias[k_end] - m["bias"]))
    assert err_dps.max() < 0.05, err_dps
    # gyro-only (no bias estimation, no correction) would drift far more
    q_gyr = quat.integrate_gyro(m["q"][0], m["gyr"][1:], 1.0 / m["rate"])
    assert np.rad2deg(inclination(q_gyr, m["q"])).max() > 5 * inc[after_start].max()


def test_motion_bias_estimation_without_rest():
    m = motion(rest_s=0.0, duration_s=120.0, seed=6, bias_dps=(0.8, -0.6, 0.5))
    on = att.AttitudeFilter(att.AttitudeSettings(rest_bias=False)).update_batch(
        m["gyr"], m["acc"], 0.01
    )
    off = att.AttitudeFilter(att.AttitudeSettings(rest_bias=False, motion_bias=False)).update_batch(
        m["gyr"], m["acc"], 0.01
    )
    late = m["t"] > 60
    e_on = np.rad2deg(np.linalg.norm(on.bias - m["bias"], axis=1))
    assert e_on[late].mean() < 0.25 * np.rad2deg(np.linalg.norm(m["bias"]))
    inc_on = np.rad2deg(inclination(on.q, m["q"]))[late]
    inc_off = np.rad2deg(inclination(off.q, m["q"]))[late]
    assert np.sqrt(np.mean(inc_on**2)) < 0.6 * np.sqrt(np.mean(inc_off**2))


def test_taps_are_rejected():
    m = motion(seed=7)
    rng = np.random.default_rng(70)
    acc = m["acc"].copy()
    taps = rng.choice(np.arange(1000, len(acc) - 10), 15, replace=False)
    for k in taps:  # 30 ms ringing bursts of ~40 m/s²; the body does not move: net Δv = 0
        acc[k : k + 3] += 40.0 * rng.normal(size=3) * np.array([[0.5], [-1.0], [0.5]])
    res = att.AttitudeFilter().update_batch(m["gyr"], acc, 0.01)
    clean = att.AttitudeFilter().update_batch(m["gyr"], m["acc"], 0.01)
    inc = np.rad2deg(inclination(res.q, m["q"]))
    inc_clean = np.rad2deg(inclination(clean.q, m["q"]))
    assert inc[m["t"] > 3.5].max() < 1.0
    assert np.abs(inc - inc_clean).max() < 0.3
    # a naive filter that trusts each accelerometer sample (time constant 0.2 s) is thrown off
    naive = att.AttitudeFilter(att.AttitudeSettings(tau_acc_s=0.05, motion_bias=False))
    inc_naive = np.rad2deg(inclination(naive.update_batch(m["gyr"], acc, 0.01).q, m["q"]))
    assert inc_naive[taps + 1].max() > 3 * inc[taps + 1].max()


def test_sustained_acceleration_is_rejected_then_recovered():
    m = motion(seed=9)
    acc = m["acc"].copy()
    push = (m["t"] > 20) & (m["t"] < 24)
    acc[push] += quat.rotate_inverse(m["q"][push], np.array([4.0, 0.0, 4.0]))  # forward and up
    res = att.AttitudeFilter().update_batch(m["gyr"], acc, 0.01)
    assert res.acc_rejected[push].any()
    after = (m["t"] > 20) & (
        m["t"] < 30
    )  # the low-passed force stays off longer than acc_reject_max_s
    assert np.any(res.flags[after] & att.RECOVERING)
    assert not np.any(res.flags[m["t"] > 32] & (att.RECOVERING | att.ACC_REJECTED))

    # a brisk move: accelerate 1 s, decelerate 1 s (peak 1.2 m/s, then the torch stops again)
    acc = m["acc"].copy()
    for lo, sign in ((20.0, 1.0), (21.0, -1.0)):
        sl = (m["t"] >= lo) & (m["t"] < lo + 1.0)
        acc[sl] += quat.rotate_inverse(m["q"][sl], sign * np.array([1.0, 0.6, 0.3]))
    inc = np.rad2deg(inclination(att.AttitudeFilter().update_batch(m["gyr"], acc, 0.01).q, m["q"]))
    assert inc[m["t"] > 3.5].max() < 1.0


def test_magnetometer_heading_and_disturbance_rejection():
    field = np.array([0.0, 20.0, -40.0])  # north = +Y, dipping down
    m = motion(seed=8, mag_field=field, duration_s=60.0)
    mag = m["mag"].copy()
    dist = (m["t"] > 30) & (m["t"] < 40)
    mag[dist] += quat.rotate_inverse(m["q"][dist], np.array([25.0, 0.0, 0.0]))  # a magnet nearby
    q_true_enu = m["q"]  # truth is already in a north = +Y frame
    res = att.AttitudeFilter(att.AttitudeSettings(mag=True)).update_batch(
        m["gyr"], m["acc"], 0.01, mag=mag
    )
    hd = np.rad2deg(heading(res.q, q_true_enu))
    assert np.all(res.flags[dist & (m["t"] > 30.5)] & att.MAG_REJECTED)
    assert hd[(m["t"] > 10)].max() < 3.0
    naive = att.AttitudeFilter(
        att.AttitudeSettings(mag=True, mag_norm_th=10.0, mag_dip_th_deg=180.0)
    )
    hd_naive = np.rad2deg(
        heading(naive.update_batch(m["gyr"], m["acc"], 0.01, mag=mag).q, q_true_enu)
    )
    assert hd_naive[dist].max() > 3 * hd[dist].max()
    # without magnetometer the heading is free but the tilt is the same quality
    q6 = att.estimate_orientation(m["gyr"], m["acc"], m["rate"])
    assert np.rad2deg(inclination(q6, m["q"]))[m["t"] > 3.5].max() < 1.0


def test_settings_validation_and_estimate_orientation_shapes():
    with pytest.raises(ConfigError, match="tau_acc_s"):
        att.AttitudeSettings(tau_acc_s=-1.0)
    with pytest.raises(ConfigError, match="unknown key"):
        att.settings_from_dict({"tau": 3})
    with pytest.raises(ValueError, match="rate_hz"):
        att.estimate_orientation(np.zeros((3, 3)), np.zeros((3, 3)) + EZ * G, 0)
    q = att.estimate_orientation(np.zeros((5, 3)), np.tile(EZ * G, (5, 1)), 100.0)
    assert q.shape == (5, 4)
    np.testing.assert_allclose(q, np.tile(quat.IDENTITY, (5, 1)), atol=1e-15)
    import weldsense as ws

    assert ws.estimate_orientation is att.estimate_orientation


def test_missing_samples_are_bridged():
    m = motion(seed=11)
    gyr, acc = m["gyr"].copy(), m["acc"].copy()
    acc[0] = np.nan  # nothing to start from: skipped
    acc[1500:1520] = np.nan  # an accelerometer dropout
    gyr[2500] = np.nan  # one lost gyro sample
    res = att.AttitudeFilter().update_batch(gyr, acc, 0.01)
    ref = att.AttitudeFilter().update_batch(m["gyr"], m["acc"], 0.01)
    assert np.all(np.isfinite(res.q)) and np.all(np.isfinite(res.bias))
    assert res.acc_rejected[1500:1520].all() and res.acc_rejected[0]
    inc = np.rad2deg(inclination(res.q, m["q"]))
    assert inc[m["t"] > 3.5].max() < 1.0
    assert np.rad2deg(quat.angle_between(res.q[3000:], ref.q[3000:])).max() < 0.5
    py = att.AttitudeFilter().update_batch(gyr[:1600], acc[:1600], 0.01, reference=True)
    np.testing.assert_allclose(py.q, res.q[:1600], atol=1e-12, rtol=0)
