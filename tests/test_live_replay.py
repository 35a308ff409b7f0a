"""``replay:`` at 10x through the whole live path gives the offline estimates."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from weldsense.cli import main
from weldsense.fusion import FusionSettings
from weldsense.live.offline import reprocess
from weldsense.pipeline import process
from weldsense.session.reader import load_session


def _wrap_deg(d):
    return (np.asarray(d) + 180.0) % 360.0 - 180.0


@pytest.fixture
def session(sim_session):
    return sim_session("gtaw-side", seed=4, duration_s=12.0)


def _run(session, out, monkeypatch, tmp_path, *extra):
    monkeypatch.setenv("WELDSENSE_HISTORY", str(tmp_path / "history.db"))
    code = main(["live", "--source", f"replay:{session}?speed=10", "--port", "0", "--record", str(out),
                 "--exit-when-done", *extra])
    assert code == 0
    (pass_dir,) = list(out.iterdir())
    return pass_dir


# IMU only, live and batch run the same filter on the same samples: equal rows, up to the
# 6 significant digits of the batch's estimates.csv (measured median 3e-5 deg)
BATCH_MEDIAN_DEG = 1e-3


def test_replay_imu_only_equals_the_per_sample_path_and_is_near_batch(session, tmp_path, monkeypatch):
    pass_dir = _run(session, tmp_path / "rec", monkeypatch, tmp_path, "--sensors", "imu")
    live = pd.read_csv(pass_dir / "live_estimates.csv")
    batch = pd.read_csv(pass_dir / "report" / "estimates.csv")
    original = load_session(session)
    assert len(live) == len(batch) == len(original.imu.t)
    np.testing.assert_array_equal(live["t_ns"].to_numpy(), original.imu.t_ns)
    offline = reprocess(original, vision=False)
    for col in ("travel_angle_deg", "work_angle_deg"):
        d = np.abs(_wrap_deg(live[col].to_numpy() - offline[col].to_numpy()))
        assert np.nanmax(d) <= 0.1, f"{col}: live and offline differ by up to {np.nanmax(d):.3f} deg"
        d = np.abs(_wrap_deg(live[col] - batch[col]))
        assert np.nanmedian(d) <= BATCH_MEDIAN_DEG, f"{col}: live and batch differ by {np.nanmedian(d):.3f} deg (median)"


@pytest.mark.parametrize("seed", [4, 5])
def test_replay_with_vision_equals_the_per_sample_path_and_is_near_batch(sim_session, seed, tmp_path, monkeypatch):
    session = sim_session("gtaw-side", seed=seed, duration_s=12.0)
    pass_dir = _run(session, tmp_path / "rec", monkeypatch, tmp_path, "--no-process")
    live = pd.read_csv(pass_dir / "live_estimates.csv")
    recorded = load_session(pass_dir)
    original = load_session(session)
    # the recording is the original, sample for sample and pixel for pixel
    np.testing.assert_array_equal(recorded.imu.t_ns, original.imu.t_ns)
    np.testing.assert_array_equal(recorded.imu.gyr, original.imu.gyr)
    np.testing.assert_array_equal(recorded.frame_t_ns, original.frame_t_ns)
    for (_, a), (_, b) in zip(recorded.frames(0, 40), original.frames(0, 40), strict=True):
        np.testing.assert_array_equal(a, b)
    assert not (pass_dir / "live_frames_skipped.csv").exists()  # a replay tracks every frame
    # frames were tracked on their own thread while the IMU went on: the recorded (settled)
    # rows are still exactly those of the per-sample path run offline
    offline = reprocess(original)
    assert len(offline) == len(live) == len(original.imu.t)
    np.testing.assert_array_equal(live["t_ns"].to_numpy(), original.imu.t_ns)
    for col in ("travel_angle_deg", "work_angle_deg", "tip_x_mm"):
        np.testing.assert_allclose(live[col].to_numpy(), offline[col].to_numpy(), atol=1e-9, rtol=0, err_msg=col)
    # and near the causal batch: the difference is the causal time offset (see
    # test_live_processor; the batch's orientation smoother is off, live cannot look ahead)
    batch = process(original, settings=FusionSettings(smooth_orientation=0)).estimates
    late = (live["t_ns"] - live["t_ns"].iloc[0]).to_numpy() > 5e9
    for col in ("travel_angle_deg", "work_angle_deg"):
        d = np.abs(_wrap_deg(live[col].to_numpy() - batch[col].to_numpy()))
        assert np.nanmedian(d) <= 0.3, f"{col}: live and batch differ by {np.nanmedian(d):.3f} deg (median)"
        assert np.nanpercentile(d[late], 99) <= 2.5, f"{col}: p99 {np.nanpercentile(d[late], 99):.3f} deg after 5 s"


def test_replay_with_an_imu_calibration_feeds_the_estimator_calibrated_samples(session, tmp_path, monkeypatch, capsys,
                                                                               caplog):
    """``live --imu-calib``: the estimator gets ω = G (ω_meas − b_w), a = C (a_meas − b_a) (the
    rows equal the per-sample path fed the calibrated samples), the pass records the samples
    as they came plus a copy of the calibration, and its report is processed with it."""
    from weldsense.imu.calibration import load_imu_calibration
    from weldsense.sim import imu_unit_of, simulate

    static = simulate("imu-static", seed=4, out=tmp_path / "static", imu_unit=imu_unit_of(session))
    calib_file = tmp_path / "imu.yaml"
    assert main(["calibrate-imu", str(static), "--out", str(calib_file), "--gravity", "9.81"]) == 0
    pass_dir = _run(session, tmp_path / "rec", monkeypatch, tmp_path, "--sensors", "imu", "--imu-calib", str(calib_file))
    original = load_session(session)
    recorded = load_session(pass_dir)
    np.testing.assert_array_equal(recorded.imu.acc, original.imu.acc)  # raw, as they came
    copy = load_imu_calibration(pass_dir / "imu_calibration.yaml")
    np.testing.assert_array_equal(copy.acc_matrix, load_imu_calibration(calib_file).acc_matrix)
    live = pd.read_csv(pass_dir / "live_estimates.csv")
    cal = reprocess(original, vision=False, imu_calibration=calib_file)
    raw = reprocess(original, vision=False)
    for col in ("travel_angle_deg", "work_angle_deg"):
        d = np.abs(_wrap_deg(live[col].to_numpy() - cal[col].to_numpy()))
        assert np.nanmax(d) <= 1e-6, f"{col}: live and the calibrated per-sample path differ by {np.nanmax(d):.2e} deg"
    assert np.nanmax(np.abs(_wrap_deg(cal["work_angle_deg"] - raw["work_angle_deg"]))) > 0.01  # it did something
    summary = __import__("json").loads((pass_dir / "report" / "summary.json").read_text())
    assert summary.get("imu_calibration", {}).get("applied") is True
    # processing the pass again without it is allowed, and warned about
    import logging

    with caplog.at_level(logging.WARNING):
        assert main(["process", str(pass_dir), "--out", str(tmp_path / "again"), "--sensors", "imu", "--no-history"]) == 0
    assert "imu_calibration.yaml" in caplog.text and "--imu-calib" in caplog.text
    # a bad calibration file: exit 2 naming it, before any source is opened
    bad = tmp_path / "bad.yaml"
    bad.write_text("acc_bias_m_s2: [1, 2]\n")
    capsys.readouterr()
    assert main(["live", "--source", f"replay:{session}", "--port", "0", "--imu-calib", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bad.yaml" in err[0]
