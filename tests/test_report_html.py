"""report.html and summary.json agree, the report is self-contained, and it survives missing data."""

import json
import re

import numpy as np
import pytest

from weldsense.cli import main
from weldsense.report.history import History
from weldsense.report.html import write_report
from weldsense.report.summary import build_summary
from weldsense.weld.synthetic import PassSpec, Shift, synthetic_pass

PROC = "gtaw-flat-butt"


def _spec():
    return PassSpec(duration_s=16, rate_hz=100, weave_freq_hz=1.5, weave_amp_mm=1.8, tremor_amp_deg=0.5,
                    drift_per_s={"travel_angle": 0.3}, offset={"work_angle": 4.0},
                    shifts=[Shift(6.0, "travel_angle", 12.0, 1.0)], vision_dropouts=[(5.0, 6.5)])  # fmt: skip


def _out(tmp_path, df, base=None, name="out"):
    out = tmp_path / name
    out.mkdir()
    df.to_csv(out / "estimates.csv", index=False)
    if base is not None:
        (out / "summary.json").write_text(json.dumps(base))
    return out


def _numbers(html):
    """data-key -> (shown text, scale) of every number in the report."""
    return {m[0]: (m[2], float(m[1] or 1)) for m in
            re.findall(r'data-key="([^"]+)"(?: data-scale="([^"]+)")?>([^<]*)<', html)}  # fmt: skip


def _get(d, key):
    for k in key.split("."):
        d = d[k]
    return d


BASE = {"welder": "ana", "time_offset_s": 0.0321, "gyro_bias": [0.002, -0.001, 0.0005],
        "sensor_health": {"vision_pct": 90.6, "imu_pct": 100.0}, "process": "GTAW", "procedure": PROC}  # fmt: skip


def test_report_and_summary_agree(tmp_path):
    df = synthetic_pass(PROC, _spec(), seed=1)
    out = _out(tmp_path, df, BASE)
    rp = write_report(out, history=False)
    html = rp.read_text()
    s = json.loads((out / "summary.json").read_text())
    nums = _numbers(html)
    must = ["score", "duration_s", "arc_on_s", "time_offset_s", "weave.frequency_hz", "weave.amplitude_mm",
            "sensor_use_pct.vision_pct", "behaviour.tremor.amplitude_deg"]  # fmt: skip
    for q in ("travel_angle", "work_angle", "travel_speed", "ctwd", "aim"):
        must += [
            f"scoring.quantities.{q}.{k}"
            for k in ("mean", "std", "pct_in_tolerance", "longest_excursion_s")
        ]
    checked = 0
    for key, (text, scale) in nums.items():
        if text in ("–", "yes", "no"):
            continue
        shown = float(text.replace("+", ""))
        v = _get(s, key) * scale
        decimals = len(text.split(".")[1]) if "." in text else 0
        assert shown == pytest.approx(v, abs=0.5 * 10**-decimals + 1e-9), key
        checked += 1
    for key in must:
        assert key in nums and nums[key][0] != "–", key
    assert checked >= 40
    # the summary carries DESIGN §5's numbers
    for k in (
        "duration_s",
        "score",
        "quantities",
        "weave",
        "sensor_health",
        "time_offset_s",
        "gyro_bias",
    ):
        assert s[k] is not None, k
    assert (
        s["welder"] == "ana" and s["sensor_health"]["vision_pct"] == 90.6
    )  # pipeline's own numbers kept
    # the vision dropout of 1.5 s in an 19 s session
    assert s["sensor_use_pct"]["vision_pct"] == pytest.approx(100 * (1 - 1.5 / 19.0), abs=0.2)
    assert s["weave"]["detected"] and s["weave"]["frequency_hz"] == pytest.approx(1.5, rel=0.05)
    assert "less push" in s["feedback"]["counts"]


