"""Fusion benchmark: accuracy of every mode on simulator scenarios, and estimator throughput.

    .venv/bin/python benchmarks/fusion.py [--seeds 1 2] [--duration 20] [--quick]

For each scenario (gtaw-side, gmaw-marker, dropouts) and seed: RMSE (after the first 3 s)
of travel angle, work angle, travel speed (truth: DESIGN §3's causal 0.5 s slope of the
true tip x) and CTWD, for the modes imu, vision, imu+vision, thesis — with the real vision
tracker — and imu+vision with an ideal tracker (the simulator's pixels + 0.3 px noise),
plus the estimated time offset against the simulator's latency and the gyro-bias error
(max over the S axes) at 10 s, over 10 s to the last quarter second (the offline
smoother's), and at the last sample (the causal filter's).  Then the batch throughput
(IMU samples/s with vision updates at 30 Hz) of the causal filter and of the offline
forward + backward pair, and the per-sample latency of the live API.  Each pass also gets
the fused RMSE over the best single sensor's (``fused_over_best_single``: the angles against
the IMU alone and the camera alone, speed and CTWD against the camera), and each scenario
those ratios pooled over its seeds (``summary``).  Writes benchmarks/results/fusion.json.
"""

from __future__ import annotations

import argparse
import atexit
import json
import platform
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

from weldsense import pipeline
from weldsense.fusion import FusionEstimator, FusionSettings, Geometry, observations_to_rows
from weldsense.fusion.synthetic import make_run, observations_from_sim_truth
from weldsense.geometry import quantities as Q
from weldsense.geometry import quaternion as quat
from weldsense.imu.calibration import calibrate_imu
from weldsense.session.reader import load_session
from weldsense.sim import imu_unit_of, simulate

SCENARIOS = ["gtaw-side", "gmaw-marker", "dropouts"]
MODES = {"imu": (("imu",), "fusion"), "vision": (("vision",), "fusion"), "imu+vision": (("imu", "vision"), "fusion"), "thesis": (("imu", "vision"), "thesis")}


def errors(s, df):
    tr = s.truth
    tt = (df.t_ns.to_numpy() - s.t0_ns) * 1e-9
    qt = quat.normalize(np.column_stack([np.interp(tt, tr.t, tr.q[:, i]) for i in range(4)]))
    pt = np.column_stack([np.interp(tt, tr.t, tr.p[:, i]) for i in range(3)])
    sp = np.interp(tt, tr.t, 1000 * Q.travel_speed(tr.t, tr.p[:, 0]))
    m = tt > 3.0

    def rmse(e):
        e = np.asarray(e, float)[m]
        e = e[np.isfinite(e)]
        return float(np.sqrt(np.mean(e**2))) if len(e) else None

    # the orientation's error as a rotation in W, δ = 2 log(q̂ ⊗ q*): about the seam (x), across
    # it (y: what a side camera sees) and about the vertical (z: the heading).  For a torch
    # tilted θ from vertical along the seam the work angle's error is about δx + tan θ · δz, so
    # errors of opposite sign cancel in it (a sensor can look good on it by luck): each on its own
    q_est = df[["q_w", "q_x", "q_y", "q_z"]].to_numpy(float)
    ok = np.isfinite(q_est).all(axis=1)
    rot = np.full((len(df), 3), np.nan)
    if ok.any():
        d = quat.normalize(quat.multiply(q_est[ok], quat.conjugate(qt[ok])))
        rot[ok] = np.degrees(2.0 * quat.log(np.where(d[:, :1] < 0, -d, d)))
    return {
        "travel_angle_deg": rmse(df.travel_angle_deg - np.degrees(Q.travel_angle(qt))),
        "work_angle_deg": rmse(df.work_angle_deg - np.degrees(Q.work_angle(qt))),
        "travel_speed_mm_s": rmse(df.travel_speed_mm_s - sp),
        "ctwd_mm": rmse(df.ctwd_mm - 1000 * Q.ctwd(qt, pt)),
        "rotation_error_W_deg": {ax: rmse(rot[:, i]) for i, ax in enumerate(("about_seam_x", "across_y", "heading_z"))},
    }


