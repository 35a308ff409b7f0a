"""Live ``camera:`` source end to end without a device: video files and an MJPEG stream.

cv2.VideoCapture opens files and URLs through the same code path as a camera, so a short
MJPG .avi written here (each frame's index drawn in its pixels) stands in for a camera,
and a local HTTP server sending multipart JPEGs stands in for a network camera.
"""

from __future__ import annotations

import logging
import os
import re
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import cv2
import numpy as np

from test_live_engine import LogProcessor, Ticker  # tests/ is on sys.path
from test_live_sources import _drain, _wait
from weldsense.geometry.camera import CameraModel
from weldsense.live.engine import Engine, EngineSettings
from weldsense.live.events import FrameEvent
from weldsense.live.sources import CameraSource, open_source

W, H = 160, 120
BITS = 10  # frame index drawn as 10 black/white cells across the top (16x16 px each)
CELL = 16


def _frame(k: int, rng) -> np.ndarray:
    """A grey frame: index k in binary along the top band, seeded texture below."""
    img = np.empty((H, W, 3), np.uint8)
    img[CELL:] = rng.integers(40, 216, size=(H - CELL, W, 1), dtype=np.uint8)
    for b in range(BITS):
        img[:CELL, b * CELL:(b + 1) * CELL] = 255 if (k >> b) & 1 else 0
    return img


