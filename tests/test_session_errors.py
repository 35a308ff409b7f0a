"""Bad session folders: one SessionError naming the file, the line or key, and what was expected."""

from __future__ import annotations

import logging
import re

import cv2
import numpy as np
import pytest

from weldsense.errors import SessionError
from weldsense.geometry.camera import CameraModel
from weldsense.session import MarkerSpec, Rig, SessionWriter, load_session

IMU = "mav0/imu0/data.csv"
HEADER = "#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]\n"


def _rows(n=60, t0=1_000_000_000):
    rng = np.random.default_rng(3)
    return [
        f"{t0 + i * 1_000_000},{','.join(repr(x) for x in rng.normal(size=6).tolist())}\n"
        for i in range(n)
    ]


def _session(tmp_path, rows=None, frames=0, mode="png"):
    root = tmp_path / "s"
    if root.exists():  # a second call in the same test: only replace the IMU rows
        (root / IMU).write_text(HEADER + "".join(rows))
        return root
    cam = CameraModel.from_intrinsics(400.0, 401.0, 32.0, 24.0, width=64, height=48)
    with SessionWriter(
        root, rig=Rig(marker=MarkerSpec(), vision_mode="marker"), camera=cam, frames=mode
    ) as w:
        w.add_imu(1_000_000_000, [0.0, 0.0, 0.0], [0.0, 0.0, 9.81])
        for i in range(frames):
            w.add_frame(1_000_000_000 + i * 33_000_000, np.full((48, 64), 10 * i, np.uint8))
    if rows is not None:
        (root / IMU).write_text(HEADER + "".join(rows))
    return root


def _error(root) -> str:
    with pytest.raises(SessionError) as info:
        load_session(root)
    msg = str(info.value)
    assert "\n" not in msg  # one line, for the CLI
    return msg


