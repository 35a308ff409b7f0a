"""The real-time engine: merge the sources' events in time order, estimate, publish, record.

::

    sources (threads, bounded queues) --> merge by t_ns --> LiveProcessor.push_imu
                                                   |           ^        |
                                      frames       |           |        v
                              tracking thread <----+   push_observation  latest row -> FeedbackTracker
                              (LiveProcessor.track) -----------'        |            '-> snapshot() (60 Hz)
                                                   v                    v
                                     recorder thread (SessionWriter) <- settled rows (live_estimates.csv)

Tracking.  Frames are tracked on their own thread (``frames_in_flight`` out at most) while
the IMU goes on; the observation is applied at the frame's capture time when it comes
back (the estimator replays the IMU since).  Only *settled* rows — rows no frame in flight
can change any more — are recorded, so a recording does not depend on thread timing and
equals :func:`weldsense.live.offline.reprocess` of it.

Merging.  Each source stamps its events at arrival (``t_ns``).  An event is handed to
the estimator once every other running source has produced something at least as
late, or once it is ``hold_s`` old; so events from different threads reach the
estimator in stamp order, and a quiet or dead source delays nothing by more than
``hold_s``.  Camera frames are re-stamped ``t - camera_offset_s`` (the camera-IMU
offset: frames arrive late by the camera's latency) before merging; the hold then
grows by the offset so an IMU sample never overtakes a frame taken before it.

Passes.  A pass is a recording: :meth:`Engine.start_pass` opens a session folder
(``SessionWriter``) and a fresh estimator and feedback tracker, so the recorded pass
reprocesses offline (``weldsense.pipeline.process``) to what was shown live.
:meth:`Engine.stop_pass` closes the folder, processes it in the background (report.html)
and enters it into the history.  The writer hands rows to the OS as it goes, so a crash
or Ctrl-C leaves a readable session.
"""

from __future__ import annotations

import collections
import csv
import logging
import math
import queue
import threading
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from ..errors import ConfigError
from .events import FrameEvent, ImuEvent

log = logging.getLogger(__name__)

#: the estimates.csv columns (DESIGN.md §5) the live path records and shows
EST_COLUMNS = ["t_ns", "q_w", "q_x", "q_y", "q_z", "tip_x_mm", "tip_y_mm", "tip_z_mm", "work_angle_deg",
               "travel_angle_deg", "travel_speed_mm_s", "ctwd_mm", "aim_mm", "vision_ok", "imu_ok"]
#: frames recorded but not tracked live (the engine was behind), one stamp per line
SKIPPED_CSV = "live_frames_skipped.csv"
#: gauges on the dashboard: quantity -> estimates column
GAUGES = {"travel_angle": "travel_angle_deg", "work_angle": "work_angle_deg",
          "travel_speed": "travel_speed_mm_s", "ctwd": "ctwd_mm", "aim": "aim_mm"}


_SKIPPED = object()  # a frame the tracking thread did not track (the engine was behind)


class Processor(Protocol):
    """What the engine needs of the estimator (weldsense.pipeline.LiveProcessor has it).

    Optional, used when present: ``track(t, image)`` / ``expect(t)`` / ``cancel(t)`` /
    ``push_observation(t, obs)`` (tracking on the tracking thread), ``final_rows()`` /
    ``flush()`` (settled rows to record; without them the newest row is recorded).
    """

    def push_imu(self, t: float, gyr, acc) -> dict | None: ...

    def push_frame(self, t: float, image) -> Any: ...


