"""``weldsense process SESSION --out OUT``: offline processing (DESIGN.md §5)."""

from __future__ import annotations

NAME = "process"
HELP = "fuse a recorded session's IMU and camera into estimates.csv, summary.json and report.html"
EXAMPLE = """weldsense process session/ --out out/
weldsense process session/ --out out-imu/ --sensors imu --rate 100
weldsense process session/ --out out-thesis/ --method thesis --force"""


def add_arguments(p):
    p.add_argument("session", help="session folder (ASL layout, DESIGN.md §4)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--sensors", default="imu,vision", help="comma list of imu, vision (default: imu,vision)")
    p.add_argument("--method", default="fusion", choices=["fusion", "thesis"], help="fusion (Kalman filter, default) or thesis")
    p.add_argument("--rate", type=float, default=None, metavar="HZ", help="output rate (default: every IMU sample)")
    p.add_argument("--imu-calib", default=None, metavar="YAML", help="IMU calibration from `weldsense calibrate-imu`")
    p.add_argument("--welder", default=None, help="welder name for the history (default: weld.yaml's welder)")
    p.add_argument("--history", default=None, metavar="DB", help="history database (default: $WELDSENSE_HISTORY or ~/.local/share/weldsense/history.db)")
    p.add_argument("--no-history", action="store_true", help="do not enter the pass into the history")
    p.add_argument("--force", action="store_true", help="overwrite an output folder that holds something")


def run(args) -> int:
    from ..errors import ConfigError
    from ..pipeline import process
    from ..session.reader import load_session
    from .common import prepare_output_dir

    sensors = tuple(s.strip() for s in args.sensors.split(",") if s.strip())
    if not sensors or any(s not in ("imu", "vision") for s in sensors):
        raise ConfigError(f"--sensors: expected a comma list of imu, vision; got {args.sensors!r}")
    if args.rate is not None and not args.rate > 0:
        raise ConfigError(f"--rate: expected a positive number of Hz, got {args.rate}")
    session = load_session(args.session)
    from ..imu.calibration import PASS_CALIBRATION_FILE

    held = session.path / PASS_CALIBRATION_FILE
    if args.imu_calib is None and held.is_file():
        import logging

        logging.getLogger("weldsense.process").warning(
            "%s: this pass was recorded with an IMU calibration (%s) that is not applied; "
            "add --imu-calib %s to process it as it was shown live", session.path, held.name, held)
    out = prepare_output_dir(args.out, force=args.force)
    result = process(session, sensors=sensors, method=args.method, imu_calibration=args.imu_calib, progress=True, rate_hz=args.rate)
    if args.welder or session.rig.welder:
        # the report names the welder and compares with the passes the history holds of them
        result.summary["welder"] = args.welder or session.rig.welder
    result.write(out, history=args.history)
    if not args.no_history and "vision" in sensors and "imu" in sensors and args.method == "fusion":
        # only the full estimate is a pass of record; comparison modes stay out of the history
        from ..report.history import record_pass

        welder = result.summary.get("welder") or "unknown"
        record_pass(result.summary, out, session.path, welder, history_path=args.history)
    s = result.summary
    print(f"processed {s['duration_s']:.1f} s, {s['samples']} rows -> {out}")
    if s.get("time_offset_s") is not None:
        how = s.get("time_offset_method")  # says "uncertain" / "ambiguous" where it is not confident
        print(f"  camera-IMU time offset {1000 * s['time_offset_s']:.1f} ms (estimated{': ' + how if how else ''})")
    if s.get("gyro_bias_deg_s") is not None:
        print("  gyro bias [" + ", ".join(f"{b:+.3f}" for b in s["gyro_bias_deg_s"]) + "] deg/s (final)")
    if s.get("score") is not None:
        print(f"  score {s['score']:.0f} / 100")
    return 0
