"""The IMU line protocol spoken by the ``serial:`` and ``udp:`` sources (docs/live.md).

One sample per line, comma-separated decimal numbers, ``\\n`` or ``\\r\\n`` terminated::

    [$]v1,v2,...,vn[*XX]

* The columns are named by ``format`` (default ``gx,gy,gz,ax,ay,az``).  Known names:
  ``t`` (device time), ``gx gy gz`` (gyro), ``ax ay az`` (accelerometer),
  ``mx my mz`` (magnetometer) and ``_`` (ignored column).  Gyro and accelerometer
  are required.
* Units are set per group: ``gyro=rad_s|deg_s`` (default rad_s), ``acc=m_s2|g``
  (default m_s2), ``mag=uT|gauss`` (default uT), ``time=s|ms|us|ns`` (default s).
* Optional NMEA-style checksum ``*XX``: two hex digits, the XOR of every byte
  between the optional leading ``$`` and the ``*``.  ``checksum=auto`` (default)
  checks it when present, ``required`` refuses lines without it, ``off`` ignores it.
* Blank lines and lines starting with ``#`` are skipped (banners, comments).

A bad line raises :class:`weldsense.errors.SourceError` naming the line and what was
expected; the sources count such lines and report a source that sends mostly garbage.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import ConfigError, SourceError

DEFAULT_FORMAT = "gx,gy,gz,ax,ay,az"
G0 = 9.80665  # standard gravity, m/s²

_UNITS = {
    "gyro": {"rad_s": 1.0, "rads": 1.0, "deg_s": math.pi / 180.0, "dps": math.pi / 180.0},
    "acc": {"m_s2": 1.0, "ms2": 1.0, "g": G0},
    "mag": {"ut": 1.0, "gauss": 100.0},
    "time": {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9},
}
_GROUPS = {"gx": "gyro", "gy": "gyro", "gz": "gyro", "ax": "acc", "ay": "acc", "az": "acc",
           "mx": "mag", "my": "mag", "mz": "mag", "t": "time"}


@dataclass
class LineSample:
    """One parsed line in SI: gyr rad/s, acc m/s², mag µT or None, device time s or None."""

    gyr: np.ndarray
    acc: np.ndarray
    mag: np.ndarray | None = None
    t_dev: float | None = None


@dataclass
class LineFormat:
    """How to read a line: column names, units, checksum policy (see module docstring)."""

    columns: list[str] = field(default_factory=lambda: DEFAULT_FORMAT.split(","))
    gyro: str = "rad_s"
    acc: str = "m_s2"
    mag: str = "uT"
    time: str = "s"
    checksum: str = "auto"  # auto | required | off

    def __post_init__(self):
        cols = [c.strip().lower() for c in self.columns]
        for c in cols:
            if c != "_" and c not in _GROUPS:
                raise ConfigError(f"format: unknown column {c!r} (expected t, gx..gz, ax..az, mx..mz or _)")
        named = [c for c in cols if c != "_"]
        if len(set(named)) != len(named):
            raise ConfigError(f"format: a column appears twice in {','.join(cols)!r}")
        for need in ("gx", "gy", "gz", "ax", "ay", "az"):
            if need not in cols:
                raise ConfigError(f"format: column {need!r} is required, got {','.join(cols)!r}")
        has_mag = [c in cols for c in ("mx", "my", "mz")]
        if any(has_mag) and not all(has_mag):
            raise ConfigError("format: give all of mx,my,mz or none")
        self.columns = cols
        for group in ("gyro", "acc", "mag", "time"):
            unit = str(getattr(self, group)).lower()
            if unit not in _UNITS[group]:
                raise ConfigError(f"{group}: unknown unit {unit!r} (expected one of {', '.join(_UNITS[group])})")
            setattr(self, group, unit)
        if self.checksum not in ("auto", "required", "off"):
            raise ConfigError(f"checksum: expected auto, required or off, got {self.checksum!r}")
        self._idx = {c: i for i, c in enumerate(cols) if c != "_"}
        self._scale = {g: _UNITS[g][getattr(self, g)] for g in ("gyro", "acc", "mag", "time")}

    @classmethod
    def from_options(cls, opts: dict) -> LineFormat:
        """Build from a source URL's query options (``format``, ``gyro``, ``acc``, ...)."""
        kw = {}
        if "format" in opts:
            kw["columns"] = opts["format"].split(",")
        for k in ("gyro", "acc", "mag", "time", "checksum"):
            if k in opts:
                kw[k] = opts[k]
        return cls(**kw)

    @property
    def has_mag(self) -> bool:
        return "mx" in self._idx

    @property
    def has_time(self) -> bool:
        return "t" in self._idx


