"""What sources hand to the engine: IMU samples and camera frames, stamped at arrival.

``t_ns`` is the sample's time on the engine's clock (int ns): for device sources the
host's monotonic clock read the moment the bytes arrived, for ``replay:`` and ``sim``
the recording's own stamps.  ``wall_ns`` is the host's wall clock (``time.time_ns``)
at the same moment; the dashboard compares it with its own clock to show
sample-to-screen latency.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np


@dataclass(slots=True)
class ImuEvent:
    t_ns: int
    wall_ns: int
    gyr: np.ndarray  # (3,) rad/s in S
    acc: np.ndarray  # (3,) m/s² in S
    mag: np.ndarray | None = None  # (3,) µT in S
    source: str = ""


@dataclass(slots=True)
class FrameEvent:
    t_ns: int
    wall_ns: int
    image: np.ndarray  # uint8 HxW or HxWx3 (BGR)
    source: str = ""
    path: str | None = None  # a PNG file holding exactly this image (a replayed recording), else None


def now_ns() -> tuple[int, int]:
    """(monotonic ns, wall ns) read together: the arrival stamp of a sample."""
    return time.monotonic_ns(), time.time_ns()
