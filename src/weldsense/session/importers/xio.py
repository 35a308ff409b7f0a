"""x-io CSV (NGIMU ``sensors.csv``, x-IMU3 ``Inertial.csv``, x-io GUI exports) -> session folder.

The header names each column ``Quantity Axis (unit)``, e.g.::

    Time (s),Gyroscope X (deg/s),Gyroscope Y (deg/s),Gyroscope Z (deg/s),
    Accelerometer X (g),Accelerometer Y (g),Accelerometer Z (g),Magnetometer X (uT),...

We are liberal: any column order, extra columns ignored, magnetometer optional, and
the unit strings matched loosely (``deg``, ``deg/s``, ``°/s``, ``dps``, ``rad/s``;
``g``, ``m/s^2``; ``uT``, ``µT``, ``mT``, ``G``; ``s``, ``ms``, ``us``, ``ns``).  A
missing unit means x-io's default (s, deg/s, g, µT).  Everything is converted to SI:
gyro rad/s, acceleration m/s² with g = 9.80665 m/s² (standard gravity), stamps in ns.
"""

from __future__ import annotations

import logging
import re
from pathlib import Path

import numpy as np
import pandas as pd

from ...errors import SessionError
from ..model import ImuSensor, Rig
from ..writer import SessionWriter

log = logging.getLogger(__name__)

G = 9.80665  # m/s², standard gravity

TIME_UNITS = {
    "s": 1e9,
    "sec": 1e9,
    "seconds": 1e9,
    "ms": 1e6,
    "us": 1e3,
    "µs": 1e3,
    "μs": 1e3,
    "ns": 1.0,
}
GYR_UNITS = {
    "deg": np.pi / 180,
    "deg/s": np.pi / 180,
    "°/s": np.pi / 180,
    "°": np.pi / 180,
    "dps": np.pi / 180,
    "degrees/s": np.pi / 180,
    "rad/s": 1.0,
    "rad": 1.0,
}
ACC_UNITS = {"g": G, "mg": G / 1000, "m/s^2": 1.0, "m/s2": 1.0, "m/s²": 1.0, "ms^-2": 1.0}
MAG_UNITS = {
    "ut": 1.0,
    "µt": 1.0,
    "μt": 1.0,
    "microtesla": 1.0,
    "mt": 1e3,
    "nt": 1e-3,
    "g": 100.0,
    "gauss": 100.0,
    "mg": 0.1,
    "a.u.": 1.0,
    "au": 1.0,
}
QUANTITIES = {
    "gyroscope": ("gyr", GYR_UNITS, "deg/s"),
    "accelerometer": ("acc", ACC_UNITS, "g"),
    "magnetometer": ("mag", MAG_UNITS, "ut"),
}

_COLUMN = re.compile(r"^\s*(?P<name>[^()]*?)\s*(?:\((?P<unit>[^)]*)\))?\s*$")


def _parse_header(columns, rel: str) -> dict:
    """{'time': (col, scale), 'gyr': [(col, scale) x3], 'acc': [...], 'mag': [...] or absent}."""
    found: dict = {}
    for col in columns:
        m = _COLUMN.match(str(col))
        if not m:
            continue
        name = m["name"].lower().replace("_", " ").strip()
        unit = (m["unit"] or "").strip()
        if name in ("time", "timestamp"):
            u = unit.lower() or "s"
            if u not in TIME_UNITS:
                raise SessionError(
                    f"{rel}: column {col!r}: unknown time unit {unit!r} (expected s, ms, us or ns)"
                )
            found["time"] = (col, TIME_UNITS[u])
            continue
        parts = name.split()
        if len(parts) != 2 or parts[0] not in QUANTITIES or parts[1] not in ("x", "y", "z"):
            continue
        key, units, default = QUANTITIES[parts[0]]
        u = unit.strip().lower().replace(" ", "")
        if key == "gyr":
            u = u.replace("degrees", "deg").replace("/sec", "/s")
        u = u or default
        if u not in units:
            raise SessionError(
                f"{rel}: column {col!r}: unknown unit {unit!r} (expected one of {', '.join(sorted(set(units)))})"
            )
        if key == "mag" and u in ("a.u.", "au"):
            log.warning("%s: magnetometer in arbitrary units; written as is (not µT)", rel)
        found.setdefault(key, {})[parts[1]] = (col, units[u])
    missing = [k for k in ("time", "gyr", "acc") if k not in found]
    for key in ("gyr", "acc", "mag"):
        if key in found and len(found[key]) != 3:
            have = ", ".join(sorted(found[key]))
            raise SessionError(f"{rel}: header: {key} needs X, Y and Z columns, found only {have}")
    if missing:
        names = {
            "time": "Time (s)",
            "gyr": "Gyroscope X/Y/Z (deg/s)",
            "acc": "Accelerometer X/Y/Z (g)",
        }
        raise SessionError(
            f"{rel}: header: no {' / '.join(names[k] for k in missing)} column(s) "
            "(expected an x-io CSV header such as 'Time (s),Gyroscope X (deg/s),...')"
        )
    for key in ("gyr", "acc", "mag"):
        if key in found:
            found[key] = [found[key][a] for a in ("x", "y", "z")]
    return found


