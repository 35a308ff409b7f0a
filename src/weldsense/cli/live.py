"""``weldsense live``: the real-time dashboard in the browser (docs/live.md)."""

from __future__ import annotations

NAME = "live"
HELP = "live dashboard: stream a camera and an IMU (or a simulation / recording), show feedback, record passes"
EXAMPLE = """
weldsense live --source sim
weldsense live --source camera:0 --source serial:/dev/ttyUSB0?baud=115200 --setup rig/ --record passes/
weldsense live --source replay:SESSION?speed=10 --exit-when-done --record out/
weldsense live --source sim --host 0.0.0.0 --port 8765     # other machines: token required
"""


def add_arguments(p):
    p.add_argument("--source", action="append", required=True, metavar="SPEC",
                   help="sim[:SCENARIO?seed=N] | camera:N|URL | serial:PORT?baud=..&format=.. | udp:[HOST:]PORT | "
                        "replay:SESSION?speed=X (repeatable: one IMU source, at most one camera)")
    p.add_argument("--port", type=int, default=8765, help="HTTP port (default 8765; 0 = any free port)")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to listen on (default 127.0.0.1, this machine only; any other opens it to a network "
                        "and requires the printed access token)")
    p.add_argument("--record", metavar="DIR", help="record passes into DIR/pass-NNN-... (default: a temporary folder)")
    p.add_argument("--procedure", help="procedure preset or TOML file (default: the rig's or the source's)")
    p.add_argument("--welder", help="welder's name for the passes")
    p.add_argument("--setup", metavar="SESSION",
                   help="a session folder whose weld.yaml, cam0/sensor.yaml and imu0/sensor.yaml describe the rig "
                        "(needed for camera:/serial:/udp: sources)")
    p.add_argument("--sensors", default="imu,vision", help="imu or imu,vision (default)")
    p.add_argument("--imu-calib", default=None, metavar="YAML",
                   help="IMU calibration from `weldsense calibrate-imu`, applied to every sample before the "
                        "estimator (passes record the raw samples and a copy of it, and are processed with it)")
    p.add_argument("--camera-offset-ms", type=float, default=0.0,
                   help="camera latency vs the IMU: frames are re-stamped t - offset before merging (default 0)")
    p.add_argument("--publish-hz", type=float, default=60.0, help="estimate rate to the page (default 60)")
    p.add_argument("--frames", choices=("png", "video"), default="png", help="how passes record frames (default png)")
    p.add_argument("--no-pass", action="store_true", help="do not start a pass at launch (use the page's buttons)")
    p.add_argument("--no-process", action="store_true", help="do not process a pass at its end (no report, no history)")
    p.add_argument("--exit-when-done", action="store_true",
                   help="when every source has ended (replay, sim): stop the pass, process it, exit")
    p.add_argument("--history", metavar="DB", help="history database (default: the report package's default)")


def _print(msg: str) -> None:
    print(msg, flush=True)


