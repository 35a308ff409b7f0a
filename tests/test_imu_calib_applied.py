"""`process --imu-calib` applies the `calibrate-imu` result to the raw IMU before fusion."""

import dataclasses

import numpy as np

from weldsense import pipeline
from weldsense.cli import main
from weldsense.imu.calibration import load_imu_calibration
from weldsense.session.reader import load_session


def test_process_applies_the_calibration_written_by_calibrate_imu(sim_session, tmp_path):
    path = sim_session("imu-static", seed=5)
    calib_file = tmp_path / "imu.yaml"
    assert main(["calibrate-imu", str(path), "--out", str(calib_file)]) == 0
    session = load_session(path)
    calib = load_imu_calibration(calib_file)
    cal = pipeline.process(session, sensors=("imu",), imu_calibration=str(calib_file))
    gyr, acc = calib.apply(session.imu.gyr, session.imu.acc)
    corrected = dataclasses.replace(session, imu=dataclasses.replace(session.imu, gyr=gyr, acc=acc))
    ref = pipeline.process(corrected, sensors=("imu",))
    raw = pipeline.process(session, sensors=("imu",))
    cols = ["q_w", "q_x", "q_y", "q_z"]
    assert np.allclose(cal.estimates[cols].to_numpy(), ref.estimates[cols].to_numpy(), atol=1e-12)
    assert not np.allclose(cal.estimates[cols].to_numpy(), raw.estimates[cols].to_numpy(), atol=1e-4)
    ic = cal.summary["imu_calibration"]
    assert ic["applied"] is True and ic["positions"] == calib.info["positions"] and ic["model"] == calib.info["model"]
    assert raw.summary["imu_calibration"] == {"applied": False}

