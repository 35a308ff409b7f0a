"""The engine's merge: stamp order across source threads, camera offset, dead sources."""

from __future__ import annotations

import threading
import time

import numpy as np

from weldsense.geometry.camera import CameraModel
from weldsense.live.engine import Engine, EngineSettings
from weldsense.live.events import FrameEvent, ImuEvent
from weldsense.live.sources.base import EndOfSource, Source


class LogProcessor:
    """Records what reached the estimator, in order."""

    def __init__(self):
        self.log = []
        self.lock = threading.Lock()

    def push_imu(self, t, gyr, acc):
        with self.lock:
            self.log.append(("imu", t, time.monotonic_ns()))
        return {"travel_angle_deg": 17.5, "work_angle_deg": 90.0, "imu_ok": True}

    def push_frame(self, t, image):
        with self.lock:
            self.log.append(("frame", t, time.monotonic_ns()))


class Ticker(Source):
    """A device: ``n`` events at ``rate_hz`` stamped at creation, queued ``delay()`` later."""

    clock = "host"

    def __init__(self, kind, rate_hz, n, delay, seed):
        super().__init__(f"fake-{kind}")
        self.kind = kind
        self.rate, self.n, self.delay = rate_hz, n, delay
        self.rng = np.random.default_rng(seed)
        self.k = 0
        self._next = None
        self.stamps = []

    def open(self):
        self._next = time.monotonic()

    def read(self):
        if self.k >= self.n:
            raise EndOfSource()
        time.sleep(max(0.0, self._next - time.monotonic()))
        self._next += 1.0 / self.rate
        t = time.monotonic_ns()
        self.stamps.append(t)
        time.sleep(self.delay(self.rng))  # the thread is scheduled late: queued after its stamp
        self.k += 1
        if self.kind == "imu":
            return [ImuEvent(t, time.time_ns(), np.zeros(3), np.array([0, 0, 9.81]), None, self.name)]
        return [FrameEvent(t, time.time_ns(), np.zeros((4, 4), np.uint8), self.name)]


def _run(sources, settings, seconds):
    proc = LogProcessor()
    camera = CameraModel.from_intrinsics(500.0, 500.0, 320.0, 240.0)
    eng = Engine(sources, procedure="gtaw-flat-butt", camera=camera, processor_factory=lambda *a: proc,
                 settings=settings)
    eng.start()
    eng.finished.wait(seconds)
    eng.status_at_end = [src.status() for src in sources]
    eng.stop(finish_pass=False)
    return eng, proc


def test_events_from_different_threads_reach_the_estimator_in_stamp_order():
    imu = Ticker("imu", 200.0, 300, lambda r: r.uniform(0, 0.003), seed=1)
    cam = Ticker("camera", 30.0, 45, lambda r: r.uniform(0, 0.003), seed=2)
    # the hold must exceed the queueing delay (0-3 ms) plus the threads' scheduling: on a loaded
    # 2-core host a woken thread can wait several of Python's 5 ms GIL switch intervals
    eng, proc = _run([imu, cam], EngineSettings(hold_s=0.1), 5.0)
    assert eng.finished.is_set()
    kinds = [k for k, _, _ in proc.log]
    t = np.array([t for _, t, _ in proc.log])
    assert kinds.count("imu") == 300 and kinds.count("frame") >= 40
    assert np.all(np.diff(t) >= 0), "events out of stamp order"
    assert eng.n_late == 0


def test_camera_offset_restamps_frames_and_keeps_order():
    off = 0.030
    imu = Ticker("imu", 200.0, 300, lambda r: 0.0, seed=3)
    # a camera whose frames arrive 30 ms after capture: stamped at arrival
    cam = Ticker("camera", 30.0, 40, lambda r: 0.0, seed=4)
    eng, proc = _run([imu, cam], EngineSettings(hold_s=0.1, camera_offset_s=off), 5.0)
    frames = [t for k, t, _ in proc.log if k == "frame"]
    t0 = eng.t0_ns
    assert t0 == imu.stamps[0]
    want = (np.array(cam.stamps) - int(off * 1e9) - t0) * 1e-9
    want = want[want >= 0]  # frames captured before the first IMU sample are not used
    np.testing.assert_allclose(frames, want, atol=1e-9)
    t = np.array([t for _, t, _ in proc.log])
    assert np.all(np.diff(t) >= 0)


