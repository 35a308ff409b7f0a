"""Robustness: the whole pipeline on cameras, torches and rigs it was not developed on.

Each probe is a simulator scenario with one thing changed (a monochrome camera, a wide lens,
a far or yawed camera, a thin or long torch, a pulled torch, another frame or IMU rate, no
T_BS in imu0/sensor.yaml, a fillet's work angle, a GMAW torch followed by its silhouette, ...).  For each: the tracker's share of good frames, its axis RMS
on them and the frames wrong by more than 5° yet marked good (must be 0), then RMSE after
the first 3 s of the fused and the vision-only estimates against simulator truth (as
benchmarks/fusion.py computes them) and the estimated time offset against the latency.

    .venv/bin/python benchmarks/robustness.py [--duration 14] [--jobs 2]

Prints a table and writes benchmarks/results/robustness.json.
"""

from __future__ import annotations

import argparse
import json
import platform
import shutil
import sys
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import pandas as pd
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))

#: (name, scenario, seed, overrides)
PROBES = [
    ("baseline", "gtaw-side", 3, {}),
    ("monochrome camera", "gtaw-side", 3, {"color": False}),
    ("wide lens (fx 420, k1 -0.35)", "gtaw-side", 3, {"fx_px": 420.0, "k1": -0.35}),
    ("camera at 0.6 m", "gtaw-side", 3, {"camera_distance_m": 0.6}),
    ("camera yawed 15 deg", "gtaw-side", 3, {"camera_yaw_deg": 15.0}),
    ("camera nearly level (2 deg)", "gtaw-side", 3, {"camera_elevation_deg": 2.0}),
    ("1280x720, fx 1200", "gtaw-side", 3, {"width": 1280, "height": 720, "fx_px": 1200.0}),
    ("thin torch (radius 7 mm)", "gtaw-side", 3, {"torch_radius_m": 0.007}),
    ("long torch (0.25 m)", "gtaw-side", 3, {"torch_length_m": 0.25}),
    ("pulled torch (-15 deg)", "gtaw-side", 3, {"travel_angle_deg": -15.0}),
    ("15 fps camera", "gtaw-side", 3, {"camera_fps": 15.0}),
    ("1000 Hz IMU", "gtaw-side", 3, {"imu_rate_hz": 1000.0}),
    ("no T_BS (mounting estimated)", "dropouts", 3, {"mounting_known": False}),
    ("marker, camera at 0.7 m", "gmaw-marker", 3, {"camera_distance_m": 0.7}),
    ("fillet, work angle 45 deg", "gtaw-fillet", 3, {}),
    ("GMAW in silhouette mode (weave)", "weave", 3, {}),
]


def run_probe(args):
    i, (name, scenario, seed, overrides), duration, root = args
    from fusion import errors
    from weldsense import pipeline
    from weldsense.session.reader import load_session
    from weldsense.sim import simulate
    from weldsense.vision import track_session

    path = simulate(scenario, seed=seed, out=Path(root) / f"probe-{i}", duration_s=duration, **overrides)
    try:
        s = load_session(path)
        obs = track_session(s)
        truth = pd.read_csv(path / "mav0" / "cam0" / "truth.csv")
        t_true = (truth["t_ns"].to_numpy() - s.t0_ns) * 1e-9
        idx = np.array([int(np.argmin(np.abs(t_true - o.t))) for o in obs], int)
        good = np.array([o.is_good for o in obs], bool)
        err = np.degrees((np.array([o.angle_rad for o in obs]) - truth["axis_angle_rad"].to_numpy()[idx] + np.pi) % (2 * np.pi) - np.pi)
        fused = pipeline.process(s, observations=obs)
        vision = pipeline.process(s, sensors=("vision",), observations=obs)
        lat = yaml.safe_load((path / "sim_truth.yaml").read_text())["camera"]["latency_s"]
        return {
            "probe": name, "scenario": scenario, "seed": seed, "overrides": overrides,
            "good_frac": float(good.sum() / max(1, len(truth))),
            "axis_rms_good_deg": float(np.sqrt(np.mean(err[good] ** 2))) if good.any() else None,
            "wrong_but_good": int((np.abs(err[good]) > 5.0).sum()),
            "fused": errors(s, fused.estimates),
            "vision": errors(s, vision.estimates),
            "time_offset_err_ms": 1000.0 * (fused.summary["time_offset_s"] - lat),
            # how the camera sees the seam: what a tip off the side plane costs along it and in height
            "camera_view": {k: (fused.summary.get("camera_view") or {}).get(k) for k in
                            ("yaw_deg", "look_down_deg", "travel_mm_per_mm_off_plane", "height_mm_per_mm_off_plane")},
        }
    finally:
        shutil.rmtree(path, ignore_errors=True)


def _f(v, fmt="{:.2f}"):
    return "-" if v is None else fmt.format(v)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=14.0)
    ap.add_argument("--jobs", type=int, default=2)
    a = ap.parse_args()
    root = tempfile.mkdtemp(prefix="ws-bench-robust-")
    try:
        with ProcessPoolExecutor(max_workers=a.jobs) as ex:
            rows = list(ex.map(run_probe, [(i, p, a.duration, root) for i, p in enumerate(PROBES)]))
    finally:
        shutil.rmtree(root, ignore_errors=True)
    print(f"{'probe':<30}{'good':>6}{'axis°':>7}{'wrong':>6} | fused: {'travel°':>7}{'work°':>7}{'mm/s':>6}{'CTWD':>6} | "
          f"vision: {'travel°':>7}{'mm/s':>6}{'CTWD':>6} | {'Δt ms':>6} | view: {'yaw°':>5}{'down°':>6}{'x/mm':>5}{'z/mm':>5}")
    for r in rows:
        fu, vi, cv = r["fused"], r["vision"], r["camera_view"]
        print(f"{r['probe']:<30}{r['good_frac']:>6.2f}{_f(r['axis_rms_good_deg']):>7}{r['wrong_but_good']:>6} | "
              f"{_f(fu['travel_angle_deg']):>15}{_f(fu['work_angle_deg']):>7}{_f(fu['travel_speed_mm_s']):>6}{_f(fu['ctwd_mm']):>6} | "
              f"{_f(vi['travel_angle_deg']):>16}{_f(vi['travel_speed_mm_s']):>6}{_f(vi['ctwd_mm']):>6} | {r['time_offset_err_ms']:>+6.1f} | "
              f"{_f(cv['yaw_deg'], '{:+.1f}'):>11}{_f(cv['look_down_deg'], '{:.1f}'):>6}{_f(cv['travel_mm_per_mm_off_plane']):>5}"
              f"{_f(cv['height_mm_per_mm_off_plane']):>5}")
    out = Path(__file__).resolve().parent / "results" / "robustness.json"
    out.write_text(json.dumps({"machine": platform.platform(), "python": platform.python_version(),
                               "duration_s": a.duration, "probes": rows}, indent=1))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