@dataclass
class EngineSettings:
    """Engine parameters.

    publish_hz: float = 60 — rate at which subscribers get the latest estimate (Hz).
    hold_s: float = 0.005 — longest an event waits for the other sources before merging (s).
    camera_offset_s: float = 0 — frames are re-stamped t - offset before merging (s); the
        camera's latency relative to the IMU when known from calibration.
    frames: str = "png" — how a pass records frames ("png" survives a crash; "video" is smaller).
    record_estimates: bool = True — also write the live estimates to PASS/live_estimates.csv.
    process_at_end: bool = True — process the pass offline at stop (report.html) and add it to history.
    max_frame_lag_s: float = 0.2 — a live frame older than this (s since it arrived) when its turn
        comes is recorded but not tracked: the engine has fallen behind and the IMU must not wait
        for vision.  Recordings that must equal offline processing (``replay:``) are never skipped.
    frames_in_flight: int = 4 — frames handed to the tracking thread and not back yet, at most;
        the engine waits when that many are out (0: track on the engine thread itself).
    imu_calibration: ImuCalibration | None = None — ``weldsense calibrate-imu``'s result, applied
        to every IMU sample before the estimator (ω = G (ω_meas − b_w), a = C (a_meas − b_a)).  A
        pass still records the samples as they came; it gets a copy of the calibration as
        ``imu_calibration.yaml`` and is processed with it at its end.
    """

    publish_hz: float = 60.0
    hold_s: float = 0.005
    camera_offset_s: float = 0.0
    frames: str = "png"
    record_estimates: bool = True
    process_at_end: bool = True
    max_frame_lag_s: float = 0.2
    frames_in_flight: int = 4
    imu_calibration: object = None

    def __post_init__(self):
        if not (1.0 <= self.publish_hz <= 1000.0):
            raise ConfigError(f"publish_hz = {self.publish_hz} Hz is out of range [1, 1000]")
        if not (0.0 <= self.hold_s <= 1.0):
            raise ConfigError(f"hold_s = {self.hold_s} s is out of range [0, 1]")
        if not (-1.0 <= self.camera_offset_s <= 1.0):
            raise ConfigError(f"camera offset = {self.camera_offset_s} s is out of range [-1, 1]")
        if self.frames not in ("png", "video"):
            raise ConfigError(f"frames must be png or video, got {self.frames!r}")
        if self.imu_calibration is not None and not callable(getattr(self.imu_calibration, "apply", None)):
            raise ConfigError("imu_calibration must be an ImuCalibration (weldsense calibrate-imu's result)")

    def imu_sample(self, gyr, acc):
        """The sample the estimator gets: calibrated when a calibration is set."""
        if self.imu_calibration is None:
            return gyr, acc
        return self.imu_calibration.apply(gyr, acc)


@dataclass
class PassInfo:
    """One pass (recording) as the dashboard shows it."""

    id: str
    path: Path
    welder: str | None
    started_wall: float
    state: str = "recording"  # recording | processing | done | failed | stopped
    stopped_wall: float | None = None
    message: str = ""
    report: Path | None = None
    summary: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        end = self.stopped_wall or time.time()
        return {"id": self.id, "path": str(self.path), "welder": self.welder, "state": self.state,
                "elapsed_s": round(end - self.started_wall, 1), "message": self.message,
                "report_url": f"/passes/{self.id}/report.html" if self.report else None,
                "score": self.summary.get("score")}


def _default_processor_factory(camera, rig, imu_sensor, vision: bool):
    from ..pipeline import LiveProcessor

    sensors = ("imu", "vision") if (vision and camera is not None) else ("imu",)
    return LiveProcessor(camera, rig, imu_sensor, sensors=sensors)


def _jsonable(v):
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        f = float(v)
        return f if math.isfinite(f) else None
    return None


