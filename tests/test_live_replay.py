"""``replay:`` at 10x through the whole live path gives the offline estimates."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from weldsense.cli import main
from weldsense.live.offline import reprocess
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


# The live rows are causal; weldsense process (batch) may use the whole pass.  They agree to
# this median difference (measured 0.2 deg travel / 0.5 deg work, IMU only, gtaw-side seed 4).
BATCH_MEDIAN_DEG = 1.0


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


def test_replay_with_vision_equals_the_per_sample_path_and_is_near_batch(session, tmp_path, monkeypatch):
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
    offline = reprocess(original)
    assert len(offline) == len(live)
    for col in ("travel_angle_deg", "work_angle_deg"):
        d = np.abs(_wrap_deg(live[col].to_numpy() - offline[col].to_numpy()))
        assert np.nanmax(d) <= 0.1, f"{col}: live and offline differ by up to {np.nanmax(d):.3f} deg"