def test_an_event_later_than_the_hold_is_counted_late_and_still_used():
    imu = Ticker("imu", 200.0, 300, lambda r: 0.0, seed=6)
    # frames queued 60 ms after their stamps, no offset configured: the IMU samples stamped
    # after each frame are merged once the 5 ms hold is over, before the frame arrives
    cam = Ticker("camera", 30.0, 20, lambda r: 0.060, seed=7)  # 20 frames, 60 ms apart: within the IMU's 1.5 s
    eng, proc = _run([imu, cam], EngineSettings(hold_s=0.005), 5.0)
    assert eng.finished.is_set()
    frames = [t for k, t, _ in proc.log if k == "frame"]
    want = (np.array(cam.stamps) - eng.t0_ns) * 1e-9
    want = want[want >= 0]
    np.testing.assert_allclose(frames, want, atol=1e-9)  # every frame used, at its own stamp
    imu_t = np.array([t for k, t, _ in proc.log if k == "imu"])
    assert imu_t.size == 300 and np.all(np.diff(imu_t) > 0)
    assert eng.n_late == len(frames)


class Dead(Source):
    """A camera that never opens: down, reconnecting for ever."""

    kind = "camera"

    def open(self):
        raise OSError("no such device")


def test_a_dead_source_delays_nothing_and_is_reported():
    imu = Ticker("imu", 200.0, 200, lambda r: 0.0, seed=5)
    dead = Dead("camera:9")
    eng, proc = _run([imu, dead], EngineSettings(hold_s=0.005), 3.0)
    st = eng.status_at_end[1]
    assert st["state"] == "down" and "no such device" in st["message"] and st["reconnects"] >= 2
    # each IMU sample reached the estimator within the hold time (+ scheduling slack)
    stamps = np.array(imu.stamps)
    handled = np.array([h for k, _, h in proc.log if k == "imu"])
    assert len(handled) == 200
    assert np.median(handled - stamps) < 10e6


def test_the_snapshot_carries_the_processors_mounting_check():
    """The dashboard's mounting light: what the processor says of its given mounting, or
    nothing where it has not checked one."""
    said = {"agrees": False, "message": "imu0/sensor.yaml's T_BS puts the torch axis 19.8° from ..."}

    class Checking(LogProcessor):
        def mounting_check_status(self):
            return said

    for proc, want in ((Checking(), {"mounting": said}), (LogProcessor(), {})):
        imu = Ticker("imu", 200.0, 40, lambda r: 0.0, seed=5)
        camera = CameraModel.from_intrinsics(500.0, 500.0, 320.0, 240.0)
        eng = Engine([imu], procedure="gtaw-flat-butt", camera=camera, processor_factory=lambda *a, p=proc: p,
                     settings=EngineSettings(hold_s=0.05))
        eng.start()
        eng.finished.wait(5.0)
        snap = eng.snapshot()
        eng.stop(finish_pass=False)
        assert snap["checks"] == want


def test_the_config_says_how_the_camera_sees_the_seam():
    """The dashboard's camera-view light: a camera yawed 12° off square is advised to be turned
    (silhouette), a marker's view is not (its pose measures the depth), an unposed one says nothing."""
    import math

    from weldsense.session.model import Rig
    from weldsense.sim.rig import look_at
    from weldsense.vision.plane import view_geometry

    T_WC = look_at([0.0, -0.42, 0.15], [0.42 * math.tan(math.radians(12.0)), 0.0, 0.0])
    posed = CameraModel.from_intrinsics(600.0, 600.0, 320.0, 240.0, [0.0] * 5, 640, 480, T_WC)
    imu = Ticker("imu", 200.0, 10, lambda r: 0.0, seed=5)
    factory = lambda *a: LogProcessor()  # noqa: E731
    cfg = Engine([imu], procedure="gtaw-flat-butt", camera=posed, processor_factory=factory).config()["camera_view"]
    want = view_geometry(posed)
    assert cfg["yaw_deg"] == want.yaw_deg and cfg["description"] == want.describe()
    assert "12° off square" in cfg["advice"]
    marker = Rig(process="GMAW", procedure="gmaw-flat-butt", vision_mode="marker")
    cfg = Engine([imu], procedure="gmaw-flat-butt", rig=marker, camera=posed, processor_factory=factory).config()["camera_view"]
    assert cfg["advice"] is None and cfg["yaw_deg"] == want.yaw_deg
    unposed = CameraModel.from_intrinsics(600.0, 600.0, 320.0, 240.0)
    assert Engine([imu], procedure="gtaw-flat-butt", camera=unposed, processor_factory=factory).config()["camera_view"] is None
    assert Engine([imu], procedure="gtaw-flat-butt", processor_factory=factory).config()["camera_view"] is None
