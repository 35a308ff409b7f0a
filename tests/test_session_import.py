"""Importers (BROAD HDF5, x-io CSV) and the ``weldsense import`` command."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from weldsense.cli import main
from weldsense.errors import SessionError
from weldsense.session import load_session
from weldsense.session.importers import import_broad, import_xio

TRIAL = "broad/02_undisturbed_slow_rotation_B.hdf5"


def test_broad_import_keeps_every_sample_and_the_reference(shared_data, tmp_path):
    src = shared_data / TRIAL
    out = import_broad(src, tmp_path / "b02")
    s = load_session(out)
    with h5py.File(src, "r") as f:
        n = f["imu_gyr"].shape[0]
        rate = float(f.attrs["sampling_rate"])
        gyr, acc, mag = f["imu_gyr"][()], f["imu_acc"][()], f["imu_mag"][()]
        quat, pos, movement = f["opt_quat"][()], f["opt_pos"][()], f["movement"][()]
    assert len(s.imu.t) == n and len(s.truth.t) == n and len(s.imu.mag) == n
    assert s.imu.rate_hz == pytest.approx(285.714, abs=1e-3) and s.imu_sensor.rate_hz == rate
    assert (
        np.array_equal(s.imu.gyr, gyr)
        and np.array_equal(s.imu.acc, acc)
        and np.array_equal(s.imu.mag, mag)
    )
    assert np.array_equal(s.truth.q, quat, equal_nan=True)  # NaN during optical dropouts, kept
    assert np.isnan(s.truth.q).any(axis=1).sum() == np.isnan(quat).any(axis=1).sum() > 0
    assert np.array_equal(s.truth.p, pos, equal_nan=True)
    assert np.isnan(s.truth.v).all() and np.isnan(s.truth.b_w).all() and np.isnan(s.truth.b_a).all()
    assert np.array_equal(s.truth.movement, movement.astype(bool))
    assert np.array_equal(s.imu_sensor.T_BS, np.eye(4))
    assert s.rig.extra["source"]["format"] == "broad"
    assert np.array_equal(s.imu.t_ns, np.arange(n) * 3_500_000)  # 1 / 285.714 Hz = 3.5 ms exactly


def test_broad_bad_inputs(tmp_path):
    with pytest.raises(SessionError, match="BROAD file not found"):
        import_broad(tmp_path / "none.hdf5", tmp_path / "o")
    (tmp_path / "text.hdf5").write_text("not hdf5")
    with pytest.raises(SessionError, match="not a readable HDF5 file"):
        import_broad(tmp_path / "text.hdf5", tmp_path / "o")
    with h5py.File(tmp_path / "partial.hdf5", "w") as f:
        f["imu_gyr"] = np.zeros((5, 3))
    with pytest.raises(SessionError, match=r"partial.hdf5: dataset 'imu_acc' missing"):
        import_broad(tmp_path / "partial.hdf5", tmp_path / "o")


def _xio_csv(path, rng, n=50, order=None, units=None, mag=True):
    units = {"t": "s", "g": "deg/s", "a": "g", "m": "uT", **(units or {})}
    t = 12.5 + np.arange(n) * 0.0025
    g = rng.normal(size=(n, 3)) * 50
    a = rng.normal(size=(n, 3))
    m = rng.normal(size=(n, 3)) * 40
    if units["t"] == "us":  # x-IMU3 style: integer microseconds
        t = 12_500_000 + np.arange(n) * 2500
        cols = {f"Time ({units['t']})": [str(x) for x in t.tolist()]}
    else:
        cols = {f"Time ({units['t']})": [f"{x:.4f}" for x in t]}
    for i, ax in enumerate("XYZ"):
        cols[f"Gyroscope {ax} ({units['g']})"] = [repr(x) for x in g[:, i].tolist()]
    for i, ax in enumerate("XYZ"):
        cols[f"Accelerometer {ax} ({units['a']})"] = [repr(x) for x in a[:, i].tolist()]
    if mag:
        for i, ax in enumerate("XYZ"):
            cols[f"Magnetometer {ax} ({units['m']})"] = [repr(x) for x in m[:, i].tolist()]
    cols["Barometer (hPa)"] = ["1013.25"] * n
    names = order(list(cols)) if order else list(cols)
    lines = [",".join(names)] + [",".join(cols[c][i] for c in names) for i in range(n)]
    path.write_text("\n".join(lines) + "\n")
    return t, g, a, m


def test_xio_import_converts_to_si(tmp_path):
    rng = np.random.default_rng(5)
    t, g, a, m = _xio_csv(tmp_path / "sensors.csv", rng)
    s = load_session(import_xio(tmp_path / "sensors.csv", tmp_path / "x"))
    assert np.array_equal(s.imu.t_ns, np.round(t * 1e9).astype(np.int64))
    assert np.allclose(s.imu.gyr, np.deg2rad(g), rtol=1e-15, atol=0)
    assert np.allclose(s.imu.acc, a * 9.80665, rtol=1e-15, atol=0)
    assert np.array_equal(s.imu.mag, m) and s.imu.rate_hz == pytest.approx(400.0)


def test_xio_liberal_about_order_units_and_missing_magnetometer(tmp_path):
    rng = np.random.default_rng(6)
    t, g, a, _ = _xio_csv(
        tmp_path / "inertial.csv",
        rng,
        order=lambda names: names[::-1],
        units={"t": "us", "g": "°/s", "a": "m/s^2"},
        mag=False,
    )
    s = load_session(import_xio(tmp_path / "inertial.csv", tmp_path / "x"))
    assert s.imu.mag is None
    assert np.allclose(s.imu.gyr, np.deg2rad(g), rtol=1e-15, atol=0)
    assert np.array_equal(s.imu.acc, a)  # already m/s²
    assert np.array_equal(s.imu.t_ns, t * 1000)  # integer 'us' stamps -> ns, exactly


def test_xio_bad_inputs(tmp_path):
    rng = np.random.default_rng(7)
    p = tmp_path / "bad.csv"
    _xio_csv(p, rng, units={"g": "furlongs"})
    with pytest.raises(
        SessionError, match=r"bad.csv: column 'Gyroscope X \(furlongs\)': unknown unit 'furlongs'"
    ):
        import_xio(p, tmp_path / "o")
    p.write_text("Time (s),Gyroscope X (deg/s),Gyroscope Y (deg/s)\n0,1,2\n")
    with pytest.raises(SessionError, match="gyr needs X, Y and Z columns"):
        import_xio(p, tmp_path / "o")
    _xio_csv(p, rng)
    lines = p.read_text().splitlines()
    lines[7] = lines[7].replace(lines[7].split(",")[2], "oops", 1)
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(
        SessionError,
        match=r"bad.csv line 8: column 'Gyroscope Y \(deg/s\)': expected a finite number, got 'oops'",
    ):
        import_xio(p, tmp_path / "o")
    _xio_csv(p, rng)
    lines = p.read_text().splitlines()
    lines[5] = lines[4]
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(
        SessionError, match=r"bad.csv line 6: time .* is not after the previous row's"
    ):
        import_xio(p, tmp_path / "o")


def test_cli_import(shared_data, tmp_path, capsys):
    assert main(["import", "broad", str(shared_data / TRIAL), "--out", str(tmp_path / "b")]) == 0
    assert "53240 IMU samples" in capsys.readouterr().out
    # the output exists now: refused without --force, one line on stderr, exit 2
    assert main(["import", "broad", str(shared_data / TRIAL), "--out", str(tmp_path / "b")]) == 2
    err = capsys.readouterr().err
    assert (
        err.count("\n") == 1 and "not empty" in err and err.startswith("weldsense import: error:")
    )
    assert (
        main(["import", "broad", str(shared_data / TRIAL), "--out", str(tmp_path / "b"), "--force"])
        == 0
    )
    capsys.readouterr()
    assert main(["import", "vicon", "x.c3d", "--out", str(tmp_path / "v")]) == 2
    err = capsys.readouterr().err
    assert err == "weldsense import: error: unknown format 'vicon' (expected one of broad, xio)\n"
    rng = np.random.default_rng(8)
    _xio_csv(tmp_path / "s.csv", rng)
    assert main(["import", "xio", str(tmp_path / "s.csv"), "--out", str(tmp_path / "x")]) == 0
    capsys.readouterr()
    assert main(["import", "xio", str(tmp_path / "missing.csv"), "--out", str(tmp_path / "y")]) == 2
    assert "x-io CSV file not found" in capsys.readouterr().err


def test_cli_import_help_has_an_example(capsys):
    with pytest.raises(SystemExit) as info:
        main(["import", "--help"])
    assert info.value.code == 0
    out = capsys.readouterr().out
    assert "example:" in out and "weldsense import broad" in out
