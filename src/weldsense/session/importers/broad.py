"""BROAD (Laidig et al., Data 6(7), 2021) HDF5 trial -> session folder.

One trial file holds, per sample at ``sampling_rate`` (285.714 Hz): ``imu_gyr`` (rad/s),
``imu_acc`` (m/s²), ``imu_mag`` (µT), ``opt_quat`` (optical reference orientation of the
IMU, [w, x, y, z] w.r.t. ENU, NaN during optical dropouts), ``opt_pos`` (m) and
``movement`` (bool, the samples to score).  The session gets:

* ``imu0/data.csv`` and ``mag0/data.csv`` on stamps ``t_ns = round(i * 1e9 / rate)``;
* ``imu0/sensor.yaml`` with ``rate_hz`` and ``T_BS`` = identity: BROAD has no torch, so
  the torch frame is taken to be the IMU frame and q_WT = q_WS (W = ENU, Z up);
* ``state_groundtruth_estimate0/data.csv``: p = opt_pos, q = opt_quat as stored (NaN
  rows kept: reference unavailable), v, b_w, b_a = NaN (BROAD provides none of them);
* ``state_groundtruth_estimate0/movement.csv``: the movement flag per truth row.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ...errors import SessionError
from ..model import ImuSensor, Rig
from ..writer import SessionWriter

DATASETS = {"imu_gyr": 3, "imu_acc": 3, "imu_mag": 3, "opt_quat": 4, "opt_pos": 3}


def read_broad(hdf5_path) -> dict:
    """The arrays of one BROAD trial, checked: shapes, finiteness of the IMU data, the rate."""
    import h5py

    path = Path(hdf5_path)
    if not path.is_file():
        raise SessionError(f"{path}: BROAD file not found")
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise SessionError(f"{path}: not a readable HDF5 file ({exc})") from None
    with f:
        out: dict = {}
        n = None
        for name, width in DATASETS.items():
            if name not in f:
                raise SessionError(
                    f"{path.name}: dataset {name!r} missing (expected a BROAD trial)"
                )
            a = np.asarray(f[name][()], dtype=float)
            if a.ndim != 2 or a.shape[1] != width or (n is not None and a.shape[0] != n):
                raise SessionError(
                    f"{path.name}: dataset {name!r} has shape {a.shape}, expected (N, {width})"
                )
            n = a.shape[0]
            out[name] = a
        if "movement" not in f:
            raise SessionError(f"{path.name}: dataset 'movement' missing (expected a BROAD trial)")
        mv = np.asarray(f["movement"][()]).astype(bool).ravel()
        if mv.shape != (n,):
            raise SessionError(
                f"{path.name}: dataset 'movement' has shape {mv.shape}, expected ({n},)"
            )
        out["movement"] = mv
        rate = f.attrs.get("sampling_rate")
        if rate is None or not np.isfinite(float(rate)) or float(rate) <= 0:
            raise SessionError(
                f"{path.name}: attribute 'sampling_rate' missing or not a positive number"
            )
        out["rate_hz"] = float(rate)
        info = f.attrs.get("info", "")
        out["info"] = info.decode() if isinstance(info, bytes) else str(info)
    if n == 0:
        raise SessionError(f"{path.name}: the trial holds no samples")
    for name in ("imu_gyr", "imu_acc", "imu_mag"):
        bad = ~np.all(np.isfinite(out[name]), axis=1)
        if np.any(bad):
            raise SessionError(
                f"{path.name}: dataset {name!r} sample {int(np.argmax(bad))}: expected finite numbers"
            )
    return out


def import_broad(hdf5_path, out, force: bool = False) -> Path:
    """Convert one BROAD trial to a session folder at ``out``; returns ``out``."""
    d = read_broad(hdf5_path)
    name = Path(hdf5_path).stem
    n = len(d["imu_gyr"])
    rate = d["rate_hz"]
    t_ns = np.round(np.arange(n) * (1e9 / rate)).astype(np.int64)
    rig = Rig(extra={"source": {"format": "broad", "file": Path(hdf5_path).name, "trial": name}})
    sensor = ImuSensor(
        T_BS=np.eye(4),
        rate_hz=rate,
        extra={"comment": f"BROAD trial {name} (torch frame = IMU frame; W = ENU)"},
    )
    nan3 = np.full((n, 3), np.nan)
    with SessionWriter(out, rig=rig, imu_sensor=sensor, force=force) as w:
        w.add_imu(t_ns, d["imu_gyr"], d["imu_acc"])
        w.add_mag(t_ns, d["imu_mag"])
        w.add_truth(t_ns, d["opt_pos"], d["opt_quat"], nan3, nan3, nan3, movement=d["movement"])
    return Path(out)
