"""Names, headers and YAML shapes of the session folder (DESIGN.md §4), shared by reader and writer.

The headers are EuRoC's (comma separated, no space after the comma when we write;
the reader accepts both).  Matrices in YAML use the ASL/Kalibr shape
``{rows: 4, cols: 4, data: [16 numbers, row major]}``.
"""

from __future__ import annotations

import numpy as np

IMU_DIR = "mav0/imu0"
MAG_DIR = "mav0/mag0"
CAM_DIR = "mav0/cam0"
TRUTH_DIR = "mav0/state_groundtruth_estimate0"

IMU_CSV = f"{IMU_DIR}/data.csv"
IMU_YAML = f"{IMU_DIR}/sensor.yaml"
MAG_CSV = f"{MAG_DIR}/data.csv"
CAM_CSV = f"{CAM_DIR}/data.csv"
CAM_YAML = f"{CAM_DIR}/sensor.yaml"
CAM_FRAMES = f"{CAM_DIR}/data"
TRUTH_CSV = f"{TRUTH_DIR}/data.csv"
MOVEMENT_CSV = f"{TRUTH_DIR}/movement.csv"
WELD_YAML = "weld.yaml"
VIDEO_NAMES = ("video.mkv", "video.avi", "video.mp4")
VIDEO_YAML = f"{CAM_DIR}/video.yaml"  # extension: how our writer encoded the video

IMU_HEADER = [
    "#timestamp [ns]",
    "w_RS_S_x [rad s^-1]",
    "w_RS_S_y [rad s^-1]",
    "w_RS_S_z [rad s^-1]",
    "a_RS_S_x [m s^-2]",
    "a_RS_S_y [m s^-2]",
    "a_RS_S_z [m s^-2]",
]
MAG_HEADER = ["#timestamp [ns]", "m_x [uT]", "m_y [uT]", "m_z [uT]"]
CAM_HEADER = ["#timestamp [ns]", "filename"]
TRUTH_HEADER = [
    "#timestamp",
    "p_RS_R_x [m]",
    "p_RS_R_y [m]",
    "p_RS_R_z [m]",
    "q_RS_w []",
    "q_RS_x []",
    "q_RS_y []",
    "q_RS_z []",
    "v_RS_R_x [m s^-1]",
    "v_RS_R_y [m s^-1]",
    "v_RS_R_z [m s^-1]",
    "b_w_RS_S_x [rad s^-1]",
    "b_w_RS_S_y [rad s^-1]",
    "b_w_RS_S_z [rad s^-1]",
    "b_a_RS_S_x [m s^-2]",
    "b_a_RS_S_y [m s^-2]",
    "b_a_RS_S_z [m s^-2]",
]
MOVEMENT_HEADER = ["#timestamp [ns]", "movement"]


def matrix_to_yaml(T) -> dict:
    """4x4 (or any 2-D) array -> {rows, cols, data}; floats as Python floats (repr round-trips)."""
    A = np.asarray(T, dtype=float)
    return {"rows": int(A.shape[0]), "cols": int(A.shape[1]), "data": [float(x) for x in A.ravel()]}


def floats(values) -> list[float]:
    return [float(x) for x in np.asarray(values, dtype=float).ravel()]
