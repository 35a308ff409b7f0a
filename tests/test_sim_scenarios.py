"""Every scenario writes a readable session; frames, events, marker, chessboard and static IMU are right."""

from __future__ import annotations

import cv2
import numpy as np
import pandas as pd
import pytest
import yaml

from weldsense.cli import main
from weldsense.errors import ConfigError, SessionError
from weldsense.geometry import pose
from weldsense.session.reader import load_session
from weldsense.sim import SCENARIOS, simulate

FAST = {
    "chessboard": dict(board_views=4, duration_s=4.0),
    "imu-static": dict(duration_s=20.0),
}


def _truth(path):
    return yaml.safe_load((path / "sim_truth.yaml").read_text())


def _frames(path):
    return pd.read_csv(path / "mav0/cam0/truth.csv", keep_default_na=False)


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_every_scenario_writes_a_session_the_reader_loads(name, sim_session):
    path = sim_session(name, seed=1, **FAST.get(name, dict(duration_s=3.0, camera_fps=5.0)))
    s = load_session(path)
    assert len(s.imu.t) > 100 and np.all(np.isfinite(s.imu.gyr)) and np.all(np.isfinite(s.imu.acc))
    assert s.truth is not None and len(s.truth.t) == len(s.imu.t)
    assert s.imu_sensor.rate_hz == pytest.approx(s.imu.rate_hz, rel=1e-3)
    truth = _truth(path)
    assert truth["scenario"] == name and truth["seed"] == 1
    if SCENARIOS[name].vision_mode == "none":
        assert s.camera is None and s.n_frames == 0
        return
    assert s.camera is not None and s.camera.T_WC is not None and s.n_frames >= 3
    t, img = next(iter(s.frames()))
    assert img.shape[:2] == (480, 640) and img.dtype == np.uint8 and img.std() > 10


def test_unknown_scenario_or_parameter_is_a_clear_error(tmp_path):
    with pytest.raises(ConfigError, match="unknown scenario"):
        simulate("nope", out=tmp_path / "a")
    with pytest.raises(ConfigError, match="wobble"):
        simulate("gtaw-side", out=tmp_path / "b", wobble=3)


def test_cli_simulate_writes_and_refuses_a_full_folder(tmp_path, capsys):
    out = tmp_path / "s"
    args = ["simulate", "--scenario", "gtaw-side", "--seed", "2", "--out", str(out), "--duration", "2",
            "--fps", "5", "--imu-rate", "400"]
    assert main(args) == 0
    s = load_session(out)
    assert s.imu_sensor.rate_hz == 400.0 and s.n_frames > 3
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not empty" in err[-1]
    assert main(args + ["--force"]) == 0
    with pytest.raises(SessionError, match="not empty"):
        simulate("gtaw-side", out=out, duration_s=2)  # the library refuses too



