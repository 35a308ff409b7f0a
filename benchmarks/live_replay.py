"""``replay:`` of a 60 s session at 10x through the whole live path: wall time and agreement.

Simulates a 60 s gtaw-side session (200 Hz IMU, 30 fps camera), then runs
``weldsense live --source replay:SESSION?speed=10 --exit-when-done`` twice — IMU only and
IMU + vision — timing the whole command (wall: start-up, the stream, shutdown;
``--no-process``, so the offline processing at the end is not counted) and the stream
itself (from the engine's start until its last event was processed, as the command
prints it), and compares the recorded live
estimates (PASS/live_estimates.csv: the settled rows) with ``weldsense.pipeline.process``
(batch) and with ``weldsense.live.offline.reprocess`` (the per-sample path run offline),
and the rows the dashboard showed (``reprocess(rows="shown")``) with the batch.  The
agreement is given over the whole pass and after its first 5 s (the first time-offset
estimates).  Prints a table, writes benchmarks/results/live_replay.json.

    .venv/bin/python benchmarks/live_replay.py [--duration 60] [--speed 10]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import platform
import re
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

from weldsense.cli import main as cli
from weldsense.live.offline import reprocess
from weldsense.pipeline import process
from weldsense.session.reader import load_session
from weldsense.sim import simulate


def _wrap(d):
    return (np.asarray(d) + 180.0) % 360.0 - 180.0


def _gap(a: pd.DataFrame, b: pd.DataFrame, after_s: float = 5.0) -> dict:
    m = a.merge(b, on="t_ns", suffixes=("_a", "_b"))
    late = (m["t_ns"] - m["t_ns"].iloc[0]).to_numpy() > after_s * 1e9
    out = {}
    for col in ("travel_angle_deg", "work_angle_deg"):
        d = np.abs(_wrap(m[col + "_a"] - m[col + "_b"]))
        out[col] = {"median": float(np.nanmedian(d)), "p99": float(np.nanpercentile(d, 99)), "max": float(np.nanmax(d)),
                    f"p99_after_{after_s:g}s": float(np.nanpercentile(d[late], 99)),
                    f"max_after_{after_s:g}s": float(np.nanmax(d[late]))}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=60.0, help="session length (s)")
    ap.add_argument("--speed", type=float, default=10.0)
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "live_replay.json"))
    args = ap.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        os.environ["WELDSENSE_HISTORY"] = str(Path(tmp) / "history.db")
        session = simulate("gtaw-side", seed=7, out=Path(tmp) / "session", duration_s=args.duration)
        s = load_session(session)
        for sensors in ("imu", "imu,vision"):
            rec = Path(tmp) / f"rec-{sensors.replace(',', '-')}"
            t0 = time.perf_counter()
            out = io.StringIO()
            with contextlib.redirect_stdout(out):
                code = cli(["live", "--source", f"replay:{session}?speed={args.speed:g}", "--port", "0", "--record",
                            str(rec), "--exit-when-done", "--no-process", "--sensors", sensors])
            wall = time.perf_counter() - t0
            print(out.getvalue(), end="")
            m = re.search(r"every source has ended, ([0-9.]+) s after the start", out.getvalue())
            stream = float(m.group(1)) if m else float("nan")
            (pass_dir,) = list(rec.iterdir())
            live = pd.read_csv(pass_dir / "live_estimates.csv")
            t_batch = time.perf_counter()
            batch = process(s, sensors=tuple(sensors.split(","))).estimates
            t_batch = time.perf_counter() - t_batch
            per_sample = reprocess(s, vision="vision" in sensors)
            shown = reprocess(s, vision="vision" in sensors, rows="shown")
            skipped = pass_dir / "live_frames_skipped.csv"
            rows.append({
                "sensors": sensors, "exit_code": code, "wall_s": wall, "stream_s": stream,
                "ideal_s": args.duration / args.speed, "rows": len(live),
                "frames_skipped": max(0, len(skipped.read_text().splitlines()) - 1) if skipped.exists() else 0,
                "batch_process_s": t_batch,
                "vs_batch_deg": _gap(live, batch), "vs_per_sample_deg": _gap(live, per_sample),
                "shown_vs_batch_deg": _gap(shown, batch),
            })
    machine = f"{platform.machine()} {os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}"
    print(f"replay of a {args.duration:g} s session at {args.speed:g}x ({machine}); wall time includes start-up")
    print(f"  {'sensors':<12}{'wall s':>8}{'stream s':>9}{'ideal s':>9}{'batch s':>9}{'skipped':>9}  "
          "vs batch, travel/work deg: median | p99 after 5 s | max    live-per-sample max deg")
    for r in rows:
        vp = r["vs_per_sample_deg"]
        for name, key in (("recorded", "vs_batch_deg"), ("shown", "shown_vs_batch_deg")):
            v = r[key]
            tr, wo = v["travel_angle_deg"], v["work_angle_deg"]
            head = (f"  {r['sensors']:<12}{r['wall_s']:>8.1f}{r['stream_s']:>9.1f}{r['ideal_s']:>9.1f}"
                    f"{r['batch_process_s']:>9.1f}{r['frames_skipped']:>9d}") if name == "recorded" else " " * 58
            tail = f"{vp['travel_angle_deg']['max']:.3f} {vp['work_angle_deg']['max']:.3f}" if name == "recorded" else ""
            print(f"{head}  {name:<9}{tr['median']:.3f}/{wo['median']:.3f} | {tr['p99_after_5s']:.3f}/{wo['p99_after_5s']:.3f}"
                  f" | {tr['max']:.2f}/{wo['max']:.2f}     {tail}")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps({"benchmark": "live_replay", "machine": machine, "duration_s": args.duration,
                                          "speed": args.speed, "runs": rows}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