def _index(img: np.ndarray) -> int:
    centre = img[CELL // 2, CELL // 2::CELL, :].mean(axis=1)[:BITS]
    return int(sum(1 << b for b, v in enumerate(centre) if v > 128))


def _write_video(path, n=30, start=0, fps=60.0, seed=0) -> list[np.ndarray]:
    """An MJPG .avi of frames start..start+n-1, written to a temporary name then moved
    into place, as a camera appearing at once."""
    rng = np.random.default_rng(seed)
    frames = [_frame(start + k, rng) for k in range(n)]
    tmp = str(path) + ".part.avi"
    wr = cv2.VideoWriter(tmp, cv2.VideoWriter_fourcc(*"MJPG"), fps, (W, H))
    assert wr.isOpened(), "OpenCV cannot write MJPG .avi here"
    for f in frames:
        wr.write(f)
    wr.release()
    os.replace(tmp, path)
    return frames


def _collect(src, n, timeout=5.0) -> list[FrameEvent]:
    out: list[FrameEvent] = []

    def more():
        out.extend(_drain(src))
        return len(out) >= n

    _wait(more, timeout=timeout, step=0.002)
    return out


def _transitions(caplog, src) -> list[tuple[str, str]]:
    """The health changes the source logged, in order: [(state, message), ...]."""
    pat = re.compile(rf"^source {re.escape(src.name)}: (\w+)(?: \((.*)\))?$", re.S)
    out = []
    for rec in caplog.records:
        m = pat.match(rec.getMessage())
        if m:
            out.append((m.group(1), m.group(2) or ""))
    return out


def test_video_file_frames_arrive_in_order_at_the_recorded_rate(tmp_path, caplog):
    caplog.set_level(logging.INFO, logger="weldsense.live.sources.base")
    path = tmp_path / "cam.avi"
    fps = 60.0
    truth = _write_video(path, n=30, fps=fps, seed=1)
    assert [_index(f) for f in truth] == list(range(30))
    src = open_source(f"camera:{path}?queue=64")  # a deep queue: every frame, none dropped
    assert isinstance(src, CameraSource) and src.kind == "camera" and src.device == str(path)
    assert src.status()["state"] == "connecting" and src.received == 0
    t_start = time.monotonic_ns()
    src.start()
    try:
        evs = _collect(src, 30)
        t_end = time.monotonic_ns()
        first = evs[:30]
        assert all(isinstance(e, FrameEvent) and e.source == src.spec and e.path is None for e in first)
        assert [_index(e.image) for e in first] == list(range(30)), "frames out of order or lost"
        for e, f in zip(first, truth, strict=True):
            assert e.image.shape == (H, W, 3) and e.image.dtype == np.uint8
            # MJPG is lossy, but the decoded frame is the one written
            assert np.abs(e.image.astype(int) - f.astype(int)).mean() < 6.0
        t = np.array([e.t_ns for e in first])
        assert np.all(np.diff(t) > 0)
        assert t_start < t[0] and t[-1] <= t_end  # host monotonic clock, at arrival
        wall = np.array([e.wall_ns for e in first])
        assert abs(int(wall[-1]) - time.time_ns()) < 5e9
        # played like the camera that recorded it: no frame before its time (1/fps apart)
        assert t[-1] - t[0] >= (29 / fps - 0.002) * 1e9
        assert src.dropped == 0
        states = [s for s, _ in _transitions(caplog, src)]
        assert states[0] == "ok"  # connecting (initial) -> ok at the first frame
    finally:
        src.stop()
    assert not src._thread.is_alive()


def test_end_of_file_and_deleted_file_go_down_and_reconnect(tmp_path, caplog):
    caplog.set_level(logging.INFO, logger="weldsense.live.sources.base")
    path = tmp_path / "cam.avi"
    _write_video(path, n=30, start=0, fps=60.0, seed=2)
    src = open_source(f"camera:{path}?queue=64")
    src.start()
    try:
        # the end of the file is a camera unplugged: down, then it is opened again
        evs = _collect(src, 45)
        idx = [_index(e.image) for e in evs]
        assert idx[:30] == list(range(30)) and idx[30:45] == list(range(15))
        assert src.reconnects >= 1
        states = _transitions(caplog, src)
        down = [m for s, m in states if s == "down"]
        assert down and str(path) in down[0] and "end of stream" in down[0] and "retrying in" in down[0]
        assert [s for s, _ in states][:4] == ["ok", "down", "connecting", "ok"]
        t = np.array([e.t_ns for e in evs])
        assert np.all(np.diff(t) > 0)  # across the reconnection too

        # the device vanishes: down within 1 s, the thread stays alive, retrying with backoff
        os.unlink(path)
        t_off = time.monotonic()
        _wait(lambda: src.status()["state"] == "down" and "cannot be opened" in src.status()["message"],
              timeout=3.0)
        assert time.monotonic() - t_off < 1.0
        assert str(path) in src.status()["message"]
        time.sleep(1.0)
        assert src._thread.is_alive() and src.status()["state"] == "down"
        waits = [float(m) for s, msg in _transitions(caplog, src) if s == "down" and "cannot be opened" in msg
                 for m in re.findall(r"retrying in ([0-9.]+) s", msg)]
        assert len(waits) >= 2 and waits[1] >= 1.9 * waits[0]  # exponential backoff
        _drain(src)

        # plugged back in (another recording): frames resume by themselves
        _write_video(path, n=30, start=500, fps=60.0, seed=3)
        back = _collect(src, 10, timeout=5.0)
        assert [_index(e.image) for e in back[:10]] == list(range(500, 510))
        assert src.status()["state"] == "ok"
        assert back[0].t_ns > evs[-1].t_ns
    finally:
        src.stop()
    assert not src._thread.is_alive()


def test_a_camera_that_cannot_be_opened_is_down_never_raises(tmp_path, caplog):
    caplog.set_level(logging.INFO, logger="weldsense.live.sources.base")
    errors = []
    old_hook = threading.excepthook
    threading.excepthook = lambda a: errors.append(a)
    srcs = [open_source(f"camera:{tmp_path / 'nonexistent.avi'}"), open_source("camera:97")]
    assert srcs[1].device == 97
    try:
        for s in srcs:
            s.start()
        for s in srcs:
            _wait(lambda s=s: s.reconnects >= 2, timeout=3.0)
            st = s.status()
            assert st["state"] == "down" and st["received"] == 0
            assert f"camera {s.device!r}: cannot be opened" in st["message"] and "retrying in" in st["message"]
            assert s._thread.is_alive()
    finally:
        for s in srcs:
            s.stop()
        threading.excepthook = old_hook
    assert not errors, errors
    assert all(not s._thread.is_alive() for s in srcs)


def test_frame_size_and_rate_options_are_parsed_and_applied(tmp_path, monkeypatch):
    src = open_source("camera:0?width=640&height=480&fps=30")
    assert (src.device, src.width, src.height, src.fps) == (0, 640, 480, 30.0)
    path = tmp_path / "cam.avi"
    _write_video(path, n=12, fps=60.0, seed=4)

    # the request reaches the driver: every VideoCapture.set the source makes is seen
    calls = []
    real = cv2.VideoCapture

    class Recording:
        def __init__(self, *a):
            self.cap = real(*a)

        def set(self, prop, value):
            calls.append((prop, value))
            return self.cap.set(prop, value)

        def __getattr__(self, name):
            return getattr(self.cap, name)

    monkeypatch.setattr(cv2, "VideoCapture", Recording)
    src = open_source(f"camera:{path}?width={W}&height={H}&fps=120&queue=64")
    src.start()
    try:
        evs = _collect(src, 12)
    finally:
        src.stop()
    assert (cv2.CAP_PROP_FRAME_WIDTH, W) in calls and (cv2.CAP_PROP_FRAME_HEIGHT, H) in calls
    assert (cv2.CAP_PROP_FPS, 120.0) in calls
    assert [_index(e.image) for e in evs[:12]] == list(range(12))
    t = np.array([e.t_ns for e in evs[:12]])
    assert t[-1] - t[0] >= (11 / 120 - 0.002) * 1e9  # a recording is played at the fps asked for


def test_a_device_ignoring_the_size_asked_for_is_down_and_says_why(tmp_path):
    # frames of another size would not fit the camera's calibration
    path = tmp_path / "cam.avi"
    _write_video(path, n=12, fps=60.0, seed=8)
    src = open_source(f"camera:{path}?width=640&height=480")
    src.start()
    try:
        _wait(lambda: src.reconnects >= 1, timeout=3.0)
        st = src.status()
        assert st["state"] == "down" and f"delivers {W}x{H} frames, asked for 640x480" in st["message"]
        assert str(path) in st["message"] and src.queue.empty()
    finally:
        src.stop()


class MjpegServer:
    """A network camera: multipart JPEGs over HTTP at ``rate_hz``; ``stall()`` stops sending
    while keeping the connection open (a hung camera, a Wi-Fi dropout)."""

    def __init__(self, rate_hz=50.0):
        self.running = threading.Event()
        self.running.set()
        self.k = 0
        rng = np.random.default_rng(5)
        server = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *a):
                pass

            def do_GET(self):
                self.send_response(200)
                self.send_header("Content-Type", "multipart/x-mixed-replace; boundary=frame")
                self.end_headers()
                while True:
                    if not server.running.wait(0.05):
                        continue
                    ok, buf = cv2.imencode(".jpg", _frame(server.k, rng))
                    data = buf.tobytes()
                    try:
                        self.wfile.write(b"--frame\r\nContent-Type: image/jpeg\r\n"
                                         b"Content-Length: %d\r\n\r\n" % len(data) + data + b"\r\n")
                        self.wfile.flush()
                    except OSError:
                        return
                    server.k += 1
                    time.sleep(1.0 / rate_hz)

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.httpd.daemon_threads = True
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}/video.mjpg"
        self.thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)
        self.thread.start()

    def close(self):
        self.running.set()
        self.httpd.shutdown()
        self.httpd.server_close()


