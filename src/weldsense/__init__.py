"""weldsense — camera + IMU monitoring of a human welder's torch.

The stable Python API (DESIGN.md §7)::

    import weldsense as ws
    session = ws.load_session("SESSION")
    result = ws.process(session, sensors=("imu", "vision"))
    q = ws.estimate_orientation(gyr, acc, rate_hz)
    tracker = ws.vision.TorchTracker(camera, mode="silhouette")

Submodules load lazily so ``import weldsense`` stays fast.
"""

from __future__ import annotations

import importlib

from .errors import CalibrationError, ConfigError, SessionError, SourceError, WeldsenseError

__version__ = "0.1.0"

_LAZY = {
    "load_session": ("weldsense.session.reader", "load_session"),
    "process": ("weldsense.pipeline", "process"),
    "estimate_orientation": ("weldsense.imu.attitude", "estimate_orientation"),
}
_SUBMODULES = {"geometry", "session", "sim", "vision", "imu", "fusion", "weld", "report", "live"}

__all__ = [
    "load_session",
    "process",
    "estimate_orientation",
    "vision",
    "WeldsenseError",
    "SessionError",
    "CalibrationError",
    "ConfigError",
    "SourceError",
]


def __getattr__(name):
    if name in _LAZY:
        mod, attr = _LAZY[name]
        value = getattr(importlib.import_module(mod), attr)
    elif name in _SUBMODULES:
        value = importlib.import_module(f"weldsense.{name}")
    else:
        raise AttributeError(f"module 'weldsense' has no attribute {name!r}")
    globals()[name] = value
    return value