def accuracy(seeds, duration):
    from weldsense.vision import track_session

    out = []
    tmp = Path(tempfile.mkdtemp(prefix="ws-bench-fusion-"))
    atexit.register(shutil.rmtree, tmp, True)  # the simulated sessions go with the run
    for scn in SCENARIOS:
        for seed in seeds:
            path = simulate(scn, seed=seed, out=tmp / f"{scn}-{seed}", duration_s=duration)
            s = load_session(path)
            lat = yaml.safe_load((path / "sim_truth.yaml").read_text())["camera"]["latency_s"]
            t0 = time.perf_counter()
            obs = track_session(s)
            t_vis = time.perf_counter() - t0
            row = {"scenario": scn, "seed": seed, "latency_s": lat, "vision_s": t_vis, "modes": {}}
            for name, (sensors, method) in MODES.items():
                t0 = time.perf_counter()
                res = pipeline.process(s, sensors=sensors, method=method, observations=obs)
                e = errors(s, res.estimates)
                e["process_s"] = time.perf_counter() - t0
                if name == "imu+vision":
                    row["time_offset_s"] = res.summary["time_offset_s"]
                    row.update(bias_errors(s, res))
                row["modes"][name] = e
            # the IMU calibrated as a user would: the same unit held still in 12 orientations
            # (imu-static with this session's unit), calibrate-imu, process --imu-calib
            static = simulate("imu-static", seed=seed, out=tmp / f"{scn}-{seed}-imu-static", imu_unit=imu_unit_of(path))
            st = load_session(static)
            calib = calibrate_imu(st.imu.gyr, st.imu.acc, st.imu.rate_hz, g=9.81)  # the simulated world's g
            res = pipeline.process(s, observations=obs, imu_calibration=calib)
            row["modes"]["imu+vision, IMU calibrated"] = errors(s, res.estimates)
            ideal = observations_from_sim_truth(s, seed=seed)
            res = pipeline.process(s, observations=ideal)
            row["modes"]["imu+vision (ideal tracker)"] = errors(s, res.estimates)
            row["time_offset_ideal_s"] = res.summary["time_offset_s"]
            row["fused_over_best_single"] = ratios(row["modes"])
            out.append(row)
            print_row(row)
    return out


def ratios(modes):
    """The fused RMSE over the best single sensor's on the same pass (the issue's "at least 2×
    better" is a ratio <= 0.5): the angles against the IMU alone and the camera alone, the
    tip's speed and CTWD against the camera (the IMU alone has no tip)."""
    f, i, v = modes["imu+vision"], modes["imu"], modes["vision"]
    out = {}
    for k in ("travel_angle_deg", "work_angle_deg", "travel_speed_mm_s", "ctwd_mm"):
        single = [m[k] for m in ((i, v) if k.endswith("_deg") else (v,)) if m.get(k)]
        out[k] = f[k] / min(single) if f.get(k) is not None and single else None
    return out


def _pool(rows, mode, key):
    """Root mean square over the passes of their RMSEs (None where no pass has one)."""
    v = [r["modes"][mode][key] for r in rows if r["modes"][mode].get(key) is not None]
    return float(np.sqrt(np.mean(np.square(v)))) if v else None


def summarize(rows):
    """Per scenario over its seeds: the passes whose every ratio is <= 0.5, and the ratio of the
    RMSEs pooled over the seeds (root mean square of the passes' RMSEs)."""
    out = {}
    for scn in dict.fromkeys(r["scenario"] for r in rows):
        rs = [r for r in rows if r["scenario"] == scn]
        pooled = {}
        for k in ("travel_angle_deg", "work_angle_deg", "travel_speed_mm_s", "ctwd_mm"):
            single = [x for x in ((_pool(rs, "imu", k), _pool(rs, "vision", k)) if k.endswith("_deg") else (_pool(rs, "vision", k),)) if x]
            fused = _pool(rs, "imu+vision", k)
            pooled[k] = fused / min(single) if single and fused is not None else None
        out[scn] = {"passes": len(rs),
                    "passes_all_ratios_at_most_half": sum(all(x is not None and x <= 0.5 for x in r["fused_over_best_single"].values()) for r in rs),
                    "pooled_ratio": pooled}
    return out


