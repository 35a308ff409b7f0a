"""``TorchTracker``: one front door for the silhouette (V3-V9) and marker trackers."""

from __future__ import annotations

import numpy as np

from ..errors import ConfigError
from ..geometry.camera import CameraModel
from .observation import Observation
from .settings import TrackerSettings

MODES = ("silhouette", "marker")


class TorchTracker:
    """``TorchTracker(camera, mode="silhouette"|"marker", rig=None, settings=None)``.

    ``update(image, t) -> Observation | None``: one frame (HxW grey or HxWx3 BGR,
    uint8) with its stamp t (s).  None when no torch is found (``last_reason`` then
    says "not_found"); an empty, constant or all-NaN frame gives None too.
    ``rig`` (``weldsense.session.model.Rig``) gives the torch's length and radius
    and, in marker mode, the marker; ``settings`` a :class:`TrackerSettings`.
    """

    def __init__(self, camera: CameraModel, mode: str = "silhouette", rig=None, settings: TrackerSettings | None = None):
        if camera is None:
            raise ConfigError("TorchTracker: a CameraModel is needed (no cam0/sensor.yaml?)")
        if mode not in MODES:
            raise ConfigError(f"vision mode {mode!r}: expected one of {', '.join(MODES)}")
        self.camera = camera
        self.mode = mode
        self.settings = settings or TrackerSettings()
        if mode == "silhouette":
            from .silhouette import SilhouetteTracker

            self._impl = SilhouetteTracker(camera, rig=rig, settings=self.settings)
        else:
            from .marker import MarkerTracker

            self._impl = MarkerTracker(camera, rig=rig, settings=self.settings)
        self.last_reason = ""

    def update(self, image, t: float) -> Observation | None:
        img = np.asarray(image) if image is not None else None
        if img is None or img.size == 0 or img.ndim not in (2, 3):
            self.last_reason = "not_found"
            return None
        if img.dtype != np.uint8:
            img = np.clip(np.nan_to_num(img.astype(np.float64), nan=0.0, posinf=255.0, neginf=0.0), 0, 255).astype(np.uint8)
        if img.shape[:2] != (self.camera.height, self.camera.width):
            raise ConfigError(
                f"frame is {img.shape[1]}x{img.shape[0]} px but the camera model is "
                f"{self.camera.width}x{self.camera.height} (cam0/sensor.yaml resolution)"
            )
        obs = self._impl.update(img, t)
        self.last_reason = "not_found" if obs is None else obs.reason
        return obs

    def reset(self):
        """Forget the track (next frame is a full-frame search)."""
        self._impl.reset()

    def get_state(self):
        return self._impl.get_state() if hasattr(self._impl, "get_state") else None

    def set_state(self, state):
        if hasattr(self._impl, "set_state"):
            self._impl.set_state(state)