def test_the_same_imu_unit_needs_a_simulated_session_and_its_whole_imu_block(tmp_path, capsys):
    weld = tmp_path / "weld"
    assert main(["simulate", "--scenario", "gtaw-side", "--seed", "3", "--out", str(weld), "--duration", "1.5",
                 "--fps", "5"]) == 0
    capsys.readouterr()
    static = tmp_path / "static"
    assert main(["simulate", "--scenario", "imu-static", "--seed", "9", "--out", str(static), "--duration", "20",
                 "--imu-like", str(weld)]) == 0
    a = yaml.safe_load((weld / "sim_truth.yaml").read_text())["imu"]
    b = yaml.safe_load((static / "sim_truth.yaml").read_text())["imu"]
    assert a["S_a"] == b["S_a"] and a["b_a0_m_s2"] == b["b_a0_m_s2"] and a["S_w"] == b["S_w"]
    assert a["temp_rise_K"] != b["temp_rise_K"]  # the torch's heating is the recording's own
    # a folder the simulator did not write: exit 2, one line naming it
    assert main(["simulate", "--scenario", "imu-static", "--out", str(tmp_path / "x"), "--imu-like",
                 str(tmp_path / "nothing")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "nothing" in err[0] and "sim_truth.yaml" in err[0]
    # an imu block without a unit's errors, or an ideal IMU with a unit: named errors
    unit = dict(a)
    del unit["S_a"]
    with pytest.raises(ConfigError, match="missing S_a"):
        simulate("imu-static", out=tmp_path / "y", imu_unit=unit)
    with pytest.raises(ConfigError, match="b_a0_m_s2"):
        simulate("imu-static", out=tmp_path / "z", imu_unit={**a, "b_a0_m_s2": [0.1, 0.2]})
    with pytest.raises(ConfigError, match="contradict"):
        simulate("imu-static", out=tmp_path / "w", imu_unit=a, imu_noise=False)

def test_cli_simulate_lists_scenarios(capsys):
    assert main(["simulate", "--list"]) == 0
    out = capsys.readouterr().out
    for name in SCENARIOS:
        assert name in out


def test_video_frames_match_png_frames(tmp_path):
    kw = dict(duration_s=1.5, camera_fps=5.0)
    a = load_session(simulate("gtaw-side", seed=4, out=tmp_path / "png", **kw))
    b = load_session(simulate("gtaw-side", seed=4, out=tmp_path / "vid", frames="video", **kw))
    assert a.n_frames == b.n_frames
    fa = [im for _, im in a.frames()]
    fb = [im for _, im in b.frames()]
    assert np.abs(fa[-1].astype(int) - fb[-1].astype(int)).mean() < 2.0  # lossless FFV1 (or close)


def test_torch_is_drawn_where_the_truth_projects_it(sim_session):
    path = sim_session("gtaw-side", seed=1, duration_s=3.0, camera_fps=5.0)
    s = load_session(path)
    fr = _frames(path)
    img = next(iter(s.frames()))[1].astype(float).mean(axis=2)  # at rest, arc off
    tip = fr.loc[0, ["tip_u", "tip_v"]].to_numpy(float)
    tail = fr.loc[0, ["tail_u", "tail_v"]].to_numpy(float)
    axis = (tail - tip) / np.linalg.norm(tail - tip)
    side = np.array([-axis[1], axis[0]])
    for f in (0.3, 0.4):  # the black torch head
        p = tip + f * (tail - tip)
        on = img[int(round(p[1])), int(round(p[0]))]
        off = np.mean([img[int(round(q[1])), int(round(q[0]))] for q in (p + 40 * side, p - 40 * side)])
        assert on < off - 30


def _half_level_crossing(img, p0, d, ss, offsets, across):
    """Where the mean of profiles along ``d`` (px steps ``ss`` from p0, each shifted by ``offsets``
    along ``across``) crosses the half level between its first and last quarters (a blurred step's
    place, whatever its two levels)."""
    prof = np.mean([[cv2.getRectSubPix(img, (1, 1), tuple(float(c) for c in p0 + x * d + o * across))[0, 0]
                     for x in ss] for o in offsets], axis=0)
    lo, hi = prof[: len(ss) // 4].mean(), prof[-len(ss) // 4 :].mean()
    k = int(np.nonzero(np.sign(hi - lo) * (prof - 0.5 * (lo + hi)) > 0)[0][0])
    return ss[k - 1] + (0.5 * (lo + hi) - prof[k - 1]) / (prof[k] - prof[k - 1]) * (ss[k] - ss[k - 1])


@pytest.mark.parametrize("growth", ["drawn", "untrimmed"])
def test_torch_outline_is_drawn_at_its_geometry_not_the_fill_reach(sim_session, monkeypatch, growth):
    """cv2.fillPoly's anti-aliased fill reaches about 0.7 supersampled px past each edge: drawn as
    they project, the body would be 0.7 px too wide and the cup would eat a third of a pixel of the
    head's end (the end the fusion's rigid tip is placed from).  The renderer trims each frustum's
    outline by that reach: the head's edges sit within 0.1 px of its projected rim, its end within
    0.2 px of its projected front.  ("untrimmed" draws without the trim: its edges sit 0.37 px out
    and its end 0.24 px short, so the check can fail.)"""
    from weldsense.geometry import quaternion as quat
    from weldsense.sim import render

    if growth == "untrimmed":
        monkeypatch.setattr(render, "AA_GROWTH", 0.0)
    s = load_session(sim_session("gtaw-side", seed=1, duration_s=1.0, camera_fps=5.0))
    cam, L, R = s.camera, s.rig.torch_length_m, s.rig.torch_radius_m
    q = quat.normalize(np.array([np.interp(0.2, s.truth.t, s.truth.q[:, i]) for i in range(4)]))
    p = np.array([np.interp(0.2, s.truth.t, s.truth.p[:, i]) for i in range(3)])
    a = quat.rotate(q, [0.0, 0.0, 1.0])
    ren = render.SceneRenderer(cam, np.random.default_rng(3), torch_length=L, torch_radius=R, filler=False)
    front = p - render.body_end_to_tip("GTAW", L) * a  # where the head ends and the cup starts
    mid = p - 0.32 * L * a  # the head's middle
    side = np.cross(a, mid - cam.T_WC[:3, 3])
    u_front, u_tip, u_mid, u_rim = cam.project(np.array([front, p, mid, mid + R * side / np.linalg.norm(side)]))
    e = (u_tip - u_front) / np.linalg.norm(u_tip - u_front)
    n = np.array([-e[1], e[0]])
    half_w = np.linalg.norm(u_rim - u_mid)
    out = (u_rim - u_mid) / half_w
    ends, edges = [], []
    for k in range(4):  # four noise draws
        img = ren.render(0.2, p, q, rng=np.random.default_rng(k)).astype(np.float32).mean(axis=2)
        ends.append(_half_level_crossing(img, u_front, e, np.arange(-4.0, 4.01, 0.25), (-4, -2, 0, 2, 4), n))
        for sg in (1.0, -1.0):
            ss = np.arange(half_w - 4.0, half_w + 4.01, 0.25)
            edges.append(_half_level_crossing(img, u_mid, sg * out, ss, (-6, -3, 0, 3, 6), e) - half_w)
    ok = abs(np.mean(edges)) < 0.1 and abs(np.mean(ends)) < 0.2
    assert ok == (growth == "drawn"), (np.mean(edges), np.mean(ends))


def test_vision_events_show_in_the_frames(sim_session):
    path = sim_session("dropouts", seed=2, duration_s=14.0, camera_fps=6.0)
    s = load_session(path)
    fr = _frames(path)
    imgs = {}
    for k, (_, im) in enumerate(s.frames()):
        imgs[k] = im.astype(float).mean(axis=2)
    ev = fr["event"].to_numpy()
    normal = [k for k in range(len(fr)) if ev[k] == "" and fr.visible[k] == 1]
    base = np.mean([imgs[k].mean() for k in normal])
    flash = [k for k in range(len(fr)) if ev[k] == "flash"]
    assert flash and max(imgs[k].mean() for k in flash) > base + 60
    occ = [k for k in range(len(fr)) if ev[k] == "occlusion"]
    assert len(occ) >= 11  # a 2 s dropout at 6 fps
    assert all(fr.visible[k] == 0 for k in occ + flash)
    for k in occ[::5]:
        u, v = int(fr.tip_u[k]), int(fr.tip_v[k])
        assert imgs[k][v - 60 : v - 20, u - 10 : u + 10].mean() < 70  # the tip region is covered
    smoke = [k for k in range(len(fr)) if ev[k] == "smoke"]
    assert smoke and all(fr.visible[k] == 1 for k in smoke)

    def contrast(k):
        u, v = int(fr.tip_u[k]), int(fr.tip_v[k])
        return imgs[k][max(v - 250, 0) : v - 30, max(u - 120, 0) : u + 120].std()

    assert np.median([contrast(k) for k in smoke]) < 0.8 * np.median([contrast(k) for k in normal])
    lost = [k for k in range(len(fr)) if ev[k] == "features_lost"]
    length = np.hypot(fr.tip_u - fr.tail_u, fr.tip_v - fr.tail_v)
    assert lost and length[lost].min() < 0.6 * np.median(length[normal])
    truth = _truth(path)
    kinds = {e["kind"] for e in truth["vision_events"]}
    assert {"flash", "occlusion", "smoke", "features_lost"} <= kinds
    occ_ev = [e for e in truth["vision_events"] if e["kind"] == "occlusion"]
    assert max(e["t1_s"] - e["t0_s"] for e in occ_ev) >= 2.0 - 1e-9


def test_marker_is_detected_where_the_truth_puts_it(sim_session):
    path = sim_session("gmaw-marker", seed=3, duration_s=4.0, camera_fps=5.0)
    s = load_session(path)
    m = s.rig.marker
    assert s.rig.vision_mode == "marker" and m is not None and m.id == 7
    h = 0.5 * m.size_m
    obj = np.array([[-h, h, 0], [h, h, 0], [h, -h, 0], [-h, -h, 0]])
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    det = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50), params)
    fr = _frames(path)
    found = 0
    for k, (_, img) in enumerate(s.frames()):
        corners, ids, _ = det.detectMarkers(img)
        if ids is None or 7 not in ids.ravel():
            continue
        found += 1
        c = np.asarray(corners[list(ids.ravel()).index(7)], float).reshape(4, 2)
        tc = (fr.t_capture_ns[k] - s.t0_ns) * 1e-9
        p = np.array([np.interp(tc, s.truth.t, s.truth.p[:, j]) for j in range(3)])
        q = s.truth.q[np.argmin(np.abs(s.truth.t - tc))]
        uv = s.camera.project(pose.apply(pose.from_quat(q, p) @ m.T_TM, obj))
        assert np.abs(c - uv).max() < 1.5
    assert found >= 0.8 * s.n_frames


def test_chessboard_session_calibrates_to_the_true_intrinsics(sim_session):
    path = sim_session("chessboard", seed=2, board_views=10, duration_s=10.0)
    s = load_session(path)
    truth = _truth(path)
    b = truth["board"]
    obj = np.zeros((b["cols"] * b["rows"], 3), np.float32)
    obj[:, :2] = np.mgrid[0 : b["cols"], 0 : b["rows"]].T.reshape(-1, 2) * b["square_m"]
    ops, ips = [], []
    for _, img in s.frames():
        g = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        ok, c = cv2.findChessboardCorners(g, (b["cols"], b["rows"]))
        if ok:
            c = cv2.cornerSubPix(g, c, (5, 5), (-1, -1), (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 40, 1e-4))
            ops.append(obj)
            ips.append(c)
    assert len(ops) >= 9
    rms, K, dist, _, _ = cv2.calibrateCamera(ops, ips, (640, 480), None, None)
    assert rms < 0.3
    assert K[0, 0] == pytest.approx(s.camera.fx, rel=0.01) and K[1, 1] == pytest.approx(s.camera.fy, rel=0.01)
    assert abs(K[0, 2] - s.camera.cx) < 3 and abs(K[1, 2] - s.camera.cy) < 3
    # the plane view lies in the side plane y = 0
    k = truth["plane_view_frame"]
    T_WB = np.asarray(truth["T_WB_plane"]["data"]).reshape(4, 4)
    assert np.allclose(pose.apply(T_WB, obj.astype(float))[:, 1], 0.0, atol=1e-12)
    T_CB = np.asarray(truth["boards"][k]["T_CB"]["data"]).reshape(4, 4)
    assert np.allclose(s.camera.T_WC @ T_CB, T_WB, atol=1e-9)


def test_imu_static_holds_read_scaled_gravity_plus_bias(sim_session):
    path = sim_session("imu-static", seed=4)
    s = load_session(path)
    truth = _truth(path)
    S_a = np.asarray(truth["imu"]["S_a"])
    b_a = np.asarray(truth["imu"]["b_a0_m_s2"])
    assert 0.05 <= np.abs(b_a).max() <= 0.2
    assert 0.005 <= np.abs(np.diag(S_a) - 1).max() <= 0.02
    pos = truth["static_positions"]
    assert len(pos) >= 9
    ups = []
    for p in pos:
        m = (s.imu.t > p["t0_s"] + 0.1) & (s.imu.t < p["t1_s"] - 0.1)
        g_S = np.asarray(p["gravity_S_m_s2"])
        expect = S_a @ g_S + s.truth.b_a[m].mean(0)
        assert np.allclose(s.imu.acc[m].mean(0), expect, atol=0.01)
        assert np.abs(s.imu.gyr[m] - s.truth.b_w[m]).max() < 0.02  # still: only bias and noise
        ups.append(g_S / 9.81)
    ups = np.array(ups)
    for axis in range(3):  # each axis pointed up and down
        assert ups[:, axis].max() > 0.99 and ups[:, axis].min() < -0.99


def test_a_session_without_images_has_the_same_truth_and_imu(sim_session, tmp_path):
    """``frames="none"``: the camera, every frame's stamp and truth, no images — the same
    pass as the rendered one (the renderer draws from its own random stream)."""
    drawn = sim_session("gtaw-side", seed=1, duration_s=3.0, camera_fps=5.0)
    bare = simulate("gtaw-side", seed=1, out=tmp_path / "bare", duration_s=3.0, camera_fps=5.0, frames="none")
    for f in ("mav0/cam0/truth.csv", "mav0/imu0/data.csv", "mav0/cam0/sensor.yaml", "mav0/imu0/sensor.yaml"):
        assert (bare / f).read_bytes() == (drawn / f).read_bytes(), f
    s = load_session(bare)
    assert s.camera is not None and s.n_frames == 0 and len(_frames(bare)) == load_session(drawn).n_frames > 0
    assert not list((bare / "mav0" / "cam0").glob("data/*.png"))
    with pytest.raises(ConfigError, match="frames"):
        simulate("gtaw-side", seed=1, out=tmp_path / "bad", duration_s=3.0, frames="jpeg")


@pytest.mark.parametrize("scenario, frac, duration", [("gtaw-side", 0.2, 3.0), ("weave", 0.23, 5.0)])
def test_the_stated_body_end_to_tip_distance_is_what_the_camera_sees(sim_session, scenario, frac, duration):
    """weld.yaml's torch.body_end_to_tip_m (what a welder measures on the torch: GTAW, from the
    front of its dark head to the tungsten's point; GMAW, from the front of its dark insulator,
    where the copper nozzle starts, to the contact tip inside the nozzle) is the distance from
    the true tip along the true axis back to the ray through the body's end the tracker finds:
    what the fusion's rigid torch places the tip with."""
    from weldsense.fusion.kernels import rigid_distance
    from weldsense.geometry import quaternion as quat
    from weldsense.vision import track_session

    path = sim_session(scenario, seed=1, duration_s=duration, camera_fps=5.0)
    s = load_session(path)
    stated = s.rig.body_end_to_tip_m
    assert stated == pytest.approx(frac * s.rig.torch_length_m)
    assert yaml.safe_load((path / "weld.yaml").read_text())["torch"]["body_end_to_tip_m"] == pytest.approx(stated)
    lat = _truth(path)["camera"]["latency_s"]
    C = s.camera.T_WC[:3, 3]
    D = []
    for o in track_session(s):
        if o is None or o.diagnostics.get("body_end_ray_W") is None:
            continue
        tc = o.t - lat
        q = quat.normalize(np.array([np.interp(tc, s.truth.t, s.truth.q[:, i]) for i in range(4)]))
        p = np.array([np.interp(tc, s.truth.t, s.truth.p[:, i]) for i in range(3)])
        D.append(rigid_distance(*(p - C), *quat.rotate(q, [0.0, 0.0, 1.0]), *o.diagnostics["body_end_ray_W"]))
    assert len(D) >= 10
    # within 0.2 mm, under the fusion's stated σ (0.5 mm); 0.2-0.3 mm long while the renderer
    # drew each part by its fill's reach (the cup over the head's end) past its geometry
    assert np.median(D) == pytest.approx(stated, abs=0.0002), np.median(D)
