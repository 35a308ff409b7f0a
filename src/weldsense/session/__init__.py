"""The session folder (ASL/EuRoC layout, DESIGN.md §4): read, write, import.  I/O only.

``load_session(path)`` reads a folder, ``SessionWriter`` / ``write_session`` write one,
``importers`` convert other recordings (BROAD HDF5, x-io CSV).  docs/session-format.md
describes the files.
"""

from ..errors import SessionError
from .model import ElectrodeSpec, GroundTruth, ImuData, ImuSensor, MarkerSpec, Rig, Session
from .reader import load_session
from .writer import SessionWriter, write_camera_yaml, write_imu_yaml, write_session

__all__ = [
    "SessionError",
    "Session",
    "ImuData",
    "ImuSensor",
    "GroundTruth",
    "Rig",
    "ElectrodeSpec",
    "MarkerSpec",
    "load_session",
    "SessionWriter",
    "write_session",
    "write_camera_yaml",
    "write_imu_yaml",
]
