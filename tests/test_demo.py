"""`weldsense demo` end to end: the outputs of DESIGN.md §5, re-runnable, never clobbering."""

import json

import pandas as pd

from weldsense.cli import main

COLUMNS = (
    "t_ns,q_w,q_x,q_y,q_z,tip_x_mm,tip_y_mm,tip_z_mm,work_angle_deg,travel_angle_deg,"
    "travel_speed_mm_s,ctwd_mm,aim_mm,vision_ok,imu_ok"
).split(",")


def test_demo_writes_outputs_and_history(tmp_path, capsys):
    out = tmp_path / "demo"
    db = tmp_path / "history.db"
    args = ["demo", "--out", str(out), "--duration", "8", "--history", str(db)]
    assert main(args) == 0
    printed = capsys.readouterr().out
    assert "score" in printed and "travel angle" in printed
    est = pd.read_csv(out / "estimates.csv")
    assert list(est.columns[: len(COLUMNS)]) == COLUMNS
    session_imu = pd.read_csv(out / "session" / "mav0" / "imu0" / "data.csv")
    assert len(est) == len(session_imu)  # a row per IMU sample, on the IMU clock
    assert est["t_ns"].iloc[0] == session_imu.iloc[0, 0]
    summary = json.loads((out / "summary.json").read_text())
    for key in ("duration_s", "score", "time_offset_s", "sensor_health"):
        assert key in summary
    # the IMU was calibrated first, from a static recording of the same simulated unit
    assert summary["imu_calibration"]["applied"] is True and summary["imu_calibration"]["positions"] >= 12
    assert (out / "imu.yaml").is_file() and "IMU calibration" in printed
    html = (out / "report.html").read_text()
    assert "<script src" not in html and "http://" not in html.replace("http://www.w3.org", "")
    from weldsense.report.history import History

    rows = History(db).passes()
    assert len(rows) == 1 and rows[0]["procedure"] == summary["procedure"]["name"]
    assert rows[0]["date"] == summary["date"]  # the report's pass, by which it is told from others
    assert summary["welder"] == "demo" and "<td>Welder</td><td>demo</td>" in html
    # the printed mean and std are the arc-on time's, as the time in band is
    ctwd = next(line for line in printed.splitlines() if "CTWD" in line).split()
    q = summary["quantities"]["ctwd_mm"]
    assert ctwd[4:7] == [f"{q['arc_on_mean']:.2f}", f"{q['arc_on_std']:.2f}", f"{q['percent_in_band']:.1f}%"]
    assert "No previous passes of this welder" in html
    # our own previous demo folder is replaced without --force (a shorter pass: the same folder)
    assert main(args[:-4] + ["--duration", "4", "--history", str(db)]) == 0
    assert 0 < len(pd.read_csv(out / "estimates.csv")) < 0.6 * len(est)  # the new, shorter pass's
    assert len(History(db).passes()) == 2
    # the second pass's report compares it with the first, found in the history the demo was given
    html = (out / "report.html").read_text()
    assert "No previous passes" not in html and "previous pass(es) of this welder" in html


def test_demo_refuses_a_folder_holding_other_files(tmp_path, capsys):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "thesis.docx").write_text("precious")
    assert main(["demo", "--out", str(out), "--duration", "4", "--no-history"]) == 2
    assert "--force" in capsys.readouterr().err
    assert (out / "thesis.docx").read_text() == "precious"


def test_process_enters_the_fused_pass_into_the_history(sim_session, tmp_path):
    from weldsense.report.history import History

    session = sim_session("gtaw-side", seed=4, duration_s=6.0)
    db = tmp_path / "h.db"
    common = ["--history", str(db), "--welder", "ada"]
    assert main(["process", str(session), "--out", str(tmp_path / "a"), *common]) == 0
    assert main(["process", str(session), "--out", str(tmp_path / "b"), "--sensors", "imu", *common]) == 0
    passes = History(db).passes()
    assert len(passes) == 1  # the IMU-only comparison run is not a pass of record
    summary = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert passes[0]["welder"] == "ada"
    assert passes[0]["score"] == summary["score"]
    assert passes[0]["procedure"] == summary["procedure"]["name"] and summary["welder"] == "ada"
    assert "<td>Welder</td><td>ada</td>" in (tmp_path / "a" / "report.html").read_text()
    # a second pass of hers, in another folder: its report compares it with the first
    assert main(["process", str(session), "--out", str(tmp_path / "c"), *common]) == 0
    assert json.loads((tmp_path / "c" / "summary.json").read_text())["history"]["n_previous"] == 1
    assert len(History(db).passes()) == 2


def test_the_printed_mean_is_over_the_time_the_band_is_judged_on():
    from weldsense.cli.demo import format_summary

    # the approach and lift-off hold the torch far above the work: the whole pass's CTWD mean
    # lies outside the band the arc-on time kept
    q = {"ctwd_mm": {"mean": 5.52, "std": 5.48, "band": [1.6, 3.2], "percent_in_band": 98.9,
                     "arc_on_mean": 2.54, "arc_on_std": 0.32},
         "travel_angle_deg": {"mean": 18.69, "std": 2.53}}  # not scored: the whole pass's
    text = format_summary({"quantities": q, "arc_on_s": 14.9})
    ctwd = next(line for line in text.splitlines() if "CTWD" in line).split()
    assert ctwd[-5:-2] == ["2.54", "0.32", "98.9%"]
    travel = next(line for line in text.splitlines() if "travel angle" in line).split()
    assert travel[2:4] == ["18.69", "2.53"]
    assert "while the arc burns: 14.9 s" in text


def test_the_printed_summary_says_how_the_camera_sees_the_seam():
    from weldsense.cli.demo import format_summary

    view = {"distance_mm": 376.4, "look_down_deg": 21.04, "yaw_deg": 15.0, "travel_mm_per_mm_off_plane": 0.268,
            "height_mm_per_mm_off_plane": 0.397, "advice": "the camera looks 15° off square to the seam, ..."}
    text = format_summary({"vision_mode": "silhouette", "camera_view": view}).splitlines()
    assert text == ["  camera view      376 mm from the seam, looking down 21.0°, yawed +15.0° (a tip 1 mm off the side "
                    "plane: 0.27 mm along the seam, 0.40 mm in height)",
                    "  camera advice    the camera looks 15° off square to the seam, ..."]
    marker = format_summary({"vision_mode": "marker", "camera_view": {**view, "advice": None}}).splitlines()
    assert marker == ["  camera view      376 mm from the seam, looking down 21.0°, yawed +15.0°"]
