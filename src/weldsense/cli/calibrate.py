"""weldsense calibrate: camera intrinsics from chessboard views (V1), camera pose and work plane (V2)."""

from __future__ import annotations

NAME = "calibrate"
HELP = "calibrate the camera from chessboard views (Zhang) and, from one view in the side plane, its pose T_WC"
EXAMPLE = """
weldsense calibrate --images 'calib/left*.jpg' --board 9x6 --square-mm 25 --out camera.yaml
weldsense calibrate --session SESSION --plane-frame 17 --plane-origin 0,0,10
weldsense calibrate --camera camera.yaml --plane plane.png --plane-origin 0,0,10 --session SESSION
weldsense calibrate --images 'calib/*.png' --out camera.yaml --to-session SESSION --debug-dir dbg
"""


def add_arguments(p):
    src = p.add_argument_group("views (one of)")
    src.add_argument("--images", metavar="GLOB", help="chessboard images (quote the pattern)")
    src.add_argument("--session", metavar="SESSION",
                     help="session folder: its cam0 frames are the views (unless --images/--camera), "
                          "and the result is written to its mav0/cam0/sensor.yaml")
    src.add_argument("--camera", metavar="YAML", help="existing intrinsics (OpenCV YAML from --out) instead of calibrating")
    p.add_argument("--board", default="9x6", help="inner corners COLSxROWS (default 9x6)")
    p.add_argument("--square-mm", type=float, default=25.0, help="square side in mm (default 25)")
    p.add_argument("--out", metavar="YAML", help="write the OpenCV FileStorage YAML here")
    p.add_argument("--to-session", metavar="SESSION", help="also write the result to SESSION/mav0/cam0/sensor.yaml")
    pl = p.add_argument_group("work plane and camera pose (V2)")
    pl.add_argument("--plane", metavar="IMAGE", help="a view of the board lying in the side plane y = 0")
    pl.add_argument("--plane-frame", type=int, metavar="N", help="use frame N of --session as the plane view")
    pl.add_argument("--plane-origin", default="0,0,0", metavar="X,Y,Z",
                    help="W position (mm) of the board's first inner corner (top-left in the image), write "
                         "--plane-origin=-80,0,150 for negative values; board x "
                         "runs along +X_W, board y along -Z_W (default 0,0,0)")
    p.add_argument("--debug-dir", metavar="DIR", help="write images of the detected corners and the undistorted views")
    p.add_argument("--force", action="store_true", help="overwrite an existing --out file")


def _session_images(path):
    from pathlib import Path

    from ..errors import SessionError

    root = Path(path)
    try:
        from ..session.reader import load_session

        s = load_session(root)
        frames = list(s.frames())
        return [img for _, img in frames], [f"frame {i}" for i in range(len(frames))]
    except SessionError:
        files = sorted((root / "mav0" / "cam0" / "data").glob("*.png"))
        if not files:
            raise
        import cv2

        return [cv2.imread(str(f), cv2.IMREAD_ANYCOLOR) for f in files], [f.name for f in files]


def _parse_origin(text):
    from ..errors import ConfigError

    try:
        v = [float(x) for x in str(text).split(",")]
    except ValueError:
        v = []
    if len(v) != 3:
        raise ConfigError(f"--plane-origin {text!r}: expected X,Y,Z in mm, e.g. 0,0,10")
    return [x / 1000.0 for x in v]