def bias_errors(s, res):
    tt = (res.estimates.t_ns.to_numpy() - s.t0_ns) * 1e-9
    b = np.asarray(res.diagnostics["gyro_bias_S"])
    bt = np.column_stack([np.interp(tt, s.truth.t, s.truth.b_w[:, i]) for i in range(3)])
    err = np.degrees(np.abs(b - bt)).max(axis=1)
    after = (tt >= 10.0) & (tt <= tt[-1] - 0.25)
    return {"gyro_bias_err_10s_deg_s": float(err[min(int(np.searchsorted(tt, 10.0)), len(tt) - 1)]),
            "gyro_bias_err_max_after_10s_deg_s": float(err[after].max()) if after.any() else None,
            "gyro_bias_err_deg_s": float(err[-1])}


def print_row(row):
    f3 = lambda v: f"{v:.3f}" if v is not None else "-"  # noqa: E731
    print(f"\n{row['scenario']} seed {row['seed']}: latency {1000 * row['latency_s']:.1f} ms, "
          f"estimated {1000 * row['time_offset_s']:.1f} ms (ideal tracker {1000 * row['time_offset_ideal_s']:.1f} ms), "
          f"gyro bias error at 10 s {f3(row['gyro_bias_err_10s_deg_s'])}, max after {f3(row['gyro_bias_err_max_after_10s_deg_s'])}, "
          f"final {f3(row['gyro_bias_err_deg_s'])} deg/s")
    print(f"  {'mode':<28}{'travel°':>9}{'work°':>9}{'speed mm/s':>12}{'CTWD mm':>10}   rotation error in W° (about seam / across / heading)")
    for name, e in row["modes"].items():
        f = lambda v: f"{v:.3f}" if v is not None else "-"  # noqa: E731
        r = e.get("rotation_error_W_deg", {})
        print(f"  {name:<28}{f(e['travel_angle_deg']):>9}{f(e['work_angle_deg']):>9}{f(e['travel_speed_mm_s']):>12}{f(e['ctwd_mm']):>10}   "
              + " / ".join(f(r.get(k)) for k in ("about_seam_x", "across_y", "heading_z")))
    q = row["fused_over_best_single"]
    print(f"  {'fused / best single sensor':<28}" + "".join(f"{f3(q[k]):>{w}}" for k, w in (("travel_angle_deg", 9), ("work_angle_deg", 9),
                                                                                         ("travel_speed_mm_s", 12), ("ctwd_mm", 10))))


