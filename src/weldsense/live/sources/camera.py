"""``camera:N`` or ``camera:URL``: frames through cv2.VideoCapture, stamped at arrival.

Three kinds of device hide behind one ``cv2.VideoCapture``:

* a camera (``camera:0``, ``camera:/dev/video2``): ``read`` blocks until the next frame;
  ``width``, ``height`` and ``fps`` are requested from the driver, and a camera that
  delivers another size than the one asked for is reported ``down`` (its calibration
  would not fit) rather than tracked with the wrong intrinsics;
* a stream (``camera:rtsp://...``, ``camera:http://.../video.mjpg``): the same, with
  open and read timeouts, so a sender that stalls is seen ``down`` and reconnected
  within ``read_timeout_s`` instead of FFmpeg's 30 s;
* a local recording (``camera:/path/pass.avi``, an image sequence ``frame_%03d.png``):
  played at its own frame rate (or ``fps`` if given), as the camera that recorded it
  would deliver it; at its end the source goes ``down`` and opens it again, like a
  camera unplugged and plugged back in.
"""

from __future__ import annotations

import math
import time

from ...errors import SourceError
from ..events import FrameEvent, now_ns
from .base import Source


class CameraSource(Source):
    """Frames from ``cv2.VideoCapture(device)``.

    device: int camera index, device path, stream URL or video file / image-sequence pattern.
    width, height: requested frame size (px); None keeps the device's.
    fps: requested frame rate (Hz); for a local recording, the rate it is played at
        (default: the rate stored in the file, 30 if it has none).
    open_timeout_s: streams only — longest wait for a URL to open (s), default 10.
    read_timeout_s: streams only — longest wait for one frame before the stream is taken
        as lost and reopened (s), default 2.
    """

    kind = "camera"

    def __init__(self, spec: str, device, width: int | None = None, height: int | None = None,
                 fps: float | None = None, open_timeout_s: float = 10.0, read_timeout_s: float = 2.0,
                 **kw):
        kw.setdefault("queue_size", 4)  # frames are big: keep only the freshest few
        kw.setdefault("stale_s", 1.0)
        super().__init__(spec, **kw)
        self.device = device
        self.width, self.height, self.fps = width, height, fps
        self.open_timeout_s, self.read_timeout_s = open_timeout_s, read_timeout_s
        self._cap = None
        self._last_t = 0
        self._period: float | None = None  # a local recording: seconds between frames
        self._due: float | None = None  # monotonic time the next recorded frame is due
        self._size_checked = False

    @property
    def is_stream(self) -> bool:
        return isinstance(self.device, str) and "://" in self.device

    def open(self) -> None:
        import cv2

        if self.is_stream:
            params = [cv2.CAP_PROP_OPEN_TIMEOUT_MSEC, int(self.open_timeout_s * 1000),
                      cv2.CAP_PROP_READ_TIMEOUT_MSEC, int(self.read_timeout_s * 1000)]
            cap = cv2.VideoCapture(self.device, cv2.CAP_ANY, params)
        else:
            cap = cv2.VideoCapture(self.device)
        if not cap.isOpened():
            cap.release()
            raise SourceError(f"camera {self.device!r}: cannot be opened")
        if self.width:
            cap.set(cv2.CAP_PROP_FRAME_WIDTH, int(self.width))
        if self.height:
            cap.set(cv2.CAP_PROP_FRAME_HEIGHT, int(self.height))
        if self.fps:
            cap.set(cv2.CAP_PROP_FPS, float(self.fps))
        self._period = None
        if isinstance(self.device, str) and not self.is_stream and cap.get(cv2.CAP_PROP_FRAME_COUNT) > 0:
            # a finite local recording: decoded far faster than real time unless paced
            rate = float(self.fps or cap.get(cv2.CAP_PROP_FPS) or 0.0)
            self._period = 1.0 / rate if math.isfinite(rate) and rate > 0 else 1.0 / 30.0
        self._due = None
        self._size_checked = False
        self._cap = cap

    def read(self) -> list:
        ok, image = self._cap.read()
        if not ok or image is None:
            raise SourceError(f"camera {self.device!r}: no frame (unplugged or end of stream)")
        if not self._size_checked:
            h, w = image.shape[:2]
            if (self.width and w != self.width) or (self.height and h != self.height):
                raise SourceError(f"camera {self.device!r}: delivers {w}x{h} frames, "
                                  f"asked for {self.width or w}x{self.height or h}")
            self._size_checked = True
        if self._period is not None:
            # recorded frame k is due at t_first + k * period, never sooner: the intervals
            # are the recording's.  More than a period late: start again from now, no burst
            now = time.monotonic()
            if self._due is None:
                self._due = now
            elif self._due > now and self._stop.wait(self._due - now):
                return []
            now = time.monotonic()
            self._due += self._period
            if self._due < now:
                self._due = now + self._period
        mono, wall = now_ns()
        t = max(mono, self._last_t + 1)
        self._last_t = t
        return [FrameEvent(t, wall, image, self.name)]

    def close(self) -> None:
        if self._cap is not None:
            cap, self._cap = self._cap, None
            cap.release()
