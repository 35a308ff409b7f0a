"""Plain RLS (I6) vs the switching predictor (I7) on a seeded simulated torch-angle signal.

Noise: variance of (output − clean angle) while the angle sways slowly; lag: samples
until the 5-sample-smoothed output covers half of a 15° step; speed: samples/s of the
numba batch call (filter_signal) and of the per-sample Python class.

    .venv/bin/python benchmarks/rls.py
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from weldsense.imu import rls

REPO = Path(__file__).resolve().parents[1]


def signal(seed, fs=100.0, noise_deg=0.5, step_deg=15.0):
    rng = np.random.default_rng(seed)
    t = np.arange(0, 60, 1 / fs)
    clean = 10 * np.sin(2 * np.pi * 0.05 * t + rng.uniform(0, 2 * np.pi)) + 2 * np.sin(
        2 * np.pi * 0.3 * t
    )
    clean = clean + step_deg * (t >= 30)
    return t, clean, clean + noise_deg * rng.standard_normal(len(t))


def noise_and_lag(t, clean, y, step_deg=15.0):
    quiet = (t > 5) & (t < 29)
    k0 = int(np.searchsorted(t, 30.0))
    err = np.convolve(y[k0 : k0 + 400] - clean[k0 : k0 + 400], np.ones(5) / 5, mode="valid")
    return float(np.var(y[quiet] - clean[quiet])), int(
        np.flatnonzero(np.abs(err) < 0.5 * step_deg)[0]
    )


def main():
    configs = [
        (4, 0.9, None),
        (4, 0.9, 2.0),
        (4, 0.95, None),
        (4, 0.95, 2.0),
        (8, 0.98, None),
        (8, 0.98, 1.5),
    ]
    rls.filter_signal(np.zeros(10), 4, 0.9, 1e-2)  # compile
    rls.filter_signal(np.zeros(10), 4, 0.9, 1e-2, threshold=1.0)
    rows = []
    print(
        f"{'order':>5s} {'lambda':>6s} {'threshold':>9s} {'noise var':>10s} {'lag':>5s} {'batch samp/s':>13s} {'python samp/s':>14s}"
    )
    for order, lam, th in configs:
        vs, ls = [], []
        tb = 0.0
        n = 0
        for seed in range(10):
            t, clean, x = signal(seed)
            t0 = time.perf_counter()
            y = rls.filter_signal(x, order, lam, 1e-2, th)
            tb += time.perf_counter() - t0
            n += len(x)
            v, lag = noise_and_lag(t, clean, y)
            vs.append(v)
            ls.append(lag)
        t, clean, x = signal(0)
        p = (
            rls.ARPredictor(order, lam, 1e-2)
            if th is None
            else rls.SwitchingPredictor(order, lam, 1e-2, th)
        )
        t0 = time.perf_counter()
        for v in x[:2000]:
            p.update(v)
        tp = time.perf_counter() - t0
        row = dict(
            order=order,
            lam=lam,
            threshold=th,
            noise_var_deg2=float(np.mean(vs)),
            lag_samples=float(np.mean(ls)),
            batch_samples_per_s=n / tb,
            python_samples_per_s=2000 / tp,
        )
        rows.append(row)
        print(
            f"{order:5d} {lam:6.3f} {str(th):>9s} {row['noise_var_deg2']:10.4f} {row['lag_samples']:5.1f} "
            f"{row['batch_samples_per_s']:13.3g} {row['python_samples_per_s']:14.3g}"
        )
    print("input noise variance: 0.25 deg² (0.5° white noise), 100 Hz, 10 seeds")
    out = REPO / "benchmarks" / "results" / "rls.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"input_noise_var_deg2": 0.25, "rows": rows}, indent=2))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
