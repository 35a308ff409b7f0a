"""The attitude filter on BROAD's eight trials against the optical reference (6D inclination)."""

import h5py
import numpy as np

from weldsense.geometry import quaternion as quat
from weldsense.imu.attitude import estimate_orientation


def inclination_rmse_deg(q_est, q_ref, movement):
    """BROAD's metric: q_err = q_est ⊗ q_ref* (earth frame), 2 acos √(w² + z²), RMSE over movement."""
    e = quat.multiply(q_est, quat.conjugate(q_ref))
    inc = 2.0 * np.arccos(np.clip(np.sqrt(e[:, 0] ** 2 + e[:, 3] ** 2), 0.0, 1.0))
    ok = movement & np.all(np.isfinite(q_ref), axis=1)
    return float(np.rad2deg(np.sqrt(np.mean(inc[ok] ** 2))))


def test_broad_mean_inclination_rmse_below_one_degree(shared_data):
    files = sorted((shared_data / "broad").glob("*.hdf5"))
    assert len(files) == 8
    errs = []
    for p in files:
        with h5py.File(p, "r") as f:
            gyr, acc = f["imu_gyr"][:], f["imu_acc"][:]
            ref, mov = f["opt_quat"][:], f["movement"][:].astype(bool)
            rate = float(f.attrs["sampling_rate"])
        q = estimate_orientation(gyr, acc, rate)
        assert q.shape == (len(gyr), 4) and np.all(np.isfinite(q))
        errs.append(inclination_rmse_deg(q, ref, mov))
    assert max(errs) < 2.0, errs
    assert np.mean(errs) <= 1.0, errs
