"""``replay:SESSION?speed=10``: a recorded session played back at real or accelerated speed.

Events keep the session's own stamps (``clock = "session"``), so the estimator sees
exactly what ``weldsense process`` sees; only the pacing follows the wall clock:
the event at session time t is released at ``start + (t - t0) / speed``
(``speed=0`` means as fast as possible).  The queue is lossless.

PNG frames are decoded ahead on ``decode_workers`` threads
(:func:`weldsense.session.png.read_png`: OpenCV's pixels, faster, without the GIL, so decoding
runs beside the estimator); each frame event carries the path of its
file, so a recording of the replay links or copies the file instead of encoding it again.
"""

from __future__ import annotations

import heapq
import time

import numpy as np

from ..events import FrameEvent, ImuEvent
from .base import EndOfSource, Source


class ReplaySource(Source):
    kind = "imu+camera"
    clock = "session"
    exact = True

    #: threads decoding PNG frames ahead (each at most PngFrames.read_ahead frames ahead)
    decode_workers = 2

    def __init__(self, spec: str, session, speed: float = 1.0, vision: bool = True, **kw):
        kw.setdefault("queue_size", 256)
        kw["lossless"] = True
        super().__init__(spec, **kw)
        self.session = session
        self.speed = float(speed)
        self.vision = vision and session.n_frames > 0
        if not self.vision:
            self.kind = "imu"
        self._it = None
        self._pending = None
        self._start_wall = None
        self._t0 = None
        self._done = False

    # session properties the engine needs for recording and the estimator
    @property
    def rig(self):
        return self.session.rig

    @property
    def camera(self):
        return self.session.camera if self.vision else None

    @property
    def imu_sensor(self):
        return self.session.imu_sensor

    def warmup_events(self) -> list:
        """IMU samples and frames from the middle of the recording (the torch in view)."""
        s = self.session
        imu = s.imu
        out = []
        for frac in (0.3, 0.5, 0.7):
            k = int(frac * (len(imu.t_ns) - 1))
            out += [ImuEvent(int(imu.t_ns[j]), 0, imu.gyr[j], imu.acc[j], None, self.name)
                    for j in range(max(0, k - 20), k + 1)]
            if self.vision:
                f = int(np.searchsorted(s.frame_t_ns, imu.t_ns[k]))
                f = min(max(f - 1, 0), s.n_frames - 1)
                for _t, image in s.frames(f, f + 1):
                    out.append(FrameEvent(int(s.frame_t_ns[f]), 0, image, self.name))
        return out

    def _events(self):
        s = self.session
        imu = s.imu
        t_ns = imu.t_ns.tolist()
        gyr, acc = imu.gyr, imu.acc

        def imu_iter():
            for i, t in enumerate(t_ns):
                yield (t, 0, i)

        streams = [imu_iter()]
        frames = None
        if self.vision:
            ft = s.frame_t_ns.tolist()
            frames = self._frames()
            streams.append(((t, 1, i) for i, t in enumerate(ft)))
        for t, kind, i in heapq.merge(*streams):
            if kind == 0:
                yield t, ImuEvent(int(t), 0, gyr[i], acc[i], None, self.name)
            else:
                image, path = next(frames)
                yield t, FrameEvent(int(t), 0, image, self.name, path)

    def _frames(self):
        """(image, PNG path or None) for every frame in order; PNGs decoded ahead on worker threads."""
        from ...session.reader import PngFrames

        reader = getattr(self.session, "_frame_reader", None)
        if not isinstance(reader, PngFrames):
            for _t, image in self.session.frames():
                yield image, None
            return
        for i, image in reader.images(workers=self.decode_workers):
            yield image, str(reader.path(i))

    def open(self) -> None:
        if self._done:
            raise EndOfSource()
        if self._it is None:  # a replay is opened once; a reopen continues where it was
            self._it = self._events()
            self._start_wall = time.monotonic()
            self._t0 = int(self.session.imu.t_ns[0])

    def read(self) -> list:
        out = []
        deadline = time.monotonic() + 0.02
        while True:
            if self._pending is None:
                try:
                    self._pending = next(self._it)
                except StopIteration:
                    self._done = True
                    if out:
                        return out
                    raise EndOfSource() from None
            t, ev = self._pending
            if self.speed > 0:
                due = self._start_wall + (t - self._t0) * 1e-9 / self.speed
                now = time.monotonic()
                if due > now:
                    if out:
                        return out
                    time.sleep(min(due - now, 0.02))
                    continue
            ev.wall_ns = time.time_ns()
            out.append(ev)
            self._pending = None
            if len(out) >= 64 or time.monotonic() > deadline:
                return out
