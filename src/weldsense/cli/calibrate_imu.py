"""weldsense calibrate-imu: gyro bias and accelerometer bias/scale from a multi-position static recording (I5)."""

from __future__ import annotations

NAME = "calibrate-imu"
HELP = (
    "calibrate the IMU from a session held still in six or more orientations: gyro bias, "
    "accelerometer bias and scale/misalignment; writes a YAML that `process --imu-calib` applies"
)
EXAMPLE = """
weldsense calibrate-imu SESSION --out imu.yaml
weldsense calibrate-imu SESSION --out imu.yaml --gravity 9.8128 --force
"""


def add_arguments(p):
    p.add_argument("session", metavar="SESSION", help="session folder (mav0/imu0/data.csv is read)")
    p.add_argument("--out", required=True, metavar="YAML", help="write the calibration here")
    p.add_argument(
        "--gravity", type=float, default=9.80665, help="local gravity in m/s² (default 9.80665)"
    )
    p.add_argument(
        "--rest-gyr-dps",
        type=float,
        default=1.0,
        help="rest: max gyro deviation in the window, °/s (default 1.0)",
    )
    p.add_argument(
        "--rest-acc",
        type=float,
        default=0.1,
        help="rest: max accelerometer deviation in the window, m/s² (default 0.1)",
    )
    p.add_argument(
        "--min-rest-s", type=float, default=1.0, help="rest: shortest hold used, s (default 1.0)"
    )
    p.add_argument("--force", action="store_true", help="overwrite an existing --out file")


def run(args) -> int:
    from pathlib import Path

    from ..errors import WeldsenseError
    from ..imu.calibration import RestSettings, calibrate_imu
    from ..session.reader import load_session

    out = Path(args.out)
    if out.exists() and not args.force:
        raise WeldsenseError(f"{out}: exists (use --force to overwrite it)")
    s = load_session(args.session)
    imu = s.imu
    rest = RestSettings(
        th_gyr_dps=args.rest_gyr_dps, th_acc=args.rest_acc, min_duration_s=args.min_rest_s
    )
    c = calibrate_imu(imu.gyr, imu.acc, imu.rate_hz, g=args.gravity, rest=rest)
    c.info["session"] = str(Path(args.session).resolve())
    c.save(out)
    import numpy as np

    print(
        f"IMU calibration from {c.info['positions']} orientations ({c.info['rest_s']:.1f} s at rest), "
        f"model {c.info['model']}, residual {c.info['residual_rms_m_s2'] * 1000:.2f} mm/s²"
    )
    print(f"  gyro bias  {np.rad2deg(c.gyro_bias).round(4).tolist()} °/s")
    print(f"  acc bias   {c.acc_bias.round(4).tolist()} m/s²")
    print(f"  acc scale  {np.diag(c.acc_matrix).round(5).tolist()}")
    print(f"wrote {out}")
    return 0