class _Recorder:
    """A pass's session folder, written on its own thread so disk never stalls the estimator."""

    def __init__(self, info: PassInfo, rig, imu_sensor, camera, frames: str, record_estimates: bool):
        from ..session.writer import SessionWriter

        self.info = info
        self.writer = SessionWriter(info.path, rig=rig, imu_sensor=imu_sensor, camera=camera, frames=frames)
        self.q: collections.deque = collections.deque()  # appended by the engine, drained here
        self.est_file = None
        self.est_csv = None
        if record_estimates:
            self.est_file = open(info.path / "live_estimates.csv", "w", newline="", buffering=1 << 16)
            self.est_csv = csv.writer(self.est_file)
            self.est_csv.writerow(EST_COLUMNS)
        self.skip_file = None
        self.error: str | None = None
        self._last_flush = time.monotonic()
        self.thread = threading.Thread(target=self._run, name=f"recorder {info.id}", daemon=True)
        self.thread.start()

    #: items waiting before put() makes the engine wait (a disk that cannot keep up slows the
    #: engine instead of filling the memory; a recording must be complete)
    max_backlog = 50_000

    def put(self, item) -> None:
        self.q.append(item)  # deque.append is atomic: no lock, no wake-up per item
        while len(self.q) > self.max_backlog and self.thread.is_alive():
            time.sleep(0.001)

    def _items(self):
        """The queued items in order; while the queue is empty, a ("tick",) whenever the rows
        written were last flushed more than 0.2 s ago (so they reach the OS while idle)."""
        q = self.q
        while True:
            if q:
                yield q.popleft()
            else:
                time.sleep(0.005)
                if time.monotonic() - self._last_flush > 0.2:
                    yield ("tick",)

    def _run(self) -> None:
        w = self.writer
        for item in self._items():
            kind = item[0]
            try:
                if kind == "imu":
                    # this sample and those queued right behind it, written in one block
                    batch = [item]
                    q = self.q
                    while q and q[0][0] == "imu" and len(batch) < 512:
                        batch.append(q.popleft())
                    t_ns = np.array([b[1] for b in batch], np.int64)
                    w.add_imu(t_ns, np.array([b[2] for b in batch], float), np.array([b[3] for b in batch], float))
                    mags = [(b[1], b[4]) for b in batch if b[4] is not None]
                    if mags:
                        w.add_mag(np.array([m[0] for m in mags], np.int64), np.array([m[1] for m in mags], float))
                    if self.est_csv is not None:
                        self.est_csv.writerows(b[5] for b in batch if b[5] is not None)
                elif kind == "frame":
                    w.add_frame(item[1], item[2], source=item[3])
                elif kind == "est":
                    if self.est_csv is not None:
                        self.est_csv.writerow(item[1])
                elif kind == "skip":
                    if self.skip_file is None:
                        self.skip_file = open(self.info.path / SKIPPED_CSV, "w", buffering=1 << 12)
                        self.skip_file.write("#timestamp [ns]\n")
                    self.skip_file.write(f"{item[1]}\n")
                elif kind == "close":
                    break
            except Exception as exc:  # a bad row must not end the recording
                self.error = f"{type(exc).__name__}: {exc}"
                log.warning("pass %s: %s", self.info.id, self.error)
            now = time.monotonic()
            if now - self._last_flush > 0.2:
                self._last_flush = now
                for f in (self.est_file, self.skip_file):
                    if f is not None:
                        f.flush()
                for a in w._appenders():  # rows to the OS (no fsync): survives a killed process
                    a.write_pending()
        w.close()
        for f in (self.est_file, self.skip_file):
            if f is not None:
                f.close()

    def close(self, timeout: float = 30.0) -> None:
        self.q.append(("close",))
        self.thread.join(timeout)