def run(args) -> int:
    import glob
    from pathlib import Path

    import cv2
    import numpy as np

    from ..errors import CalibrationError, ConfigError
    from ..vision import calibration as C
    from ..vision.plane import plane_from_view, view_geometry

    board = C.parse_board(args.board)
    square = args.square_mm / 1000.0
    if args.square_mm <= 0:
        raise ConfigError(f"--square-mm {args.square_mm}: expected a positive size")
    images, names = None, None
    if args.images:
        names = sorted(glob.glob(args.images))
        if not names:
            raise CalibrationError(f"--images {args.images!r}: no file matches")
        images = names
    elif args.session and not args.camera:
        images, names = _session_images(args.session)
        if not images:
            raise CalibrationError(f"{args.session}: the session has no camera frames")

    result = None
    if images is not None:
        result = C.calibrate(images, board, square, names=names)
        cam = result.camera
        print(f"calibrated from {len(result.used)} of {len(names)} views: RMS {result.rms:.4f} px")
        print(f"  fx {cam.fx:.3f}  fy {cam.fy:.3f}  cx {cam.cx:.3f}  cy {cam.cy:.3f}")
        print("  distortion k1 k2 p1 p2 k3: " + " ".join(f"{v:.6g}" for v in cam.dist))
        for n, e in zip(result.used, result.per_view_errors, strict=True):
            print(f"  {n}: {e:.4f} px")
        if result.rejected:
            print(f"  board not found in {len(result.rejected)} view(s): {', '.join(result.rejected)}")
    elif args.camera:
        cam = C.read_opencv_yaml(args.camera)
    else:
        raise ConfigError("give --images GLOB, --session SESSION or --camera YAML")

    if args.plane or args.plane_frame is not None:
        if args.plane:
            img = cv2.imread(args.plane, cv2.IMREAD_ANYCOLOR)
            if img is None:
                raise CalibrationError(f"--plane {args.plane}: cannot read the image")
        else:
            if not args.session:
                raise ConfigError("--plane-frame needs --session")
            imgs, _ = (images, names) if (images is not None and not args.images) else _session_images(args.session)
            if not 0 <= args.plane_frame < len(imgs):
                raise ConfigError(f"--plane-frame {args.plane_frame}: the session has frames 0..{len(imgs) - 1}")
            img = imgs[args.plane_frame]
        plane = plane_from_view(cam, img, board, square, origin_W=_parse_origin(args.plane_origin))
        cam.T_WC = plane.T_WC
        t = plane.T_WC[:3, 3] * 1000
        print(f"camera pose T_WC: centre ({t[0]:.1f}, {t[1]:.1f}, {t[2]:.1f}) mm, board reprojection {plane.reprojection_rms:.3f} px")
        view = view_geometry(cam)
        if view is not None:
            print(view.describe())
            if view.advice():
                print(f"advice: {view.advice()}")

    if args.out:
        out = Path(args.out)
        if out.exists() and not args.force:
            raise ConfigError(f"{out}: exists (use --force to overwrite it)")
        if result is None:
            result = C.CalibrationResult(camera=cam, rms=float("nan"), per_view_errors=np.zeros(0), used=[], rejected=[])
        C.write_opencv_yaml(out, result)
        print(f"wrote {out}")
    targets = [p for p in (args.session, args.to_session) if p]
    for target in targets:
        from ..session.writer import write_camera_yaml

        root = Path(target)
        if not root.is_dir():
            raise ConfigError(f"{root}: no such session folder")
        rate = None
        try:
            import yaml

            old = yaml.safe_load((root / "mav0/cam0/sensor.yaml").read_text())
            rate = (old or {}).get("rate_hz")
        except (OSError, ValueError):
            rate = None
        path = root / "mav0" / "cam0" / "sensor.yaml"
        path.parent.mkdir(parents=True, exist_ok=True)
        write_camera_yaml(path, cam, rate_hz=rate)
        print(f"wrote {path}")

    if args.debug_dir:
        _debug(Path(args.debug_dir), cam, images, names, result, board)
    return 0


def _debug(d, cam, images, names, result, board):
    import cv2

    from ..vision import calibration as C

    d.mkdir(parents=True, exist_ok=True)
    if images is None or result is None:
        return
    used = dict(zip(result.used, result.corners, strict=True))
    for i, (item, name) in enumerate(zip(images, names, strict=True)):
        img = C._load(item, name)
        vis = img.copy() if img.ndim == 3 else cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
        if name in used:
            cv2.drawChessboardCorners(vis, board, used[name].reshape(-1, 1, 2), True)
        cv2.imwrite(str(d / f"corners_{i:03d}.png"), vis)
        cv2.imwrite(str(d / f"undistorted_{i:03d}.png"), cv2.undistort(img, cam.K, cam.dist))
