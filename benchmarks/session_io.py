"""Session folder I/O speed: write and load a one-hour 1 kHz IMU recording (3.6 M rows).

    python benchmarks/session_io.py [--minutes 60] [--rate 1000]

Prints a table and writes benchmarks/results/session_io.json.  Values are full
float64 doubles (17 significant digits, the worst case for the text format).
"""

from __future__ import annotations

import argparse
import json
import platform
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from weldsense.session import ImuSensor, Rig, SessionWriter, load_session


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=60.0)
    ap.add_argument("--rate", type=float, default=1000.0)
    args = ap.parse_args()
    n = int(args.minutes * 60 * args.rate)
    rng = np.random.default_rng(0)
    t_ns = 1_700_000_000_000_000_000 + np.round(np.arange(n) * (1e9 / args.rate)).astype(np.int64)
    gyr = rng.normal(size=(n, 3))
    acc = rng.normal(size=(n, 3)) + [0, 0, 9.81]
    tmp = Path(tempfile.mkdtemp(prefix="weldsense-bench-"))
    try:
        out = tmp / "s"
        t = time.perf_counter()
        with SessionWriter(out, rig=Rig(), imu_sensor=ImuSensor(rate_hz=args.rate)) as w:
            step = 100_000  # blocks, as the simulator writes
            for i in range(0, n, step):
                w.add_imu(t_ns[i : i + step], gyr[i : i + step], acc[i : i + step])
        t_write = time.perf_counter() - t
        size_mb = (out / "mav0/imu0/data.csv").stat().st_size / 1e6
        t = time.perf_counter()
        s = load_session(out)
        t_load = time.perf_counter() - t
        exact = bool(
            np.array_equal(s.imu.t_ns, t_ns)
            and np.array_equal(s.imu.gyr, gyr)
            and np.array_equal(s.imu.acc, acc)
        )
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    res = {
        "rows": n,
        "csv_mb": round(size_mb, 1),
        "write_s": round(t_write, 2),
        "load_s": round(t_load, 2),
        "load_rows_per_s": round(n / t_load),
        "bit_exact": exact,
        "machine": f"{platform.machine()} {platform.processor() or ''}".strip(),
        "python": platform.python_version(),
    }
    print(f"{'rows':>10} {'CSV MB':>8} {'write s':>8} {'load s':>7} {'exact':>6}")
    print(f"{n:>10} {size_mb:>8.1f} {t_write:>8.2f} {t_load:>7.2f} {str(exact):>6}")
    dest = Path(__file__).resolve().parent / "results" / "session_io.json"
    dest.parent.mkdir(parents=True, exist_ok=True)
    dest.write_text(json.dumps(res, indent=2) + "\n")


if __name__ == "__main__":
    main()