class Engine:
    """Sources -> estimator -> subscribers + recording.  See the module docstring."""

    def __init__(
        self,
        sources,
        *,
        procedure,
        rig=None,
        camera=None,
        imu_sensor=None,
        record_root=None,
        settings: EngineSettings | None = None,
        processor_factory=None,
        vision: bool = True,
        history_db=None,
    ):
        from ..session.model import ImuSensor, Rig
        from ..weld.procedures import load_procedure

        self.sources = list(sources)
        self._check_sources()
        self.settings = settings or EngineSettings()
        self.procedure = load_procedure(procedure)
        self.rig = rig if rig is not None else Rig(process=self.procedure.process, procedure=self.procedure.name)
        self.camera = camera
        self.imu_sensor = imu_sensor if imu_sensor is not None else ImuSensor()
        self.vision = vision and camera is not None
        self.record_root = None if record_root is None else Path(record_root)
        self.history_db = history_db
        self._factory = processor_factory or _default_processor_factory
        self.wake = threading.Event()
        self._lock = threading.RLock()
        self._proc_lock = threading.Lock()  # held while an event is handled and while a pass starts/stops
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.finished = threading.Event()  # every finite source ended and everything was processed
        self.started_mono = math.nan  # time.monotonic() at start()
        self.stream_s = math.nan  # s from start() until every finite source's last event was processed
        self._deques = {id(s): collections.deque() for s in self.sources}
        self._watermark = {id(s): -(1 << 62) for s in self.sources}
        self._hold_ns = int(round((self.settings.hold_s + max(self.settings.camera_offset_s, 0.0)) * 1e9))
        self._off_ns = int(round(self.settings.camera_offset_s * 1e9))
        self.processor = None
        self.tracker = None
        self.t0_ns: int | None = None
        self._last_imu_t = None
        self._last_frame_t = None
        self.latest_row: dict | None = None
        self.latest_wall_ns: int | None = None
        self.latest_t_ns: int | None = None
        self.seq = 0
        self.n_imu = 0
        self.n_frames = 0
        self.n_late = 0
        self.n_skipped = 0
        self._by_name = {s.name: s for s in self.sources}
        self.last_observation = None
        self.events: collections.deque = collections.deque(maxlen=20)
        self.current: PassInfo | None = None
        self.passes: list[PassInfo] = []
        self._recorder: _Recorder | None = None
        self._finishers: list[threading.Thread] = []
        # tracking thread: (processor, event, t, exact) in; (processor, event, t, obs) out
        self._track_in: queue.Queue = queue.Queue(maxsize=max(1, self.settings.frames_in_flight))
        self._track_out: collections.deque = collections.deque()
        self._inflight = 0
        self._track_thread: threading.Thread | None = None
        self.latency: collections.deque = collections.deque(maxlen=5000)  # ms, reported by pages
        self.proc_ms: collections.deque = collections.deque(maxlen=2000)  # estimator time per event
        self._new_processor()

    # -- set-up ---------------------------------------------------------------------------
    def _check_sources(self) -> None:
        if not self.sources:
            raise ConfigError("no source given (e.g. --source sim)")
        session_clock = [s for s in self.sources if s.clock == "session"]
        if session_clock and len(self.sources) > 1:
            raise ConfigError(
                f"source {session_clock[0].spec!r} plays a recording on its own clock; it cannot be combined with other sources"
            )
        imu = [s for s in self.sources if "imu" in s.kind]
        cam = [s for s in self.sources if "camera" in s.kind]
        if len(imu) != 1:
            raise ConfigError(f"exactly one IMU source is needed, got {len(imu)} ({', '.join(s.spec for s in imu) or 'none'})")
        if len(cam) > 1:
            raise ConfigError(f"at most one camera source, got {len(cam)}")

    def _new_processor(self) -> None:
        from ..weld.feedback import FeedbackTracker

        self.processor = self._factory(self.camera, self.rig, self.imu_sensor, self.vision)
        if hasattr(self.processor, "background"):
            self.processor.background = True  # slow re-estimates (time offset) off the engine thread
        self.tracker = FeedbackTracker(self.procedure)
        # rows the estimator has settled (no frame in flight can change them) are recorded;
        # the stamps of the samples still waiting for theirs
        self._settled = getattr(self.processor, "final_rows", None)
        self._unsettled: collections.deque = collections.deque()
        self.t0_ns = None
        self._last_imu_t = None
        self._last_frame_t = None

    def warm_up(self) -> float:
        """Run a throwaway estimator over a few events so JIT compilation happens now, not mid-pass.

        Returns the seconds it took.  Sources offer representative events (a recording's
        middle); a camera without a recording gets a blank frame of the calibrated size.
        """
        t_start = time.perf_counter()
        proc = self._factory(self.camera, self.rig, self.imu_sensor, self.vision)
        events = [ev for s in self.sources for ev in s.warmup_events()]
        if not any(isinstance(e, ImuEvent) for e in events):
            events += [ImuEvent(k * 5_000_000, 0, np.zeros(3), np.array([0.0, 0.0, 9.81])) for k in range(50)]
        if self.vision and not any(isinstance(e, FrameEvent) for e in events):
            h, w = int(self.camera.height), int(self.camera.width)
            events.append(FrameEvent(125_000_000, 0, np.zeros((h, w, 3), np.uint8)))
        t0 = min(e.t_ns for e in events)
        last_imu = None
        for ev in events:
            t = (ev.t_ns - t0) / 1e9
            try:
                if isinstance(ev, ImuEvent):
                    if last_imu is not None and t <= last_imu:
                        t = last_imu + 0.005
                    last_imu = t
                    proc.push_imu(t, *self.settings.imu_sample(ev.gyr, ev.acc))
                elif self.vision:
                    proc.push_frame(t, ev.image)
            except Exception as exc:  # warm-up is best effort; the real run reports errors
                log.debug("warm-up: %s", exc)
        return time.perf_counter() - t_start

    def start(self) -> None:
        self.started_mono = time.monotonic()
        for s in self.sources:
            s.start(self.wake)
        self._thread = threading.Thread(target=self._run, name="live engine", daemon=True)
        self._thread.start()
        if self.vision and self.settings.frames_in_flight > 0:
            self._track_thread = threading.Thread(target=self._track_loop, name="live tracker", daemon=True)
            self._track_thread.start()

    def stop(self, finish_pass: bool = True, timeout: float = 120.0) -> None:
        """Stop sources and the engine; end the current pass (processing it when asked)."""
        for s in self.sources:
            s._stop.set()
        for s in self.sources:
            s.stop(1.0)
        self._stop.set()
        self.wake.set()
        if self._thread is not None:
            self._thread.join(5.0)
        if self._track_thread is not None:
            try:
                self._track_in.put(None, timeout=5.0)
            except queue.Full:
                pass
            self._track_thread.join(5.0)
        if self.current is not None:
            self.stop_pass(process=finish_pass and self.settings.process_at_end)
        self.wait_passes(timeout)

    def wait_passes(self, timeout: float = 120.0) -> None:
        deadline = time.monotonic() + timeout
        for th in list(self._finishers):
            th.join(max(0.0, deadline - time.monotonic()))

    # -- passes ---------------------------------------------------------------------------
    def start_pass(self, welder: str | None = None) -> PassInfo:
        # lock order everywhere: _proc_lock, then _lock (the engine thread holds _proc_lock
        # while handling an event and takes _lock to publish)
        with self._proc_lock, self._lock:
            if self.current is not None:
                raise ConfigError(f"pass {self.current.id} is still recording; stop it first")
            if self.record_root is None:
                raise ConfigError("no recording folder (start with --record DIR)")
            self.record_root.mkdir(parents=True, exist_ok=True)
            n = len(self.passes) + 1
            stamp = time.strftime("%Y%m%d-%H%M%S")
            pid = f"pass-{n:03d}-{stamp}"
            while (self.record_root / pid).exists():
                n += 1
                pid = f"pass-{n:03d}-{stamp}"
            welder = (welder or self.rig.welder or None)
            info = PassInfo(pid, self.record_root / pid, welder, time.time())
            rig = replace(self.rig, welder=welder)
            camera = self.camera if self.vision else None
            recorder = _Recorder(info, rig, self.imu_sensor, camera, self.settings.frames,
                                 self.settings.record_estimates)
            self._recorder = recorder
            if self.settings.imu_calibration is not None:  # what the pass is processed with
                from ..imu.calibration import PASS_CALIBRATION_FILE

                self.settings.imu_calibration.save(info.path / PASS_CALIBRATION_FILE)
            self._new_processor()
            self.current = info
            self.passes.append(info)
            self.events.clear()
            log.info("pass %s: recording to %s", pid, info.path)
            return info

    def stop_pass(self, process: bool | None = None) -> PassInfo | None:
        with self._proc_lock, self._lock:
            info, rec = self.current, self._recorder
            if info is None:
                return None
            self._wait_tracked()
            flush = getattr(self.processor, "flush", None)
            if flush is not None and self._settled is not None:
                self._record_settled(flush())  # the pass's last rows, as they stand
            self.current, self._recorder = None, None
        info.stopped_wall = time.time()
        rec.close()
        if rec.error:
            info.message = f"recording: {rec.error}"
        process = self.settings.process_at_end if process is None else process
        if not process:
            info.state = "stopped"
            return info
        info.state = "processing"
        th = threading.Thread(target=self._finish, args=(info,), name=f"finish {info.id}", daemon=True)
        self._finishers.append(th)
        th.start()
        return info

    def _finish(self, info: PassInfo) -> None:
        """Process the recorded pass offline, write its report and enter it into the history."""
        try:
            from ..pipeline import process
            from ..session.reader import load_session

            session = load_session(info.path)
            sensors = ("imu", "vision") if (self.vision and session.n_frames) else ("imu",)
            result = process(session, sensors=sensors, imu_calibration=self.settings.imu_calibration)
            out = info.path / "report"
            if info.welder:
                result.summary["welder"] = info.welder  # the report names them, compares with their passes
            result.write(out, history=self.history_db)
            info.summary = dict(getattr(result, "summary", {}) or {})
            rep = out / "report.html"
            if not rep.exists():
                try:
                    from ..report.html import write_report

                    write_report(out, history=self.history_db)
                except Exception as exc:
                    log.warning("pass %s: report: %s", info.id, exc)
            info.report = rep if rep.exists() else None
            self._record_history(info, out)
            info.state = "done"
        except Exception as exc:
            info.state = "failed"
            info.message = f"{type(exc).__name__}: {exc}"
            log.warning("pass %s: processing failed: %s", info.id, info.message)

    def _record_history(self, info: PassInfo, out: Path) -> None:
        try:
            from ..report import history
        except ImportError:
            return
        try:
            kw = {"welder": info.welder, "procedure": self.procedure.name, "session_path": str(info.path)}
            if self.history_db is not None:
                kw["db_path"] = self.history_db
            history.record_pass(out, **kw)
        except Exception as exc:
            log.warning("pass %s: history: %s", info.id, exc)
            info.message = (info.message + "; " if info.message else "") + f"history: {exc}"

    # -- the loop -------------------------------------------------------------------------
    def _run(self) -> None:
        while not self._stop.is_set():
            self.wake.wait(0.002)
            self.wake.clear()
            try:
                self._drain()
                self._merge()
                if self._track_out:
                    with self._proc_lock:
                        self._apply_tracked()
            except Exception:  # an estimator bug must be seen, but must not stop the sources
                log.exception("engine: event failed")
            if all(s.ended for s in self.sources) and all(s.queue.empty() for s in self.sources) and not any(
                self._deques.values()
            ) and self._inflight == 0 and not self._track_out:
                if not self.finished.is_set():
                    self.stream_s = time.monotonic() - self.started_mono  # start to the last event processed
                self.finished.set()

    def _drain(self) -> None:
        for s in self.sources:
            d = self._deques[id(s)]
            while True:
                try:
                    ev = s.queue.get_nowait()
                except queue.Empty:
                    break
                if isinstance(ev, FrameEvent) and self._off_ns:
                    ev.t_ns -= self._off_ns
                d.append(ev)
                self._watermark[id(s)] = max(self._watermark[id(s)], ev.t_ns)

    def _merge(self) -> None:
        now = time.monotonic_ns()
        while True:
            best, best_t = None, None
            for s in self.sources:
                d = self._deques[id(s)]
                if d and (best_t is None or d[0].t_ns < best_t):
                    best, best_t = s, d[0].t_ns
            if best is None:
                return
            if len(self.sources) > 1 and best.clock == "host" and now - best_t < self._hold_ns:
                # wait for the others unless each has already produced something as late
                waiting = False
                for s in self.sources:
                    if s is best or s.ended or s.status()["state"] not in ("ok", "garbage", "connecting"):
                        continue
                    if not self._deques[id(s)] and self._watermark[id(s)] < best_t:
                        waiting = True
                        break
                if waiting:
                    return
            ev = self._deques[id(best)].popleft()
            with self._proc_lock:
                self._handle(ev)

    def _handle(self, ev) -> None:
        t_start = time.perf_counter()
        if self._track_out:
            self._apply_tracked()  # frames tracked meanwhile, before the next sample
        if isinstance(ev, ImuEvent):
            if self._last_imu_t is not None and ev.t_ns <= self._last_imu_t:
                self.n_late += 1
                return
            if self.t0_ns is None:
                self.t0_ns = ev.t_ns
            self._last_imu_t = ev.t_ns
            t = (ev.t_ns - self.t0_ns) / 1e9
            row = self.processor.push_imu(t, *self.settings.imu_sample(ev.gyr, ev.acc))
            self.n_imu += 1
            est = self._publish_row(row, ev, t) if row is not None else None
            rec = self._recorder
            if self._settled is not None:
                est = None
                if rec is not None and self.settings.record_estimates:
                    self._unsettled.append(ev.t_ns)
            if rec is not None:  # without settled rows: sample and estimate in one item
                rec.put(("imu", ev.t_ns, ev.gyr, ev.acc, ev.mag, est))
            if self._settled is not None:
                self._record_settled(self._settled())
        else:
            if self.t0_ns is None or ev.t_ns < self.t0_ns:
                return  # the session starts with its first IMU sample
            self._frame(ev)
        self.proc_ms.append((time.perf_counter() - t_start) * 1e3)

    def _frame(self, ev: FrameEvent) -> None:
        if self._last_frame_t is not None and ev.t_ns <= self._last_frame_t:
            self.n_late += 1
            return
        if self._last_imu_t is not None and ev.t_ns < self._last_imu_t:
            self.n_late += 1  # arrived after IMU samples stamped later (counted, still used)
        self._last_frame_t = ev.t_ns
        t = (ev.t_ns - self.t0_ns) / 1e9
        rec = self._recorder
        if rec is not None:
            rec.put(("frame", ev.t_ns, ev.image, ev.path))
        self.n_frames += 1
        if not self.vision:
            return
        src = self._by_name.get(ev.source)
        if src is not None and not src.exact and time.time_ns() - ev.wall_ns > self.settings.max_frame_lag_s * 1e9:
            self.n_skipped += 1  # behind: keep the IMU real time, this frame is only recorded
            if rec is not None:
                rec.put(("skip", ev.t_ns))
            return
        proc = self.processor
        if self._track_thread is not None and hasattr(proc, "track") and hasattr(proc, "expect"):
            # tracked on the tracking thread; the estimator meanwhile goes on with the IMU
            # and applies the observation at the frame's capture time when it comes back
            proc.expect(t)
            self._inflight += 1
            item = (proc, ev, t, src is None or src.exact)
            while True:
                try:
                    self._track_in.put(item, timeout=0.002)
                    break
                except queue.Full:
                    if self._track_out:
                        self._apply_tracked()
            return
        self.last_observation = proc.push_frame(t, ev.image)
        if self._settled is not None:
            self._record_settled(self._settled())

    def _track_loop(self) -> None:
        """The tracking thread: frames in, observations out, in order."""
        lag_ns = self.settings.max_frame_lag_s * 1e9
        while True:
            item = self._track_in.get()
            if item is None:
                return
            proc, ev, t, exact = item
            if not exact and time.time_ns() - ev.wall_ns > lag_ns:
                obs = _SKIPPED  # fell behind: keep the IMU real time, this frame is only recorded
            else:
                try:
                    obs = proc.track(t, ev.image)
                except Exception:  # a tracker bug must be seen, but must not stop the others
                    log.exception("tracker: frame at %.3f s failed", t)
                    obs = None
            self._track_out.append((proc, ev, t, obs))
            self.wake.set()

    def _apply_tracked(self) -> None:
        """Observations back from the tracking thread, to the estimator (engine thread)."""
        out = self._track_out
        while out:
            proc, ev, t, obs = out.popleft()
            self._inflight -= 1
            if proc is not self.processor:
                continue  # the pass ended meanwhile
            if obs is _SKIPPED:
                proc.cancel(t)
                self.n_skipped += 1
                rec = self._recorder
                if rec is not None:
                    rec.put(("skip", ev.t_ns))
                continue
            proc.push_observation(t, obs)
            self.last_observation = obs
        if self._settled is not None:
            self._record_settled(self._settled())

    def _wait_tracked(self, timeout: float = 30.0) -> None:
        """Every frame handed to the tracking thread back and applied (the end of a pass)."""
        deadline = time.monotonic() + timeout
        while self._inflight > 0 and time.monotonic() < deadline:
            if self._track_out:
                self._apply_tracked()
            else:
                time.sleep(0.001)

    def _record_settled(self, rows) -> None:
        """Settled estimate rows to PASS/live_estimates.csv, each with its sample's stamp."""
        rec = self._recorder
        if rec is None or not self.settings.record_estimates:
            return
        stamps = self._unsettled
        for r in rows:
            if not stamps:
                break  # rows of samples from before the pass started
            t_ns = stamps.popleft()
            rec.put(("est", [t_ns if c == "t_ns" else r.get(c) for c in EST_COLUMNS]))

    def _publish_row(self, row: dict, ev: ImuEvent, t: float) -> list | None:
        row = dict(row)
        row["t_ns"] = int(ev.t_ns)
        events = self.tracker.update(t, row)
        with self._lock:
            self.latest_row = row
            self.latest_wall_ns = ev.wall_ns
            self.latest_t_ns = ev.t_ns
            self.seq += 1
            for e in events:
                self.events.append(e.to_dict())
        if self.settings.record_estimates and self._settled is None:
            return [row.get(c) if c != "t_ns" else int(ev.t_ns) for c in EST_COLUMNS]
        return None

    # -- what subscribers see --------------------------------------------------------------
    def config(self) -> dict:
        """Static description for the page: the procedure's bands, sources, rates."""
        bands = {}
        for q, b in self.procedure.bands.items():
            if q in GAUGES:
                bands[q] = {"target": b.target, "low": b.low, "high": b.high, "unit": b.unit}
        return {"type": "config", "procedure": self.procedure.name, "process": self.procedure.process,
                "bands": bands, "publish_hz": self.settings.publish_hz,
                "sources": [s.spec for s in self.sources], "welder": self.rig.welder,
                "recording": self.record_root is not None, "camera_view": self._camera_view()}

    def _camera_view(self) -> dict | None:
        """How the camera sees the seam (``vision.plane.view_geometry``) with its advice in
        silhouette mode, as summary.json's camera_view; None without a posed camera."""
        from ..vision.plane import view_geometry

        view = view_geometry(self.camera) if self.vision and self.camera.T_WC is not None else None
        if view is None:
            return None
        return view.summary(marker=(getattr(self.rig, "vision_mode", "silhouette") or "silhouette") == "marker")

    def snapshot(self) -> dict:
        """The latest estimate with band states and correction arrows, health and pass."""
        with self._lock:
            row = self.latest_row
            seq, wall, t_ns = self.seq, self.latest_wall_ns, self.latest_t_ns
            events = list(self.events)
            cur = self.current
            last = self.passes[-1] if self.passes else None
        q = {}
        if row is not None:
            for name, col in GAUGES.items():
                v = _jsonable(row.get(col))
                item = {"value": v}
                if name in self.procedure.bands:
                    item["state"] = self.tracker.band_state(name, float("nan") if v is None else v)
                    arrow = self.tracker.arrow(name, float("nan") if v is None else v)
                    item.update(arrow=arrow["direction"], glyph=arrow["glyph"], advice=arrow["message"])
                q[name] = item
        status = getattr(self.processor, "mounting_check_status", None)
        checks = {}
        if status is not None and (mounting := status()) is not None:
            checks["mounting"] = mounting
        flags = {}
        if row is not None:
            for k in ("vision_ok", "imu_ok"):
                if k in row:
                    flags[k] = bool(row[k]) if row[k] is not None else False
        return {
            "type": "estimate",
            "seq": seq,
            "t_ns": t_ns,
            "wall_ms": None if wall is None else wall / 1e6,
            "quantities": q,
            "flags": flags,
            "checks": checks,
            "alerts": self.tracker.active(),
            "events": events[-5:],
            "sources": [s.status() for s in self.sources],
            "pass": (cur or last).to_dict() if (cur or last) else None,
            "recording": cur is not None,
            "late": self.n_late,
            "skipped": self.n_skipped,
        }

    def report_latency(self, values_ms) -> None:
        vals = [float(v) for v in values_ms if isinstance(v, (int, float)) and math.isfinite(v) and -1e4 < v < 1e5]
        with self._lock:
            self.latency.extend(vals)

    def stats(self) -> dict:
        with self._lock:
            lat = np.array(self.latency, dtype=float)
            pm = np.array(self.proc_ms, dtype=float)
        out = {"n_imu": self.n_imu, "n_frames": self.n_frames, "late": self.n_late, "skipped_frames": self.n_skipped,
               "latency_n": int(lat.size), "sources": [s.status() for s in self.sources],
               "passes": [p.to_dict() for p in self.passes]}
        if lat.size:
            out.update(latency_median_ms=float(np.median(lat)), latency_p95_ms=float(np.percentile(lat, 95)))
        if pm.size:
            out.update(process_median_ms=float(np.median(pm)), process_p95_ms=float(np.percentile(pm, 95)))
        return out