def test_a_stalled_stream_is_reconnected_within_the_read_timeout(caplog):
    caplog.set_level(logging.INFO, logger="weldsense.live.sources.base")
    server = MjpegServer()
    src = open_source(f"camera:{server.url}")
    assert src.device == server.url
    limit = 4.0  # the default read timeout (2 s) plus slack; FFmpeg's own is 30 s
    src.start()
    try:
        _wait(lambda: src.status()["state"] == "ok" and src.received >= 10, timeout=5.0)
        ev = _drain(src)[-1]
        assert ev.image.shape == (H, W, 3) and _index(ev.image) < server.k
        server.running.clear()  # the camera hangs; the TCP connection stays up
        t_stall = time.monotonic()
        _wait(lambda: src.status()["state"] in ("stale", "down"), timeout=3.0)
        _wait(lambda: src.status()["state"] == "down", timeout=limit)
        assert time.monotonic() - t_stall < limit
        msg = src.status()["message"]
        assert server.url in msg and "no frame" in msg
        assert src._thread.is_alive()
        n = src.received
        server.running.set()  # it comes back
        _wait(lambda: src.status()["state"] == "ok" and src.received >= n + 10, timeout=10.0)
        evs = _drain(src)
        idx = [_index(e.image) for e in evs]
        assert idx == sorted(idx) and min(idx) >= 0
        assert src.reconnects >= 1
    finally:
        src.stop(timeout=3.0)
        server.close()


def test_engine_keeps_the_imu_going_while_a_real_camera_comes_and_goes(tmp_path):
    path = tmp_path / "cam.avi"
    _write_video(path, n=30, fps=60.0, seed=6)
    imu = Ticker("imu", 200.0, 400, lambda r: 0.0, seed=7)
    cam = open_source(f"camera:{path}")
    proc = LogProcessor()
    eng = Engine([imu, cam], procedure="gtaw-flat-butt",
                 camera=CameraModel.from_intrinsics(200.0, 200.0, W / 2, H / 2, width=W, height=H),
                 processor_factory=lambda *a: proc, settings=EngineSettings(hold_s=0.03))  # > scheduling jitter
    eng.start()
    try:
        _wait(lambda: cam.received >= 20, timeout=5.0)
        os.unlink(path)  # the camera is unplugged mid-pass
        _wait(lambda: cam.status()["state"] == "down", timeout=3.0)
        _wait(lambda: imu.k >= 400, timeout=5.0)
        time.sleep(0.1)
        st = cam.status()
    finally:
        eng.stop(finish_pass=False)
    assert st["state"] == "down" and "cannot be opened" in st["message"] and str(path) in st["message"]
    kinds = [k for k, _, _ in proc.log]
    t = np.array([t for _, t, _ in proc.log])
    assert kinds.count("imu") == 400, "the IMU lost samples while the camera was down"
    assert kinds.count("frame") >= 10
    assert np.all(np.diff(t) >= 0), "events out of stamp order"
    handled = np.array([h for k, _, h in proc.log if k == "imu"])
    assert np.median(handled - np.array(imu.stamps)) < 10e6