def test_missing_folder_and_missing_imu(tmp_path):
    assert "session folder not found" in _error(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    msg = _error(tmp_path / "empty")
    assert msg.startswith("mav0/imu0/data.csv: missing")


def test_non_numeric_field_names_file_line_and_value(tmp_path):
    rows = _rows()
    rows[49] = rows[49].split(",", 1)[0] + ",not,1,2,3,4,5\n"  # data row 50 is line 51
    assert (
        _error(_session(tmp_path, rows))
        == "mav0/imu0/data.csv line 51: expected 7 numbers, got 'not'"
    )


@pytest.mark.parametrize(
    ("row", "expected"),
    [
        ("1099000000,1,2,3,4,5\n", "line 101: expected 7 numbers, got 6 values"),
        ("1099000000,1,2,3,4,5,6,7\n", "line 101: expected 7 numbers, got 8 values"),
        ("1099000000,1,2,nan,4,5,6\n", "line 101: expected finite numbers, got 'nan'"),
        ("1099000000,1,2,3,inf,5,6\n", "line 101: expected finite numbers, got 'inf'"),
        ("1099000000,1,2,3,4,5,\n", "line 101: expected 7 numbers, got ''"),
        (
            "1099000000.5,1,2,3,4,5,6\n",
            "line 101: expected an integer timestamp in ns, got '1099000000.5'",
        ),
        ("later,1,2,3,4,5,6\n", "line 101: expected 7 numbers, got 'later'"),
        (
            "1097000000,1,2,3,4,5,6\n",
            "line 101: earlier timestamp 1097000000 (line 100 has 1098000000)",
        ),
    ],
)
def test_bad_row_in_the_middle(tmp_path, row, expected):
    rows = _rows(200)
    rows[99] = row
    rows[100:] = [r.replace(",", ",", 1) for r in rows[100:]]
    msg = _error(_session(tmp_path, rows))
    assert msg.startswith("mav0/imu0/data.csv ")
    assert expected in msg


def test_duplicate_and_decreasing_timestamps(tmp_path):
    rows = _rows(30)
    rows[10] = rows[9]
    msg = _error(_session(tmp_path, rows))
    assert re.match(
        r"mav0/imu0/data.csv line 12: duplicate timestamp \d+ \(line 11 has \d+\)", msg
    ), msg
    rows = _rows(30)
    rows[20], rows[21] = rows[21], rows[20]
    msg = _error(_session(tmp_path, rows))
    assert (
        msg.startswith("mav0/imu0/data.csv line 23: earlier timestamp")
        and "strictly increasing" in msg
    )


def test_empty_file_header_only_and_wrong_header(tmp_path):
    root = _session(tmp_path, [])
    (root / IMU).write_text("")
    assert _error(root).startswith("mav0/imu0/data.csv: empty file")
    (root / IMU).write_text(HEADER)
    assert _error(root).startswith("mav0/imu0/data.csv: no data rows")
    (root / IMU).write_text("#timestamp,wx,wy,wz\n1,2,3,4\n")
    assert _error(root).startswith("mav0/imu0/data.csv line 1: header has 4 columns, expected 7")


def test_truncated_last_line_is_dropped_with_a_warning(tmp_path, caplog):
    rows = _rows(40)
    root = _session(tmp_path, rows)
    with open(root / IMU, "a") as f:
        f.write("1040000000,0.12,0.3")  # the writer died mid-line: no line end, too few fields
    with caplog.at_level(logging.WARNING):
        s = load_session(root)
    assert len(s.imu.t) == 40 and "incomplete last line" in caplog.text
    # the same defect anywhere but the last line is an error
    (root / IMU).write_text(
        HEADER + "".join(rows[:20]) + "1040000000,0.12,0.3\n" + "".join(rows[20:])
    )
    assert "line 22: expected 7 numbers, got 3 values" in _error(root)
    # a last line that is bad but complete (it has its line end) is an error too
    (root / IMU).write_text(HEADER + "".join(rows) + "1040000000,0.12,0.3\n")
    assert "line 42: expected 7 numbers" in _error(root)
    # a complete last row without a line end is kept
    (root / IMU).write_text(
        HEADER + "".join(rows) + rows[0].replace("1000000000", "1050000000").rstrip("\n")
    )
    assert len(load_session(root).imu.t) == 41


def test_truth_allows_nan_but_not_inf_or_a_bad_quaternion(tmp_path):
    root = _session(tmp_path, _rows(5))
    truth = root / "mav0/state_groundtruth_estimate0/data.csv"
    truth.parent.mkdir(parents=True)
    head = "#timestamp" + ",x" * 16 + "\n"
    truth.write_text(
        head + "1000000000" + ",nan" * 16 + "\n" + "1001000000,0,0,0,1,0,0,0" + ",0" * 9 + "\n"
    )
    s = load_session(root)
    assert np.isnan(s.truth.q[0]).all() and s.truth.q[1, 0] == 1.0
    truth.write_text(head + "1000000000,0,0,0,1,0,0,0,inf" + ",0" * 8 + "\n")
    assert (
        _error(root)
        == "mav0/state_groundtruth_estimate0/data.csv line 2: expected numbers or nan, got 'inf'"
    )
    truth.write_text(head + "1000000000,0,0,0,2,0,0,0" + ",0" * 9 + "\n")
    assert "expected a unit quaternion" in _error(root)
    truth.write_text(head + "1000000000,0,0,0,1,0,0,0" + ",0" * 8 + "\n")
    assert "line 2: expected 17 numbers" in _error(root)


def test_mag_file_is_validated(tmp_path):
    root = _session(tmp_path, _rows(5))
    (root / "mav0/mag0").mkdir(parents=True)
    (root / "mav0/mag0/data.csv").write_text(
        "#timestamp [ns],m_x [uT],m_y [uT],m_z [uT]\n1,2,3,4\n2,5,x,7\n"
    )
    assert _error(root).startswith(
        "mav0/mag0/data.csv line 3: expected 4 numbers (timestamp, m_x, m_y, m_z), got 'x'"
    )


@pytest.mark.parametrize(
    ("rel", "text", "expected"),
    [
        ("weld.yaml", "process: [GTAW\n", "weld.yaml line 1: invalid YAML"),
        ("weld.yaml", "- just\n- a list\n", "weld.yaml: expected a mapping"),
        (
            "weld.yaml",
            "process: TIG\n",
            "weld.yaml: process: expected one of GTAW, GMAW, SMAW, got 'TIG'",
        ),
        (
            "weld.yaml",
            "torch: {length_m: long}\n",
            "weld.yaml: torch.length_m: expected a positive number, got 'long'",
        ),
        (
            "weld.yaml",
            "torch: {electrode: {radius_m: -0.001}}\n",
            "weld.yaml: torch.electrode.radius_m: expected a positive number, got -0.001",
        ),
        (
            "weld.yaml",
            "torch: {electrode: {point_m: -1}}\n",
            "weld.yaml: torch.electrode.point_m: expected a number >= 0 (0 = blunt), got -1",
        ),
        (
            "weld.yaml",
            "torch: {body_end_to_tip_m: 0}\n",
            "weld.yaml: torch.body_end_to_tip_m: expected a positive number, got 0",
        ),
        (
            "weld.yaml",
            "torch: {length_m: 0.2, body_end_to_tip_m: 0.25}\n",
            "weld.yaml: torch.body_end_to_tip_m: expected less than torch.length_m (0.2 m), got 0.25",
        ),
        (
            "weld.yaml",
            "torch: {radius_m: -0.01}\n",
            "weld.yaml: torch.radius_m: expected a positive number",
        ),
        (
            "weld.yaml",
            "vision: {mode: laser}\n",
            "weld.yaml: vision.mode: expected one of silhouette, marker",
        ),
        (
            "weld.yaml",
            "vision: {mode: marker, marker: {id: seven}}\n",
            "weld.yaml: vision.marker.id: expected an integer",
        ),
        (
            "weld.yaml",
            "vision: {marker: {T_TM: {rows: 4, cols: 4, data: [1, 2, 3]}}}\n",
            "weld.yaml: vision.marker.T_TM: expected a 4x4 matrix",
        ),
        ("weld.yaml", "torch: 0.2\n", "weld.yaml: torch: expected a mapping"),
        (
            "mav0/imu0/sensor.yaml",
            "%YAML:1.0\nrate_hz: fast\n",
            "mav0/imu0/sensor.yaml: rate_hz: expected a positive number, got 'fast'",
        ),
        (
            "mav0/imu0/sensor.yaml",
            "sensor_type: camera\n",
            "mav0/imu0/sensor.yaml: sensor_type: expected 'imu'",
        ),
        (
            "mav0/imu0/sensor.yaml",
            "T_BS: {rows: 4, cols: 4, data: [2,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1]}\n",
            "mav0/imu0/sensor.yaml: T_BS: expected a rigid transform",
        ),
        (
            "mav0/imu0/sensor.yaml",
            "gyroscope_noise_density: true\n",
            "mav0/imu0/sensor.yaml: gyroscope_noise_density: expected a number, got True",
        ),
        (
            "mav0/imu0/sensor.yaml",
            "rate_hz: 200\n  bad: indent\n",
            "mav0/imu0/sensor.yaml line 2: invalid YAML",
        ),
        (
            "mav0/cam0/sensor.yaml",
            "resolution: [64, 48]\ncamera_model: pinhole\n",
            "mav0/cam0/sensor.yaml: intrinsics: missing",
        ),
        (
            "mav0/cam0/sensor.yaml",
            "resolution: [64, 48]\nintrinsics: [1, 2, 3]\n",
            "mav0/cam0/sensor.yaml: intrinsics: expected a list of 4 numbers, got [1, 2, 3]",
        ),
        (
            "mav0/cam0/sensor.yaml",
            "resolution: [64, 48]\nintrinsics: [400, 400, 32, 24]\ncamera_model: omni\n",
            "mav0/cam0/sensor.yaml: camera_model: expected one of pinhole, got 'omni'",
        ),
        (
            "mav0/cam0/sensor.yaml",
            "resolution: [64, 48]\nintrinsics: [400, 400, 32, 24]\ndistortion_model: equidistant\n",
            "mav0/cam0/sensor.yaml: distortion_model: expected one of radial-tangential",
        ),
        (
            "mav0/cam0/sensor.yaml",
            "resolution: [64, 48]\nintrinsics: [400, 400, 32, 24]\ndistortion_coefficients: [0.1, 0.2, 0.3]\n",
            "mav0/cam0/sensor.yaml: distortion_coefficients: expected a list of 0 or 4 or 5 numbers",
        ),
        (
            "mav0/cam0/sensor.yaml",
            "resolution: [64.5, 48]\nintrinsics: [400, 400, 32, 24]\n",
            "mav0/cam0/sensor.yaml: resolution: expected [width, height] as two positive integers",
        ),
    ],
)
def test_bad_yaml_names_file_and_key(tmp_path, rel, text, expected):
    root = _session(tmp_path, _rows(5))
    (root / rel).write_text(text)
    msg = _error(root)
    assert msg.startswith(expected), msg


def test_yaml_accepts_euroc_directive_and_reports_true_line_numbers(tmp_path):
    root = _session(tmp_path, _rows(5))
    (root / "mav0/imu0/sensor.yaml").write_text("%YAML:1.0\n---\nrate_hz: 1000\n")
    assert load_session(root).imu_sensor.rate_hz == 1000.0
    (root / "mav0/imu0/sensor.yaml").write_text("%YAML:1.0\n---\nrate_hz: 1000\nT_BS: {rows: 4\n")
    assert _error(root).startswith("mav0/imu0/sensor.yaml line 4: invalid YAML")


def test_listed_frame_missing_or_corrupt(tmp_path):
    root = _session(tmp_path, frames=3)
    name = (root / "mav0/cam0/data.csv").read_text().splitlines()[2].split(",")[1]
    (root / "mav0/cam0/data" / name).unlink()
    assert _error(root) == f"mav0/cam0/data.csv line 3: frame file mav0/cam0/data/{name} is missing"
    (root / "mav0/cam0/data" / name).write_bytes(b"\x89PNG not really")
    s = load_session(root)  # decoding is lazy: the bad frame is named when it is reached
    frames = s.frames()
    next(frames)
    with pytest.raises(
        SessionError,
        match=rf"mav0/cam0/data/{name} \(listed in mav0/cam0/data.csv line 3\): cannot be decoded",
    ):
        next(frames)


def test_frame_list_validated(tmp_path):
    root = _session(tmp_path, frames=2)
    (root / "mav0/cam0/data.csv").write_text("#timestamp [ns],filename\n5,a.png\n5,b.png\n")
    assert "mav0/cam0/data.csv line 3: duplicate timestamp" in _error(root)
    (root / "mav0/cam0/data.csv").write_text("#timestamp [ns],filename\n5\n")
    assert "mav0/cam0/data.csv line 2: expected 2 values" in _error(root)


def test_corrupt_or_short_video(tmp_path):
    root = _session(tmp_path, frames=4, mode="video")
    assert len(list(load_session(root).frames())) == 4
    csv = root / "mav0/cam0/data.csv"
    lines = csv.read_text()
    # more frames listed than the video holds: caught at load
    csv.write_text(lines + "2000000000,9\n")
    assert (
        _error(root)
        == "mav0/cam0/video.mkv: holds 4 frames, but mav0/cam0/data.csv line 6 lists frame index 9"
    )
    csv.write_text(lines)
    # a video that cannot be opened
    (root / "mav0/cam0/video.mkv").write_bytes(b"\x00" * 1000)
    assert _error(root).startswith("mav0/cam0/video.mkv: cannot open the video")


def test_video_frame_that_fails_to_decode_is_named_at_iteration(tmp_path):
    root = _session(tmp_path, frames=4, mode="video")
    s = load_session(root)
    s._frame_reader.idx = np.array([0, 1, 2, 7])  # as if the file lost its tail after loading
    it = s.frames()
    assert len([next(it) for _ in range(3)]) == 3
    with pytest.raises(
        SessionError, match=r"mav0/cam0/video.mkv: frame 7 \(listed in mav0/cam0/data.csv line 5\)"
    ):
        next(it)


def test_writer_refuses_what_the_reader_would_reject(tmp_path):
    root = _session(tmp_path)
    with pytest.raises(SessionError, match="not empty"):
        SessionWriter(root, rig=Rig())
    w = SessionWriter(tmp_path / "w", rig=Rig())
    w.add_imu(10, [0, 0, 0], [0, 0, 0])
    with pytest.raises(SessionError, match="not after the previous one"):
        w.add_imu(10, [0, 0, 0], [0, 0, 0])
    with pytest.raises(SessionError, match="finite"):
        w.add_imu(20, [np.nan, 0, 0], [0, 0, 0])
    with pytest.raises(SessionError, match=r"expected shape \(2, 3\)"):
        w.add_imu([30, 40], np.zeros((2, 2)), np.zeros((2, 3)))
    with pytest.raises(SessionError, match="uint8"):
        w.add_frame(50, np.zeros((4, 4), np.float32))
    w.close()
    assert len(load_session(tmp_path / "w").imu.t) == 1
    assert cv2 is not None


def test_line_numbers_count_blank_lines(tmp_path):
    root = _session(tmp_path, frames=2)
    names = [ln.split(",")[1] for ln in (root / "mav0/cam0/data.csv").read_text().splitlines()[1:]]
    (root / "mav0/cam0/data.csv").write_text(
        f"#timestamp [ns],filename\n\n1000000000,{names[0]}\n\n\n1033000000,gone.png\n"
    )
    assert (
        _error(root) == "mav0/cam0/data.csv line 6: frame file mav0/cam0/data/gone.png is missing"
    )
    rows = _rows(10)
    rows[3] = "\n"
    rows[6] = rows[6].replace(",", ",x", 1)
    assert "mav0/imu0/data.csv line 8: expected 7 numbers, got 'x" in _error(
        _session(tmp_path, rows)
    )


def test_header_only_frame_list_means_no_frames(tmp_path):
    root = _session(tmp_path, frames=1)
    (root / "mav0/cam0/data.csv").write_text("#timestamp [ns],filename\n")
    s = load_session(root)
    assert s.n_frames == 0 and list(s.frames()) == [] and s.camera is not None
    (root / "mav0/cam0/data.csv").write_text("")
    assert _error(root).startswith("mav0/cam0/data.csv: empty file")
