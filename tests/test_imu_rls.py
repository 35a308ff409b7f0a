"""RLS (I6) and the switching predictor (I7)."""

from __future__ import annotations

import numpy as np
import pytest

from weldsense.errors import ConfigError
from weldsense.imu import rls


def test_rls_lambda_one_equals_batch_least_squares():
    rng = np.random.default_rng(0)
    n, p = 400, 5
    U = rng.normal(size=(n, p))
    w_true = rng.normal(size=p)
    d = U @ w_true + 0.1 * rng.normal(size=n)
    f = rls.RLS(p, lam=1.0, sigma=1e-9)
    for u, y in zip(U, d, strict=True):
        f.update(u, y)
    w_ls = np.linalg.lstsq(U, d, rcond=None)[0]
    np.testing.assert_allclose(f.W, w_ls, atol=1e-8)
    # with forgetting, it is the weighted least squares with weights λ^(n-1-k)
    lam = 0.98
    f = rls.RLS(p, lam=lam, sigma=1e-9)
    for u, y in zip(U, d, strict=True):
        f.update(u, y)
    sw = np.sqrt(lam ** np.arange(n - 1, -1, -1))
    np.testing.assert_allclose(
        f.W, np.linalg.lstsq(U * sw[:, None], d * sw, rcond=None)[0], atol=1e-7
    )


def test_rls_complex_and_vector_outputs():
    rng = np.random.default_rng(1)
    n, p = 300, 3
    U = rng.normal(size=(n, p)) + 1j * rng.normal(size=(n, p))
    W_true = rng.normal(size=(p, 2)) + 1j * rng.normal(size=(p, 2))
    D = U @ W_true.conj()  # d = Wᴴ U per row
    f = rls.RLS(p, lam=1.0, sigma=1e-9, outputs=2, dtype=complex)
    for u, dd in zip(U, D, strict=True):
        f.update(u, dd)
    np.testing.assert_allclose(f.W, W_true, atol=1e-8)


def test_ar_prediction_of_a_sinusoid_and_horizon():
    # a sampled sinusoid is an exact AR(2): x_n = 2cos(ωT) x_{n-1} − x_{n-2}
    t = np.arange(600)
    x = np.sin(0.05 * t)
    p = rls.ARPredictor(order=2, lam=1.0, sigma=1e-6)
    y = np.array([p.update(v) for v in x[:500]])
    assert np.abs(y[100:] - x[100:500]).max() < 1e-5
    np.testing.assert_allclose(p.rls.W, [2 * np.cos(0.05), -1.0], atol=1e-5)
    assert abs(p.predict(20) - x[519]) < 1e-3  # 20 samples ahead


def test_batch_equals_per_sample_reference():
    rng = np.random.default_rng(2)
    x = np.cumsum(rng.normal(size=2000)) * 0.1 + rng.normal(size=2000) * 0.3
    for threshold in (None, 0.8):
        cls = (
            rls.ARPredictor(4, 0.95, 1e-2)
            if threshold is None
            else rls.SwitchingPredictor(4, 0.95, 1e-2, threshold)
        )
        ref = np.array([cls.update(v) for v in x])
        np.testing.assert_allclose(rls.filter_signal(x, 4, 0.95, 1e-2, threshold), ref, atol=1e-9)
    two = rls.filter_signal(np.stack([x, -x], axis=1), 4, 0.95, 1e-2)
    np.testing.assert_allclose(two[:, 1], -two[:, 0], atol=1e-9)
    with pytest.raises(ConfigError, match="forgetting"):
        rls.RLS(3, lam=1.5)
    with pytest.raises(ConfigError, match="threshold"):
        rls.SwitchingPredictor(3, threshold=0)


def angle_signal(seed, fs=100.0, noise_deg=0.5, step_deg=15.0):
    """A torch angle: slow sway, a step (the welder re-grips) at 30 s, seeded sensor noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(0, 60, 1 / fs)
    clean = 10 * np.sin(2 * np.pi * 0.05 * t + rng.uniform(0, 2 * np.pi)) + 2 * np.sin(
        2 * np.pi * 0.3 * t
    )
    clean = clean + step_deg * (t >= 30)
    return t, clean, clean + noise_deg * rng.standard_normal(len(t))


def noise_and_lag(t, clean, y, step_deg=15.0):
    """Output noise variance (before the step) and the lag (samples) to cover half the step."""
    quiet = (t > 5) & (t < 29)
    var = float(np.var(y[quiet] - clean[quiet]))
    k0 = int(np.searchsorted(t, 30.0))
    err = np.convolve(y[k0 : k0 + 400] - clean[k0 : k0 + 400], np.ones(5) / 5, mode="valid")
    lag = int(np.flatnonzero(np.abs(err) < 0.5 * step_deg)[0])
    return var, lag


def test_switching_predictor_trades_noise_for_delay():
    out = []
    for seed in range(6):
        t, clean, x = angle_signal(seed)
        plain = rls.filter_signal(x, order=4, lam=0.9, sigma=1e-2)
        switch = rls.filter_signal(x, order=4, lam=0.9, sigma=1e-2, threshold=2.0)
        out.append(noise_and_lag(t, clean, plain) + noise_and_lag(t, clean, switch))
    v_plain, l_plain, v_sw, l_sw = np.array(out).mean(axis=0)
    print(v_plain, l_plain, v_sw, l_sw)
    assert v_sw < 0.9 * v_plain  # less noise
    assert l_sw > l_plain  # more delay after the step
