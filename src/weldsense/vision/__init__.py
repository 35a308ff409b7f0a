"""Vision: calibration (V1), the work plane (V2), the silhouette tracker (V3-V9), the marker tracker.

    tracker = weldsense.vision.TorchTracker(camera, mode="silhouette", rig=rig)
    obs = tracker.update(image, t)          # Observation | None

``CameraModel`` is :class:`weldsense.geometry.camera.CameraModel`, re-exported.
"""

from ..geometry.camera import CameraModel
from .observation import GOOD_QUALITY, REASONS, TIP_GOOD_SIGMA_PX, Observation
from .offline import observations_to_frame, track_session
from .settings import TrackerSettings
from .tracker import TorchTracker

__all__ = [
    "CameraModel",
    "Observation",
    "GOOD_QUALITY",
    "TIP_GOOD_SIGMA_PX",
    "REASONS",
    "TrackerSettings",
    "TorchTracker",
    "track_session",
    "observations_to_frame",
]