def run(args) -> int:
    import ipaddress
    import logging
    import signal
    import sys
    import tempfile
    import threading
    from pathlib import Path

    from ..errors import ConfigError
    from ..live.engine import Engine, EngineSettings
    from ..live.server import LOCAL_HOSTS, MAX_WS_MESSAGE, create_app
    from ..live.sources import open_source

    log = logging.getLogger("weldsense.live")
    # source, engine, recorder and server threads share the GIL: switch often so the
    # socket thread is never held up for long by a frame being tracked
    sys.setswitchinterval(0.001)
    sensors = tuple(s.strip() for s in args.sensors.split(",") if s.strip())
    if not set(sensors) <= {"imu", "vision"} or "imu" not in sensors:
        raise ConfigError(f"--sensors: expected imu or imu,vision, got {args.sensors!r}")
    vision = "vision" in sensors
    if not 0 <= args.port <= 65535:
        raise ConfigError(f"--port: {args.port} is out of range 0..65535")

    calib = None
    if args.imu_calib:  # read before any device is opened: a bad file is named at once
        from ..imu.calibration import load_imu_calibration

        calib = load_imu_calibration(args.imu_calib)
    sources = [open_source(spec, vision=vision) for spec in args.source]

    rig = camera = imu_sensor = None
    if args.setup:
        from ..session.reader import read_camera, read_imu_sensor, read_rig

        root = Path(args.setup)
        if not root.is_dir():
            raise ConfigError(f"--setup {root}: not a folder (expected a session folder with weld.yaml)")
        rig, imu_sensor, camera = read_rig(root), read_imu_sensor(root), read_camera(root)
    recorded = [s for s in sources if s.clock == "session"]
    if recorded:
        s = recorded[0]
        rig = rig or s.rig
        camera = camera or s.camera
        imu_sensor = imu_sensor or s.imu_sensor
    if rig is not None and args.welder:
        from dataclasses import replace

        rig = replace(rig, welder=args.welder)
    procedure = args.procedure or (rig.procedure if rig is not None else "gtaw-flat-butt")
    if rig is None:
        from ..session.model import Rig
        from ..weld.procedures import load_procedure

        proc = load_procedure(procedure)
        rig = Rig(process=proc.process, procedure=proc.name, welder=args.welder)
    if any("camera" in s.kind for s in sources) and camera is None and vision:
        raise ConfigError("a camera source needs the camera's calibration and pose: pass --setup SESSION "
                          "(or --sensors imu)")

    if args.record:
        record = Path(args.record)
        if record.exists() and not record.is_dir():
            raise ConfigError(f"--record {record}: exists and is not a folder")
    else:
        record = Path(tempfile.mkdtemp(prefix="weldsense-live-"))
    settings = EngineSettings(publish_hz=args.publish_hz, camera_offset_s=args.camera_offset_ms / 1e3,
                              frames=args.frames, process_at_end=not args.no_process, imu_calibration=calib)
    engine = Engine(sources, procedure=procedure, rig=rig, camera=camera, imu_sensor=imu_sensor,
                    record_root=record, settings=settings, vision=vision, history_db=args.history)

    dt = engine.warm_up()  # JIT compilation now, before the URL is printed, not during the pass
    log.info("estimator warmed up in %.1f s", dt)

    host = args.host
    network = host not in LOCAL_HOSTS

    import socket

    import uvicorn

    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host, args.port))
    except OSError as exc:
        raise ConfigError(f"--host {host} --port {args.port}: cannot listen there ({exc.strerror})") from None
    port = sock.getsockname()[1]
    # on loopback only our own names are accepted in the Host header (DNS rebinding)
    allowed = None if network else {f"{h}:{port}" for h in ("127.0.0.1", "localhost", "[::1]")}
    app, token = create_app(engine, network=network, allowed_hosts=allowed)

    url_host = f"[{host}]" if ":" in host else host
    if network:
        try:
            is_any = ipaddress.ip_address(host).is_unspecified
        except ValueError:
            is_any = False
        _print(f"WARNING: the dashboard listens on {host}:{port} — anyone who can reach this address and has the "
               "token below can watch and control passes.")
        shown = socket.gethostname() if is_any else url_host
        _print(f"weldsense live: http://{shown}:{port}/?token={token}")
    else:
        _print(f"weldsense live: http://{url_host}:{port}/")
    _print(f"weldsense live: recording passes in {record}")

    if not args.no_pass:  # before the sources start, so the pass holds the first sample
        engine.start_pass(args.welder)
    engine.start()

    config = uvicorn.Config(app, log_level="warning", ws_max_size=MAX_WS_MESSAGE, lifespan="on",
                            limit_concurrency=64, timeout_keep_alive=5)
    server = uvicorn.Server(config)

    if args.exit_when_done:
        def watch():
            engine.finished.wait()
            _print(f"weldsense live: every source has ended, {engine.stream_s:.1f} s after the start")
            server.should_exit = True

        threading.Thread(target=watch, name="exit when done", daemon=True).start()

    interrupted = False
    try:
        server.run(sockets=[sock])
        interrupted = not engine.finished.is_set()
    finally:
        _print("weldsense live: stopping" + (" (processing the pass)" if engine.current is not None
                                             and settings.process_at_end else ""))
        signal.signal(signal.SIGINT, signal.default_int_handler)
        engine.stop(finish_pass=True)
        for p in engine.passes:
            line = f"weldsense live: {p.id}: {p.state} {p.path}"
            if p.report:
                line += f" report {p.report}"
            if p.message:
                line += f" ({p.message})"
            _print(line)
    return 130 if interrupted and not args.exit_when_done else 0
