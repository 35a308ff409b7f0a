"""IMU: sensor model and calibration (I3-I5), attitude filter, RLS and the switching predictor (I6, I7).

* ``attitude``     — AttitudeFilter / AttitudeSettings / estimate_orientation (q_WS, Z up)
* ``calibration``  — ImuCalibration, rest detection, static gyro bias, multi-position
  accelerometer calibration, gyro scale from known rotations, load_imu_calibration
* ``sensor_model`` — ImuNoise and SensorModel (the error model the estimators use)
* ``rls``          — RLS, ARPredictor, SwitchingPredictor (= SwitchingRLS), filter_signal
"""
