"""``weldsense demo``: simulate a short GTAW pass, process it, print the scores, write a report."""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path

NAME = "demo"
HELP = "simulate a welding pass, process it with camera + IMU, print the scores and write a report"
EXAMPLE = """weldsense demo
weldsense demo --out /tmp/demo --scenario dropouts --seed 3"""

MARKER = ".weldsense-demo"


def add_arguments(p):
    p.add_argument("--out", default="weldsense-demo", help="output folder (default: ./weldsense-demo)")
    p.add_argument("--scenario", default="gtaw-side", help="simulator scenario (default: gtaw-side)")
    p.add_argument("--seed", type=int, default=0, help="simulator seed (default: 0)")
    p.add_argument("--duration", type=float, default=None, help="pass length in s (default: the scenario's)")
    p.add_argument("--welder", default="demo", help="welder name for the history (default: demo)")
    p.add_argument("--history", default=None, help="history database (default: $WELDSENSE_HISTORY or ~/.local/share/weldsense/history.db)")
    p.add_argument("--no-history", action="store_true", help="do not enter the pass into the history")
    p.add_argument("--force", action="store_true", help="use --out even if it holds other files")
    p.add_argument("--no-imu-calib", action="store_true",
                   help="process the pass with the IMU as it comes (default: first calibrate it from a simulated "
                        "static recording of the same unit, as a user would once per IMU)")


def _prepare(out: Path, force: bool) -> None:
    from .common import prepare_output_dir

    if out.is_dir() and (out / MARKER).exists():
        shutil.rmtree(out)  # our own previous demo: safe to replace
    prepare_output_dir(out, force=force)
    (out / MARKER).write_text("written by `weldsense demo`; re-running the demo replaces this folder\n")


def run(args) -> int:
    from .. import pipeline
    from ..session.reader import load_session
    from ..sim import simulate

    out = Path(args.out)
    _prepare(out, args.force)
    t0 = time.perf_counter()
    overrides = {} if args.duration is None else {"duration_s": args.duration}
    session_dir = simulate(args.scenario, seed=args.seed, out=out / "session", **overrides)
    calib_file = None
    if not args.no_imu_calib:
        # the workflow of docs and README: the IMU held still in a dozen orientations once,
        # calibrate-imu, then every pass processed with it (the simulated unit is the pass's own)
        from ..imu.calibration import calibrate_imu
        from ..sim import imu_unit_of
        from ..sim.kinematics import G_W

        static = load_session(simulate("imu-static", seed=args.seed, out=out / "imu-calibration",
                                       imu_unit=imu_unit_of(session_dir)))
        calib = calibrate_imu(static.imu.gyr, static.imu.acc, static.imu.rate_hz, g=float(-G_W[2]))
        calib_file = calib.save(out / "imu.yaml")
    t_sim = time.perf_counter() - t0
    session = load_session(session_dir)
    result = pipeline.process(session, sensors=("imu", "vision"), progress=True, imu_calibration=calib_file)
    # the report names the welder and compares with the passes the history holds of them
    result.summary["welder"] = args.welder
    result.write(out, history=args.history)
    summary = result.summary
    if (out / "summary.json").is_file():  # as the report completed it (arc-on statistics, date)
        summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    if not args.no_history:
        from ..report.history import record_pass

        record_pass(summary, out, session_dir, args.welder, history_path=args.history)
    t_all = time.perf_counter() - t0
    print(format_summary(summary, title=f"weldsense demo — {args.scenario}, seed {args.seed}"))
    print(f"\n  session  {session_dir}")
    if calib_file is not None:
        print(f"  IMU calibration {calib_file} (from {out / 'imu-calibration'})")
    for name in ("estimates.csv", "summary.json", "report.html"):
        if (out / name).exists():
            print(f"  {name:<8} {out / name}")
    print(f"\n  simulated in {t_sim:.1f} s, total {t_all:.1f} s")
    return 0


QUANTITIES = [
    ("travel_angle_deg", "travel angle", "deg"),
    ("work_angle_deg", "work angle", "deg"),
    ("travel_speed_mm_s", "travel speed", "mm/s"),
    ("ctwd_mm", "CTWD / arc length", "mm"),
    ("aim_mm", "aim", "mm"),
]


def format_summary(summary: dict, title: str = "") -> str:
    """One screen: score, each quantity's mean ± std and time in tolerance, sensors, offsets.

    The mean and std are those of the arc-on time (``arc_on_mean``/``arc_on_std``), as the
    time in band is: the approach and the lift-off, with the torch centimetres above the work,
    would otherwise put a CTWD's mean outside a band it kept all pass.  Without arc-on values
    (no scoring), the whole pass's."""
    lines = [title, "=" * len(title)] if title else []
    if "score" in summary:
        lines.append(f"  score            {summary['score']:.0f} / 100")
    if "duration_s" in summary:
        lines.append(f"  duration         {summary['duration_s']:.1f} s")
    q = summary.get("quantities", {})
    if q:
        lines.append("")
        lines.append(f"  {'quantity':<20}{'mean':>9}{'std':>8}  {'in band':>8}  target")
        for key, label, unit in QUANTITIES:
            s = q.get(key)
            if not s:
                continue
            arc = s.get("arc_on_mean") is not None
            mean, std = (s["arc_on_mean"], s.get("arc_on_std")) if arc else (s.get("mean"), s.get("std"))
            if mean is None:
                continue
            band = s.get("band")
            band_txt = f"{band[0]:g}..{band[1]:g} {unit}" if band else ""
            pct = s.get("percent_in_band")
            pct_txt = f"{pct:7.1f}%" if pct is not None else "      - "
            std_txt = f"{std:8.2f}" if std is not None else "       -"
            lines.append(f"  {label:<20}{mean:9.2f}{std_txt}  {pct_txt}  {band_txt}")
        if summary.get("arc_on_s") is not None:
            lines.append(f"  (while the arc burns: {summary['arc_on_s']:.1f} s of the pass)")
    health = summary.get("sensor_health", {})
    if health:
        lines.append("")
        lines.append("  sensors used     " + ", ".join(f"{k} {v:.0f}%" for k, v in health.items() if isinstance(v, int | float)))
    if summary.get("time_offset_s") is not None:
        lines.append(f"  camera latency   {1000 * summary['time_offset_s']:.1f} ms (estimated)")
    view = summary.get("camera_view")
    if view:
        lines.append(f"  camera view      {view['distance_mm']:.0f} mm from the seam, looking down {view['look_down_deg']:.1f}°, "
                     f"yawed {view['yaw_deg']:+.1f}°"
                     + (f" (a tip 1 mm off the side plane: {view['travel_mm_per_mm_off_plane']:.2f} mm along the seam, "
                        f"{view['height_mm_per_mm_off_plane']:.2f} mm in height)" if summary.get("vision_mode") == "silhouette" else ""))
        if view.get("advice"):
            lines.append(f"  camera advice    {view['advice']}")
    bias = summary.get("gyro_bias_deg_s")
    if bias is not None:
        calibrated = (summary.get("imu_calibration") or {}).get("applied")
        lines.append("  gyro bias        [" + ", ".join(f"{b:+.3f}" for b in bias) + "] deg/s (estimated"
                     + (", what the calibration left)" if calibrated else ")"))
    if (summary.get("imu_calibration") or {}).get("applied"):
        ic = summary["imu_calibration"]
        lines.append(f"  IMU calibrated   from {ic.get('positions', '?')} still orientations (model {ic.get('model', '?')})")
    return "\n".join(lines)