def throughput(n_target=2_000_000):
    r = make_run(duration_s=20.0, rate_hz=1000.0, seed=1)
    reps = max(1, n_target // len(r.t))
    dt = r.t[1] - r.t[0]
    t = np.arange(reps * len(r.t)) * dt
    gyr = np.tile(r.gyr, (reps, 1))
    acc = np.tile(r.acc, (reps, 1))
    obs = []
    span = r.t[-1] + dt
    for k in range(reps):
        obs += [(st + k * span, ob) for st, ob in r.observations]
    rows = observations_to_rows(obs, r.latency_s)
    g = Geometry(R_TS=r.R_TS, t_TS=r.t_TS, torch_length_m=r.torch_length_m, camera=r.camera)
    FusionEstimator(FusionSettings(), g).run(t[:1000], gyr[:1000], acc[:1000], rows[:5])  # compile / load cache
    # CPU time of this process: the machine is shared, wall time measures the neighbours too.
    # The first full-size run also pays the first touch of its output memory (26 floats per
    # sample), which on a fresh virtual machine costs more than the filter itself; it is
    # reported apart ("cold"), and the filter's own rate is the best of three warm runs.
    first_touch = time.perf_counter()
    scratch = np.empty((len(t), 26))
    scratch[:] = 0.0
    first_touch = time.perf_counter() - first_touch
    del scratch
    runs = []
    for _ in range(4):
        est = FusionEstimator(FusionSettings(), g)
        t0, c0 = time.perf_counter(), time.process_time()
        est.run(t, gyr, acc, rows)
        runs.append((time.perf_counter() - t0, time.process_time() - c0))
    wall, cpu = min(r[0] for r in runs[1:]), min(r[1] for r in runs[1:])
    cold_wall, cold_cpu = runs[0]
    # the live path's compiled functions load (or compile) at their first call: a throwaway
    # estimator takes that, timed on its own, so the per-sample figure is the steady state
    warm = FusionEstimator(FusionSettings(), g)
    c0 = time.process_time()
    for k in range(200):
        warm.update_imu(t[k], gyr[k], acc[k])
    live_first = time.process_time() - c0
    live = FusionEstimator(FusionSettings(), g)
    n_live = 20000
    c0 = time.process_time()
    for k in range(n_live):
        live.update_imu(t[k], gyr[k], acc[k])
    per = (time.process_time() - c0) / n_live
    # offline: the forward run, the backward run and their combination (fusion.two_filter)
    from weldsense.fusion.two_filter import smooth_orientation

    pair = []
    for _ in range(2):
        est = FusionEstimator(FusionSettings(), g)
        c0 = time.process_time()
        fo = est.run(t, gyr, acc, rows)
        smooth_orientation(lambda: FusionEstimator(FusionSettings(), g), t, gyr, acc, rows, fo.rows, est.get_state(),
                           in_place=True, fwd_diag=fo.frame_diag)  # as process() runs it
        pair.append(time.process_time() - c0)
        del fo
    res = {"batch_samples": int(len(t)), "batch_vision_rows": int(len(rows)), "batch_cpu_s": cpu, "batch_wall_s": wall,
           "batch_samples_per_s": len(t) / cpu, "batch_samples_per_wall_s": len(t) / wall,
           "batch_cold_cpu_s": cold_cpu, "batch_cold_samples_per_s": len(t) / cold_cpu,
           "first_touch_of_output_memory_s": first_touch, "live_update_imu_us": per * 1e6, "live_first_200_samples_s": live_first,
           "one_hour_1kHz_s": 3.6e6 / (len(t) / cpu), "load_average": list(__import__("os").getloadavg()),
           "offline_smoothed_cpu_s": min(pair), "offline_smoothed_samples_per_s": len(t) / min(pair)}
    print(f"\nthroughput: {res['batch_samples_per_s'] / 1e6:.2f} M IMU samples per CPU-second in batch "
          f"({res['batch_samples_per_wall_s'] / 1e6:.2f} M per wall-second at load {res['load_average'][0]:.1f}) "
          f"({len(rows)} vision updates in {len(t)} samples); cold first run {res['batch_cold_samples_per_s'] / 1e6:.2f} M/s "
          f"(first touch of that much memory alone: {first_touch:.2f} s); live update_imu {res['live_update_imu_us']:.1f} µs/sample "
          f"(after its first 200 samples, which took {live_first:.2f} s: loading the compiled code), "
          f"one hour at 1 kHz in {res['one_hour_1kHz_s']:.1f} s; offline with the orientation smoother "
          f"(forward + backward + combination) {res['offline_smoothed_samples_per_s'] / 1e6:.2f} M samples per CPU-second")
    return res


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--quick", action="store_true", help="throughput only")
    args = ap.parse_args()
    out = {"machine": platform.platform(), "processor": platform.processor(), "python": platform.python_version()}
    out["throughput"] = throughput()
    if not args.quick:
        out["accuracy"] = accuracy(args.seeds, args.duration)
        out["summary"] = summarize(out["accuracy"])
        print("\nfused RMSE / best single sensor's, pooled over the seeds (passes with every ratio <= 0.5):")
        for scn, v in out["summary"].items():
            print(f"  {scn:<14}" + "  ".join(f"{k} {x:.2f}" if x is not None else f"{k} -" for k, x in v["pooled_ratio"].items())
                  + f"   ({v['passes_all_ratios_at_most_half']} of {v['passes']})")
    p = Path(__file__).parent / "results" / "fusion.json"
    p.write_text(json.dumps(out, indent=2) + "\n")
    print(f"\nwrote {p}")


if __name__ == "__main__":
    main()