def test_report_is_self_contained_and_printable(tmp_path):
    df = synthetic_pass(PROC, _spec(), seed=2)
    out = _out(tmp_path, df, BASE)
    html = write_report(out, history=False).read_text()
    assert "<script" not in html.lower()
    assert not re.search(r'(src|href)\s*=\s*["\']?(https?:|//)', html, re.I)
    assert "<link" not in html.lower()
    assert html.count("data:image/png;base64,") >= 3  # quantities, health, weave spectrum
    assert "@page" in html and "A4" in html and "@media print" in html
    assert "Weave" in html and "tremor" in html.lower()


def test_missing_optional_columns_and_summary(tmp_path):
    """IMU-only output: empty position columns, no health columns, no summary.json."""
    df = synthetic_pass(PROC, PassSpec(duration_s=8, rate_hz=100), seed=0)
    for c in ("tip_x_mm", "tip_y_mm", "tip_z_mm", "travel_speed_mm_s", "ctwd_mm", "aim_mm"):
        df[c] = np.nan
    df = df.drop(columns=["vision_ok"])
    out = _out(tmp_path, df)
    html = write_report(out, history=False).read_text()
    s = json.loads((out / "summary.json").read_text())
    assert s["scoring"]["quantities"]["ctwd"]["pct_in_tolerance"] is None
    assert s["scoring"]["quantities"]["travel_angle"]["pct_in_tolerance"] is not None
    assert s["score"] is not None and "vision_pct" not in s["sensor_use_pct"]
    assert "weldsense pass report" in html
    # even only t_ns and one angle
    out2 = _out(tmp_path, df[["t_ns", "travel_angle_deg"]], name="out2")
    write_report(out2, history=False)
    assert (
        json.loads((out2 / "summary.json").read_text())["scoring"]["quantities"]["travel_angle"][
            "mean"
        ]
        is not None
    )


def test_bad_inputs_are_one_line_errors(tmp_path, capsys):
    out = tmp_path / "o"
    out.mkdir()
    assert main(["report", str(out), "--no-history"]) == 2
    assert "estimates.csv" in capsys.readouterr().err
    (out / "estimates.csv").write_text("a,b\n1,2\n")
    assert main(["report", str(out), "--no-history"]) == 2
    assert "t_ns" in capsys.readouterr().err
    assert main(["report", str(tmp_path / "nope")]) == 2


def test_history_comparison_and_cli(tmp_path, monkeypatch, capsys):
    db = tmp_path / "h.db"
    monkeypatch.setenv("WELDSENSE_HISTORY", str(db))
    with History() as h:
        for i, sc in enumerate([40.0, 50.0, 60.0]):
            h.add_pass("ana", PROC, sc, date=f"2026-12-0{i + 1}T09:00:00+00:00")
        h.add_pass("bob", PROC, 99.0)
    df = synthetic_pass(PROC, _spec(), seed=3)
    out = _out(tmp_path, df, BASE)
    assert main(["report", str(out)]) == 0
    assert "score" in capsys.readouterr().out
    s = json.loads((out / "summary.json").read_text())
    h = s["history"]
    assert h["n_previous"] == 3  # bob's pass is not ana's
    assert h["previous_mean_score"] == pytest.approx(50.0)
    assert h["change_from_last"] == pytest.approx(s["score"] - 60.0)
    expect = np.polyfit(np.arange(4), [40, 50, 60, s["score"]], 1)[0]
    assert h["trend_per_pass"] == pytest.approx(expect)
    html = (out / "report.html").read_text()
    assert "previous pass(es)" in html and _numbers(html)["history.n_previous"][0] == "3"


def test_build_summary_accepts_a_result_like_object():
    df = synthetic_pass(PROC, PassSpec(duration_s=6, rate_hz=100), seed=0)

    class R:
        estimates = df
        summary = {"duration_s": 9.0, "welder": "x"}

    s = build_summary(R())
    assert s["duration_s"] == 9.0 and s["procedure"]["name"] == PROC and s["score"] > 90
    json.dumps(s, allow_nan=False)


