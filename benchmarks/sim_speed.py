"""Simulator speed: wall and CPU time to write each scenario's session at its default length.

    python benchmarks/sim_speed.py [--scenarios gtaw-side,gmaw-marker] [--seed 0]

Prints a table and writes benchmarks/results/sim_speed.json.  The frame loop renders
on the main thread while PNG encoding runs on a second one, so wall time on two
idle cores is close to max(render, encode); on a loaded machine it grows.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import tempfile
import time
from pathlib import Path

from weldsense.sim import SCENARIOS, simulate


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", default=",".join(SCENARIOS))
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    rows = []
    tmp = Path(tempfile.mkdtemp(prefix="weldsense-sim-bench-"))
    try:
        for name in args.scenarios.split(","):
            out = tmp / name
            load0 = os.getloadavg()[0]
            w0, c0 = time.perf_counter(), time.process_time()
            simulate(name, seed=args.seed, out=out)
            wall, cpu = time.perf_counter() - w0, time.process_time() - c0
            frames = len(list((out / "mav0/cam0/data").glob("*.png"))) if (out / "mav0/cam0/data").is_dir() else 0
            rows.append({"scenario": name, "duration_s": SCENARIOS[name].duration_s, "frames": frames,
                         "wall_s": round(wall, 2), "cpu_s": round(cpu, 2),
                         "ms_per_frame_wall": round(1000 * wall / frames, 1) if frames else None,
                         "load_avg_1min_before": round(load0, 2)})
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    print(f"{'scenario':<12} {'length s':>8} {'frames':>6} {'wall s':>7} {'cpu s':>7} {'ms/frame':>8} {'load':>5}")
    for r in rows:
        mpf = "" if r["ms_per_frame_wall"] is None else f"{r['ms_per_frame_wall']:.1f}"
        print(f"{r['scenario']:<12} {r['duration_s']:>8.1f} {r['frames']:>6} {r['wall_s']:>7.2f} {r['cpu_s']:>7.2f} "
              f"{mpf:>8} {r['load_avg_1min_before']:>5.2f}")
    res = Path(__file__).resolve().parent / "results"
    res.mkdir(exist_ok=True)
    (res / "sim_speed.json").write_text(json.dumps(
        {"machine": {"platform": platform.platform(), "cpus": os.cpu_count(), "python": platform.python_version()},
         "results": rows}, indent=2))


if __name__ == "__main__":
    main()
