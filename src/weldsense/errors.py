"""Errors the library raises on bad input.

Every message names *what* and *where* (file, line or field) and *what was
expected*, so the CLI can print it as one line and exit with status 2.
"""


class WeldsenseError(Exception):
    """Base of every error weldsense raises for bad input or a failed device."""


class SessionError(WeldsenseError):
    """A session folder, one of its files or one of its rows is missing or malformed.

    Example message: ``mav0/imu0/data.csv line 51: expected 7 numbers, got 'not'``.
    """


class CalibrationError(WeldsenseError):
    """A calibration could not be computed (too few usable views, degenerate data)."""


class ConfigError(WeldsenseError):
    """A settings, procedure or rig file has an unknown key or an out-of-range value."""


class SourceError(WeldsenseError):
    """A live source (camera, serial port, UDP socket) vanished or sent garbage."""
