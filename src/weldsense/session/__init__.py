"""The session folder (ASL/EuRoC layout, DESIGN.md §4): read, write, import.  I/O only."""

from ..errors import SessionError
from .model import GroundTruth, ImuData, ImuSensor, MarkerSpec, Rig, Session

__all__ = ["SessionError", "Session", "ImuData", "ImuSensor", "GroundTruth", "Rig", "MarkerSpec"]
