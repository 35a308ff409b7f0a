"""``weldsense simulate``: write a synthetic session (ASL folder) with ground truth."""

from __future__ import annotations

NAME = "simulate"
HELP = "write a synthetic welding session (camera frames, IMU, ground truth) from a named scenario"
EXAMPLE = """weldsense simulate --scenario gtaw-side --seed 1 --out session
weldsense simulate --scenario dropouts --seed 2 --out s2 --duration 12 --imu-rate 400 --video
weldsense simulate --scenario imu-static --seed 1 --out imu-calib --imu-like session
weldsense simulate --list"""


def add_arguments(p):
    p.add_argument("--scenario", default="gtaw-side", help="scenario name (default: gtaw-side; --list shows all)")
    p.add_argument("--seed", type=int, default=0, help="random seed (same seed -> identical session)")
    p.add_argument("--out", help="session folder to write")
    p.add_argument("--duration", type=float, default=None, help="session length in s (default: the scenario's)")
    p.add_argument("--imu-rate", type=float, default=None, help="IMU rate in Hz, 100-1000 (default: 200)")
    p.add_argument("--fps", type=float, default=None, help="camera frame rate (default: the scenario's)")
    p.add_argument("--video", action="store_true", help="write frames as a video instead of PNG files")
    p.add_argument("--ideal-imu", action="store_true", help="noiseless IMU without bias or scale errors")
    p.add_argument("--imu-like", metavar="SESSION", default=None,
                   help="the same IMU unit as the simulated SESSION (its errors from SESSION/sim_truth.yaml): "
                        "e.g. an imu-static recording to calibrate that session's IMU with")
    p.add_argument("--list", action="store_true", help="list the scenarios and exit")
    p.add_argument("--force", action="store_true", help="overwrite an output folder that holds something")


def run(args) -> int:
    from ..errors import ConfigError
    from ..sim import simulate
    from ..sim.scenarios import SCENARIOS
    from .common import prepare_output_dir, progress

    if args.list:
        width = max(len(n) for n in SCENARIOS)
        for name, scn in SCENARIOS.items():
            print(f"{name:<{width}}  {scn.duration_s:5.1f} s  {scn.description}")
        return 0
    if not args.out:
        raise ConfigError("simulate: --out SESSION is required (the folder to write)")
    if args.scenario not in SCENARIOS:
        raise ConfigError(f"simulate: unknown scenario {args.scenario!r}; known: {', '.join(SCENARIOS)}")
    overrides = {}
    if args.duration is not None:
        overrides["duration_s"] = args.duration
    if args.imu_rate is not None:
        overrides["imu_rate_hz"] = args.imu_rate
    if args.fps is not None:
        overrides["camera_fps"] = args.fps
    if args.video:
        overrides["frames"] = "video"
    if args.ideal_imu:
        overrides["imu_noise"] = False
    if args.imu_like:
        from ..sim import imu_unit_of

        overrides["imu_unit"] = imu_unit_of(args.imu_like)
    out = prepare_output_dir(args.out, force=args.force)
    path = simulate(args.scenario, seed=args.seed, out=out, force=True, progress=progress, **overrides)
    print(f"wrote {path} ({args.scenario}, seed {args.seed})")
    return 0
