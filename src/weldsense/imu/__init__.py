"""IMU: sensor model and calibration (I3-I5), attitude filter, RLS and the switching predictor (I6, I7)."""
