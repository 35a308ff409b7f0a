"""BROAD benchmark: our attitude filter against VQF, BasicVQF, x-io Fusion (imufusion) and ahrs.

Every method runs on every trial of ../shared/data/broad in the same process.
Error (BROAD's own metric, Laidig et al. 2021): q_err = q_est ⊗ q_ref* in the
earth frame; inclination = 2 acos √(w² + z²), heading = 2 atan |z / w| after
removing each trial's constant heading offset (6D estimates have an arbitrary
heading); RMSE over samples whose `movement` flag is set, NaN references
skipped.  Inclination does not depend on the heading offset.

    .venv/bin/python benchmarks/broad.py [--data DIR] [--out benchmarks/results/broad.json]

Prints a table (6D inclination RMSE per trial, mean, samples/s of each batch call,
the fastest of --repeat runs per trial)
and writes the JSON.  Cite BROAD (doi:10.3390/data6070072) when reporting.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import h5py
import numpy as np

from weldsense.geometry import quaternion as quat
from weldsense.imu.attitude import estimate_orientation

REPO = Path(__file__).resolve().parents[1]
G = 9.81


def load(p):
    with h5py.File(p, "r") as f:
        return dict(
            gyr=np.ascontiguousarray(f["imu_gyr"][:]),
            mag=np.ascontiguousarray(f["imu_mag"][:]),
            acc=np.ascontiguousarray(f["imu_acc"][:]),
            ref=f["opt_quat"][:],
            mov=f["movement"][:].astype(bool),
            rate=float(f.attrs["sampling_rate"]),
        )


def errors_deg(q_est, q_ref, mov):
    """Inclination RMSE and heading RMSE (constant offset removed), degrees."""
    ok = mov & np.all(np.isfinite(q_ref), axis=1) & np.all(np.isfinite(q_est), axis=1)
    e = quat.multiply(q_est[ok], quat.conjugate(q_ref[ok]))
    inc = 2.0 * np.arccos(np.clip(np.sqrt(e[:, 0] ** 2 + e[:, 3] ** 2), 0.0, 1.0))
    # heading offset: the mean heading of q_err (circular mean of its yaw), removed before scoring
    yaw = 2.0 * np.arctan2(e[:, 3], e[:, 0])
    off = np.arctan2(np.mean(np.sin(yaw)), np.mean(np.cos(yaw)))
    e2 = quat.multiply(quat.from_rotvec(np.array([0.0, 0.0, -off])), e)
    hd = 2.0 * np.arctan(np.abs(e2[:, 3] / e2[:, 0]))
    r = lambda a: float(np.rad2deg(np.sqrt(np.mean(a**2))))  # noqa: E731
    return r(inc), r(hd)


def z_up(q, acc):
    """Express an estimate in a Z-up earth frame: if its gravity points down (NED), flip by 180° about X."""
    n = min(200, len(q))
    up = np.mean(quat.rotate(q[:n], acc[:n])[:, 2])
    return q if up > 0 else quat.multiply(np.array([0.0, 1.0, 0.0, 0.0]), q)


def run_ours(d):
    return estimate_orientation(d["gyr"], d["acc"], d["rate"])


def run_vqf(d):
    import vqf

    return vqf.VQF(1.0 / d["rate"]).updateBatch(d["gyr"], d["acc"])["quat6D"]


def run_basicvqf(d):
    import vqf

    return vqf.BasicVQF(1.0 / d["rate"]).updateBatch(d["gyr"], d["acc"])["quat6D"]


def run_fusion(d):
    import imufusion

    dt = 1.0 / d["rate"]
    ahrs = imufusion.Ahrs()
    try:
        ahrs.set_sample_period(dt)
        step = lambda g, a: ahrs.update_no_magnetometer(g, a)  # noqa: E731
        step(np.zeros(3), np.array([0, 0, 1.0]))
        ahrs.restart()
    except TypeError:
        step = lambda g, a: ahrs.update_no_magnetometer(g, a, dt)  # noqa: E731
    gd = np.rad2deg(d["gyr"])
    ag = d["acc"] / G
    out = np.empty((len(gd), 4))
    for k in range(len(gd)):
        step(gd[k], ag[k])
        out[k] = ahrs.get_quaternion()
    return out


def run_madgwick(d):
    from ahrs.filters import Madgwick

    return Madgwick(gyr=d["gyr"], acc=d["acc"], frequency=d["rate"]).Q


def run_mahony(d):
    from ahrs.filters import Mahony

    return Mahony(gyr=d["gyr"], acc=d["acc"], frequency=d["rate"]).Q


def run_ours_9d(d):
    return estimate_orientation(d["gyr"], d["acc"], d["rate"], mag=d["mag"])


def run_vqf_9d(d):
    import vqf

    return vqf.VQF(1.0 / d["rate"]).updateBatch(d["gyr"], d["acc"], d["mag"])["quat9D"]


METHODS_9D = {"weldsense 9D": run_ours_9d, "vqf.VQF 9D": run_vqf_9d}


def errors_9d_deg(q_est, q_ref, mov):
    """Inclination and absolute heading RMSE (no offset removed: the field gives north), degrees."""
    ok = mov & np.all(np.isfinite(q_ref), axis=1) & np.all(np.isfinite(q_est), axis=1)
    e = quat.multiply(q_est[ok], quat.conjugate(q_ref[ok]))
    inc = 2.0 * np.arccos(np.clip(np.sqrt(e[:, 0] ** 2 + e[:, 3] ** 2), 0.0, 1.0))
    hd = 2.0 * np.arctan(np.abs(e[:, 3] / e[:, 0]))
    r = lambda a: float(np.rad2deg(np.sqrt(np.mean(a**2))))  # noqa: E731
    return r(inc), r(hd)


SLOW = {"imufusion.Ahrs", "ahrs.Madgwick", "ahrs.Mahony"}  # per-sample Python loops: timed once

METHODS = {
    "weldsense": run_ours,
    "vqf.VQF": run_vqf,
    "vqf.BasicVQF": run_basicvqf,
    "imufusion.Ahrs": run_fusion,
    "ahrs.Madgwick": run_madgwick,
    "ahrs.Mahony": run_mahony,
}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(REPO.parent / "shared" / "data" / "broad"))
    ap.add_argument("--out", default=str(REPO / "benchmarks" / "results" / "broad.json"))
    ap.add_argument("--methods", default=",".join(METHODS), help="comma-separated subset")
    ap.add_argument(
        "--repeat",
        type=int,
        default=3,
        help="time each batch call this often and keep the fastest (the machine is shared)",
    )
    args = ap.parse_args(argv)
    files = sorted(Path(args.data).glob("*.hdf5"))
    if not files:
        raise SystemExit(f"no BROAD trials in {args.data}")
    trials = {p.stem: load(p) for p in files}
    names = [m for m in args.methods.split(",") if m]
    run_ours(
        {
            k: v[:100] if isinstance(v, np.ndarray) else v
            for k, v in next(iter(trials.values())).items()
        }
    )  # compile
    res = {
        m: {"inclination_deg": {}, "heading_deg": {}, "seconds": 0.0, "samples": 0} for m in names
    }
    for name in names:
        fn = METHODS[name]
        for tname, d in trials.items():
            try:
                best = np.inf
                for _ in range(args.repeat if name not in SLOW else 1):
                    t0 = time.perf_counter()
                    q = np.asarray(fn(d), dtype=float)
                    best = min(best, time.perf_counter() - t0)
            except ImportError as exc:
                print(f"{name}: not installed ({exc}); pip install -e '.[bench]'")
                break
            res[name]["seconds"] += best
            res[name]["samples"] += len(d["gyr"])
            q = z_up(q, d["acc"])
            inc, hd = errors_deg(q, d["ref"], d["mov"])
            res[name]["inclination_deg"][tname] = inc
            res[name]["heading_deg"][tname] = hd
    tn = list(trials)
    short = [t.split("_")[0] for t in tn]
    print("6D inclination RMSE (deg) on BROAD; heading RMSE after removing a constant offset")
    print(f"{'method':16s} " + " ".join(f"{s:>6s}" for s in short) + "   mean  heading  samples/s")
    for name in names:
        r = res[name]
        if not r["inclination_deg"]:
            continue
        inc = [r["inclination_deg"][t] for t in tn]
        r["mean_inclination_deg"] = float(np.mean(inc))
        r["mean_heading_deg"] = float(np.mean([r["heading_deg"][t] for t in tn]))
        r["samples_per_s"] = r["samples"] / r["seconds"]
        print(
            f"{name:16s} "
            + " ".join(f"{v:6.3f}" for v in inc)
            + f" {r['mean_inclination_deg']:6.3f} {r['mean_heading_deg']:8.2f} {r['samples_per_s']:10.3g}"
        )
    print(
        "\n9D (magnetometer on): heading RMSE (deg, absolute, ENU north) per trial, mean; inclination mean"
    )
    res9 = {}
    for name, fn in METHODS_9D.items():
        try:
            rows = [
                errors_9d_deg(z_up(np.asarray(fn(d), float), d["acc"]), d["ref"], d["mov"])
                for d in trials.values()
            ]
        except ImportError as exc:
            print(f"{name}: not installed ({exc})")
            continue
        res9[name] = {
            "heading_deg": dict(zip(tn, [h for _, h in rows], strict=True)),
            "inclination_deg": dict(zip(tn, [i for i, _ in rows], strict=True)),
        }
        print(
            f"{name:16s} "
            + " ".join(f"{h:6.2f}" for _, h in rows)
            + f" {np.mean([h for _, h in rows]):6.2f}  incl {np.mean([i for i, _ in rows]):.3f}"
        )
    meta = {
        "machine": platform.machine(),
        "processor": platform.processor(),
        "python": platform.python_version(),
        "cpus": __import__("os").cpu_count(),
        "trials": tn,
    }
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(
        json.dumps({"meta": meta, "results": res, "results_9d": res9}, indent=2)
    )
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