def test_pipeline_summary_layout_is_kept(tmp_path):
    """The pipeline's own summary.json entries survive write_report; bands are merged into them."""
    df = synthetic_pass(PROC, _spec(), seed=4)
    base = dict(BASE, quantities={"travel_angle_deg": {"mean": 1.0, "std": 2.0, "percent_known": 99.0}},
                gyro_bias_rad_s=[0.001, 0.0, 0.0], sensor_health={"vision": 88.0, "imu": 100.0})  # fmt: skip
    out = _out(tmp_path, df, base)
    html = write_report(out, history=False).read_text()
    s = json.loads((out / "summary.json").read_text())
    ta = s["quantities"]["travel_angle_deg"]
    assert (ta["mean"], ta["std"], ta["percent_known"]) == (1.0, 2.0, 99.0)
    assert ta["percent_in_band"] == s["scoring"]["quantities"]["travel_angle"]["pct_in_tolerance"]
    assert ta["band"] == [10.0, 25.0]
    assert (
        s["quantities"]["ctwd_mm"]["percent_in_band"]
        == s["scoring"]["quantities"]["ctwd"]["pct_in_tolerance"]
    )
    assert s["sensor_health"] == {"vision": 88.0, "imu": 100.0}
    assert "+206.3" in html  # 0.001 rad/s = 206.3 deg/h, from gyro_bias_rad_s


def test_welder_comes_from_the_session_when_the_summary_lacks_it(tmp_path):
    sess = tmp_path / "session"
    sess.mkdir()
    (sess / "weld.yaml").write_text("process: GTAW\nprocedure: gtaw-flat-butt\nwelder: dana\n")
    df = synthetic_pass(PROC, PassSpec(duration_s=6, rate_hz=100), seed=0)
    s = build_summary(df, {"session": str(sess)})
    assert s["welder"] == "dana"
    assert build_summary(df, {"session": str(tmp_path / "gone")})["welder"] is None


@pytest.mark.parametrize("source,warned", [("electrode and stated", False), ("placements", True)])
def test_report_says_how_the_tip_was_carried(tmp_path, source, warned):
    """The distance the tip was carried with under the glare, where it came from, and a
    warning when nothing but the tracker's placements gave it."""
    df = synthetic_pass(PROC, PassSpec(duration_s=8, rate_hz=100), seed=3)
    rt = {"offline_distance_mm": 40.12, "offline_distance_from": source, "stated_distance_mm": 40.0,
          "stated_distance_used": source != "placements"}
    html = write_report(_out(tmp_path, df, {**BASE, "rigid_tip": rt}), history=False).read_text()
    assert _numbers(html)["rigid_tip.offline_distance_mm"][0] == "40.12"
    assert ("the electrode was never seen" in html) == warned
    assert ("sightings and weld.yaml combined" in html) == (not warned)


@pytest.mark.parametrize("calib,mode,noted", [
    ({"applied": True, "positions": 12, "model": "full", "residual_rms_m_s2": 0.0004}, "silhouette", False),
    ({"applied": False}, "silhouette", True),
    ({"applied": False}, "marker", False),
])
def test_report_says_whether_the_imu_was_calibrated(tmp_path, calib, mode, noted):
    """The sensor table shows the IMU calibration the pass was processed with; without one, a
    side view (silhouette) gets the note that its work angle rests on the accelerometer."""
    df = synthetic_pass(PROC, PassSpec(duration_s=6, rate_hz=100), seed=5)
    html = write_report(_out(tmp_path, df, {**BASE, "imu_calibration": calib, "vision_mode": mode}),
                        history=False).read_text()
    if calib["applied"]:
        assert "applied (12 orientations, model full, residual 0.40 mm/s²)" in html
    else:
        assert "<td>IMU calibration</td><td>none</td>" in html
    assert ("weldsense calibrate-imu</code>" in html) == noted