def read_xio(csv_path) -> dict:
    """Read and check an x-io CSV; returns t_ns (int64), gyr (rad/s), acc (m/s²), mag (µT) or None."""
    path = Path(csv_path)
    rel = path.name
    if not path.is_file():
        raise SessionError(f"{path}: x-io CSV file not found")
    try:
        df = pd.read_csv(path, skipinitialspace=True, dtype=str, keep_default_na=False)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise SessionError(
            f"{rel}: cannot be read as CSV ({str(exc).strip().splitlines()[0]})"
        ) from None
    cols = _parse_header(list(df.columns), rel)
    if len(df) == 0:
        raise SessionError(f"{rel}: no data rows after the header")

    def column(name, scale):
        raw = df[name]
        x = pd.to_numeric(raw, errors="coerce").to_numpy(dtype=float)
        bad = ~np.isfinite(x)
        if np.any(bad):
            i = int(np.argmax(bad))
            raise SessionError(
                f"{rel} line {i + 2}: column {name!r}: expected a finite number, got {raw.iloc[i]!r}"
            )
        return x * scale

    tcol, tscale = cols["time"]
    raw_t = pd.to_numeric(df[tcol], errors="coerce")
    if raw_t.isna().any():
        i = int(np.argmax(raw_t.isna().to_numpy()))
        raise SessionError(
            f"{rel} line {i + 2}: column {tcol!r}: expected a number, got {df[tcol].iloc[i]!r}"
        )
    if pd.api.types.is_integer_dtype(raw_t) and float(tscale).is_integer():
        t_ns = raw_t.to_numpy(dtype=np.int64) * np.int64(tscale)  # exact for integer µs / ns stamps
    else:
        t_ns = np.round(raw_t.to_numpy(dtype=float) * tscale).astype(np.int64)
    d = np.diff(t_ns)
    if np.any(d <= 0):
        i = int(np.argmax(d <= 0)) + 1
        raise SessionError(
            f"{rel} line {i + 2}: time {df[tcol].iloc[i]!r} is not after the previous row's "
            f"{df[tcol].iloc[i - 1]!r}; expected strictly increasing time"
        )
    out = {
        "t_ns": t_ns,
        "gyr": np.column_stack([column(c, s) for c, s in cols["gyr"]]),
        "acc": np.column_stack([column(c, s) for c, s in cols["acc"]]),
        "mag": np.column_stack([column(c, s) for c, s in cols["mag"]]) if "mag" in cols else None,
    }
    return out


def import_xio(csv_path, out, force: bool = False) -> Path:
    """Convert an x-io CSV to a session folder at ``out`` (IMU, and mag0 when present)."""
    d = read_xio(csv_path)
    t = d["t_ns"]
    rate = float((len(t) - 1) / ((t[-1] - t[0]) * 1e-9)) if len(t) > 1 else None
    rig = Rig(extra={"source": {"format": "xio", "file": Path(csv_path).name}})
    sensor = ImuSensor(
        rate_hz=rate, extra={"comment": f"imported from x-io CSV {Path(csv_path).name}"}
    )
    with SessionWriter(out, rig=rig, imu_sensor=sensor, force=force) as w:
        w.add_imu(t, d["gyr"], d["acc"])
        if d["mag"] is not None:
            w.add_mag(t, d["mag"])
    return Path(out)
