"""``camera:N`` or ``camera:URL``: frames through cv2.VideoCapture, stamped at arrival."""

from __future__ import annotations

from ...errors import SourceError
from ..events import FrameEvent, now_ns
from .base import Source


class CameraSource(Source):
    kind = "camera"

    def __init__(self, spec: str, device, width: int | None = None, height: int | None = None,
                 fps: float | None = None, **kw):
        kw.setdefault("queue_size", 4)  # frames are big: keep only the freshest few
        kw.setdefault("stale_s", 1.0)
        super().__init__(spec, **kw)
        self.device = device
        self.width, self.height, self.fps = width, height, fps
        self._cap = None
        self._last_t = 0

    def open(self) -> None:
        import cv2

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
        self._cap = cap

    def read(self) -> list:
        ok, image = self._cap.read()
        mono, wall = now_ns()
        if not ok or image is None:
            raise SourceError(f"camera {self.device!r}: no frame (unplugged or end of stream)")
        t = max(mono, self._last_t + 1)
        self._last_t = t
        return [FrameEvent(t, wall, image, self.name)]

    def close(self) -> None:
        if self._cap is not None:
            cap, self._cap = self._cap, None
            cap.release()