def test_the_camera_frames_row_says_what_share_of_how_many_frames_was_good(tmp_path):
    df = synthetic_pass(PROC, PassSpec(duration_s=6, rate_hz=100), seed=6)
    vq = {"frames": 599, "found_pct": 98.7, "good_pct": 83.8, "flagged_pct": {"features_lost": 11.7, "flash": 1.3}}
    html = write_report(_out(tmp_path, df, {**BASE, "vision_quality": vq}), history=False).read_text()
    row = re.search(r"<td>Camera frames good</td><td>(.*?)</td></tr>", html).group(1)
    assert re.sub(r"<[^>]+>", "", row) == "84 % of 599 frames (flagged: features lost 12 %, flash 1 %)"


@pytest.mark.parametrize("check,row", [
    ({"estimated": True, "axis_disagreement_deg": 0.41, "rotation_disagreement_deg": None, "agrees": True},
     "Mounting check (torch axis) [deg]</td><td>0.4 off the motion's estimate</td>"),
    ({"estimated": True, "axis_disagreement_deg": 9.8, "rotation_disagreement_deg": 10.7, "agrees": False},
     "Mounting check (rotation) [deg]</td><td>10.7 off the motion's estimate — check T_BS and the marker T_TM</td>"),
    ({"estimated": False, "error": "residuals are not finite"},
     "Mounting check</td><td>could not fit the motion: residuals are not finite</td>"),
])
def test_report_shows_the_mounting_check(tmp_path, check, row):
    """The given T_BS against the mounting the motion gives (summary.json mounting.check)."""
    df = synthetic_pass(PROC, PassSpec(duration_s=6, rate_hz=100), seed=7)
    mnt = {"source": "imu0/sensor.yaml T_BS", "estimated": False, "check": check}
    html = write_report(_out(tmp_path, df, {**BASE, "mounting": mnt}), history=False).read_text()
    assert row == re.sub(r'<span class="num"[^>]*>|</span>', "", re.search(r"Mounting check.*?</tr>", html).group(0))[: -len("</tr>")]


def test_camera_only_marker_frames_left_out_are_reported(tmp_path):
    df = synthetic_pass(PROC, PassSpec(duration_s=6, rate_hz=100), seed=6)
    vq = {"frames": 419, "found_pct": 99.0, "good_pct": 67.1, "flagged_pct": {"ambiguous": 30.0}}
    html = write_report(_out(tmp_path, df, {**BASE, "vision_quality": vq, "marker_undecided_frames": 208}),
                        history=False).read_text()
    row = re.search(r"<td>Marker poses left out</td><td>(.*?)</td></tr>", html).group(1)
    assert row.startswith("208 good frames")
    none = write_report(_out(tmp_path, df, {**BASE, "vision_quality": vq}, name="b"), history=False).read_text()
    assert "Marker poses left out" not in none


def test_report_says_how_the_camera_sees_the_seam(tmp_path):
    df = synthetic_pass(PROC, PassSpec(duration_s=6, rate_hz=100), seed=6)
    cv = {"distance_mm": 376.4, "px_per_mm": 1.6, "look_down_deg": 21.04, "yaw_deg": 15.0, "travel_mm_per_mm_off_plane": 0.268,
          "height_mm_per_mm_off_plane": 0.397, "advice": "the camera looks 15° off square to the seam, so ..."}
    html = write_report(_out(tmp_path, df, {**BASE, "vision_mode": "silhouette", "camera_view": cv}), history=False).read_text()
    row = re.sub(r"<[^>]+>", "", re.search(r"<td>Camera view of the seam</td><td>(.*?)</td></tr>", html).group(1))
    assert row == ("376 mm away, 1.60 px/mm, looking down 21.0°, yawed +15.0° from square; a tip 1 mm off the side plane "
                   "reads 0.27 mm along the seam and 0.40 mm in height")
    assert "<td>Camera advice</td><td>the camera looks 15° off square" in html
    marker = write_report(_out(tmp_path, df, {**BASE, "vision_mode": "marker", "camera_view": {**cv, "advice": None}}, name="m"),
                          history=False).read_text()
    row = re.sub(r"<[^>]+>", "", re.search(r"<td>Camera view of the seam</td><td>(.*?)</td></tr>", marker).group(1))
    assert row.endswith("from square") and "Camera advice" not in marker