def nmea_checksum(body: str) -> str:
    """XOR of the bytes of ``body`` as two upper-case hex digits (NMEA 0183)."""
    x = 0
    for b in body.encode("ascii", "replace"):
        x ^= b
    return f"{x:02X}"


def format_line(values, checksum: bool = False) -> str:
    """The line a device would send for ``values`` (used by tests and the docs' examples)."""
    body = ",".join(f"{float(v):.9g}" for v in values)
    return f"${body}*{nmea_checksum(body)}\n" if checksum else body + "\n"


def parse_line(line: str, fmt: LineFormat) -> LineSample | None:
    """Parse one line; ``None`` for a blank or comment line; SourceError if malformed."""
    s = line.strip()
    if not s or s.startswith("#"):
        return None
    if s.startswith("$"):
        s = s[1:]
    star = s.rfind("*")
    if star >= 0:
        body, given = s[:star], s[star + 1 :].strip()
        if fmt.checksum != "off":
            if len(given) != 2 or any(ch not in "0123456789abcdefABCDEF" for ch in given):
                raise SourceError(f"checksum: expected two hex digits after '*', got {given!r}")
            want = nmea_checksum(body)
            if given.upper() != want:
                raise SourceError(f"checksum mismatch: line says {given.upper()}, bytes give {want}")
    else:
        body = s
        if fmt.checksum == "required":
            raise SourceError("checksum required: expected '*XX' at the end of the line")
    parts = body.split(",")
    if len(parts) != len(fmt.columns):
        raise SourceError(
            f"expected {len(fmt.columns)} values ({','.join(fmt.columns)}), got {len(parts)}: {line.strip()[:60]!r}"
        )
    vals = np.empty(len(parts))
    for i, p in enumerate(parts):
        try:
            vals[i] = float(p)
        except ValueError:
            if fmt.columns[i] == "_":
                vals[i] = np.nan
                continue
            raise SourceError(f"column {i + 1} ({fmt.columns[i]}): expected a number, got {p.strip()[:20]!r}") from None
    idx, sc = fmt._idx, fmt._scale
    num = [vals[idx[c]] for c in ("gx", "gy", "gz", "ax", "ay", "az")]
    if not np.all(np.isfinite(num)):
        raise SourceError(f"gyro/accelerometer values must be finite, got {line.strip()[:60]!r}")
    gyr = np.array(num[:3]) * sc["gyro"]
    acc = np.array(num[3:]) * sc["acc"]
    mag = None
    if fmt.has_mag:
        mag = np.array([vals[idx[c]] for c in ("mx", "my", "mz")]) * sc["mag"]
    t_dev = float(vals[idx["t"]]) * sc["time"] if fmt.has_time else None
    return LineSample(gyr=gyr, acc=acc, mag=mag, t_dev=t_dev)


class LineBuffer:
    """Splits a byte stream into text lines; a line longer than ``max_len`` is garbage."""

    def __init__(self, max_len: int = 512):
        self.max_len = max_len
        self._buf = bytearray()

    def feed(self, data: bytes):
        """Yield complete lines (str); an overlong fragment is yielded as ``None``."""
        self._buf.extend(data)
        while True:
            nl = self._buf.find(b"\n")
            if nl < 0:
                if len(self._buf) > self.max_len:
                    self._buf.clear()
                    yield None
                return
            raw = bytes(self._buf[:nl])
            del self._buf[: nl + 1]
            if len(raw) > self.max_len:
                yield None
                continue
            yield raw.decode("ascii", "replace")


class DeviceClock:
    """Maps device time onto the host clock with the lowest latency seen.

        off_k = min(off_{k-1} + r·(t_k - t_{k-1}), arrival_k - t_dev_k)

    The minimum removes transport jitter (a sample can arrive late, never early); the
    slow upward relaxation r (default 100 ppm) follows a device crystal running slower
    than the host's.  A device clock going backwards (a restart) restarts the estimate.
    """

    def __init__(self, relax: float = 1e-4):
        self.relax = relax
        self._off: float | None = None
        self._last_dev: float | None = None

    def host_time(self, t_dev: float, arrival: float) -> float:
        if self._last_dev is not None and t_dev < self._last_dev:
            self._off = None
        off = arrival - t_dev
        if self._off is None:
            self._off = off
        else:
            self._off = min(self._off + self.relax * (t_dev - self._last_dev), off)
        self._last_dev = t_dev
        return t_dev + self._off
