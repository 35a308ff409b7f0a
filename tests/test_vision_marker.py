"""Marker mode: ArUco + IPPE pose against the simulator's truth; covariance; ambiguity."""

from __future__ import annotations

import math
from dataclasses import replace

import cv2
import numpy as np
import pandas as pd
import pytest

from weldsense.geometry import pose
from weldsense.geometry import quantities as Q
from weldsense.geometry import quaternion as quat
from weldsense.session.model import MarkerSpec, Rig
from weldsense.session.reader import load_session
from weldsense.vision import CameraModel, TorchTracker, observations_to_frame, track_session
from weldsense.vision.marker import left_jacobian


@pytest.fixture(scope="module")
def marker_run(sim_session):
    root = sim_session("gmaw-marker", seed=1, duration_s=5.0)
    s = load_session(root)
    obs = track_session(s)
    truth = pd.read_csv(root / "mav0" / "cam0" / "truth.csv")
    truth["t"] = (truth["t_ns"] - s.t0_ns) / 1e9
    return s, obs, truth


def test_marker_pose_against_truth(marker_run):
    s, obs, truth = marker_run
    tt = truth.set_index("t")
    good = [o for o in obs if o.is_good]
    assert len(good) >= 0.5 * len(truth)
    ang, tip, pos, rot, z = [], [], [], [], []
    for o in good:
        r = tt.loc[o.t]
        ang.append(math.degrees((o.angle_rad - r.axis_angle_rad + math.pi) % (2 * math.pi) - math.pi))
        tip.append(np.hypot(o.tip_uv[0] - r.tip_u, o.tip_uv[1] - r.tip_v))
        # truth pose at the true capture time
        tc = (r.t_capture_ns - s.t0_ns) / 1e9
        j = int(np.argmin(np.abs(s.truth.t - tc)))
        dp = o.pose_WT[:3, 3] - s.truth.p[j]
        pos.append(np.linalg.norm(dp))
        rot.append(math.degrees(quat.angle_between(quat.from_matrix(o.pose_WT[:3, :3]), s.truth.q[j])))
        z.append(dp @ np.linalg.solve(o.pose_cov[3:, 3:], dp))  # Mahalanobis², 3 dof
        assert o.pose_cov.shape == (6, 6) and np.all(np.linalg.eigvalsh(o.pose_cov) > 0)
    assert math.sqrt(np.mean(np.square(ang))) < 0.5
    # a marker this size tells each pose from its mirror image on its corners alone
    assert np.mean([o.diagnostics["pose_decided_by_corners"] for o in good]) >= 0.95
    assert np.median(tip) < 2.0
    assert np.median(pos) < 0.008 and np.median(rot) < 2.0
    # the covariance is the right size: median χ²(3) is 2.37; allow a factor of 4 either way
    assert 2.37 / 4 < np.median(z) < 2.37 * 4
    df = observations_to_frame(obs)
    assert df.loc[df["good"], ["q_w", "p_x"]].notna().all().all()


def test_no_wrong_marker_frame_marked_good(marker_run):
    s, obs, truth = marker_run
    tt = truth.set_index("t")
    for o in obs:
        r = tt.loc[o.t]
        err = abs(math.degrees((o.angle_rad - r.axis_angle_rad + math.pi) % (2 * math.pi) - math.pi))
        assert not (o.is_good and err > 5.0)
    flash = truth[truth["event"] == "flash"]["t"]
    assert not any(o.is_good for o in obs if o.t in set(flash))


def test_left_jacobian_matches_numerical_derivative():
    from scipy.spatial.transform import Rotation as R

    rng = np.random.default_rng(4)
    for _ in range(5):
        r = rng.normal(size=3)
        d = 1e-6 * rng.normal(size=3)
        # exp(J_l(r) d) R(r) = R(r + d)
        lhs = R.from_rotvec(r + d) * R.from_rotvec(r).inv()
        np.testing.assert_allclose(lhs.as_rotvec(), left_jacobian(r) @ d, atol=1e-10)


def _synthetic_marker_view(cam, T_CM, size=0.03):
    d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
    tex = cv2.aruco.generateImageMarker(d, 7, 200)
    tex = cv2.copyMakeBorder(tex, 40, 40, 40, 40, cv2.BORDER_CONSTANT, value=255)
    h = 0.5 * size * 280 / 200
    obj = np.array([[-h, h, 0], [h, h, 0], [h, -h, 0], [-h, -h, 0]])
    uv = cam.project_camera(pose.apply(T_CM, obj)).astype(np.float32)
    src = np.array([[0, 0], [279, 0], [279, 279], [0, 279]], np.float32)
    H = cv2.getPerspectiveTransform(src, uv)
    img = np.full((480, 640), 90, np.uint8)
    warped = cv2.warpPerspective(tex, H, (640, 480), flags=cv2.INTER_LINEAR, borderValue=0)
    mask = cv2.warpPerspective(np.full_like(tex, 255), H, (640, 480), borderValue=0)
    img[mask > 0] = warped[mask > 0]
    return img


def test_marker_pose_exact_on_a_synthetic_view_and_ambiguity_flag():
    cam = CameraModel.from_intrinsics(600, 600, 320, 240, (), 640, 480, T_WC=np.eye(4))
    rig = Rig(marker=MarkerSpec(T_TM=pose.make(t=[0, 0, -0.05])))
    flip = cv2.Rodrigues(np.array([math.pi, 0.0, 0.0]))[0]  # the marker's z points at the camera
    T_CM = pose.make(R=flip @ cv2.Rodrigues(np.array([0.5, -0.3, 0.1]))[0], t=[0.02, -0.01, 0.30])
    o = TorchTracker(cam, mode="marker", rig=rig).update(_synthetic_marker_view(cam, T_CM), 0.0)
    assert o is not None and o.is_good
    T_CT = T_CM @ pose.inverse(rig.marker.T_TM)
    assert np.linalg.norm(o.pose_WT[:3, 3] - T_CT[:3, 3]) < 1.5e-3
    # small (~25 px), far and nearly head on (1 degree), the marker's two IPPE solutions (mirror
    # tilts) fit its corners about equally well: found, but flagged ambiguous
    T_far = pose.make(R=flip @ cv2.Rodrigues(np.array([0.02, 0.0, 0.0]))[0], t=[0.0, 0.0, 0.7])
    o = TorchTracker(cam, mode="marker", rig=rig).update(_synthetic_marker_view(cam, T_far), 0.0)
    assert o is not None and o.reason == "ambiguous" and not o.is_good
    d = o.diagnostics
    assert d["second_solution_error_px"] < 2.0 * max(d["reprojection_error_px"], 1e-9) or d["second_solution_error_px"] < 0.05
    assert 15.0 < d["marker_side_px"] < 40.0
    assert TorchTracker(cam, mode="marker", rig=rig).update(np.full((480, 640), 90, np.uint8), 0.0) is None


def test_refined_corners_are_where_the_edges_meet():
    """A dark square on a bright margin, anti-aliased, blurred and noisy, with corners at
    known sub-pixel places: the edge-line corners land on them from corners up to 0.5 px off."""
    import cv2

    from weldsense.vision.marker import refine_quad

    rng = np.random.default_rng(4)
    true = np.array([[60.3, 52.7], [121.6, 57.1], [117.2, 118.4], [56.1, 113.9]])  # TL, TR, BR, BL
    ss = 8
    big = np.full((200 * ss, 200 * ss), 220.0, np.float32)
    cv2.fillPoly(big, [np.round((true * ss + 0.5 * (ss - 1)) * 16).astype(np.int32)], 30.0, lineType=cv2.LINE_8, shift=4)
    img = cv2.GaussianBlur(cv2.resize(big, (200, 200), interpolation=cv2.INTER_AREA), (0, 0), 0.8)
    img = np.clip(img + rng.normal(0.0, 2.0, img.shape), 0, 255).astype(np.uint8)
    start = (true + rng.uniform(-0.5, 0.5, true.shape)).astype(np.float32)
    out, sig, clip, _ = refine_quad(img, start)
    assert np.abs(out - true).max() < 0.15, out - true  # from up to 0.5 px off (the drawing itself: ~0.06 px)
    assert sig is not None and 0.0 < sig < 0.1
    # no bright margin around it: the detector's corners are kept
    dark = np.full_like(img, 20)
    kept, none, _, _ = refine_quad(dark, start)
    assert none is None and np.array_equal(kept, start)


def _supersampled_marker_view(cam, T_CM, size=0.03, ss=8, bg=90):
    """The marker (one cell of white margin) drawn ss times finer and area-averaged down: the
    pixels a camera integrates, without the warp's aliasing at a small size."""
    d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
    tex = cv2.copyMakeBorder(cv2.aruco.generateImageMarker(d, 7, 240), 40, 40, 40, 40, cv2.BORDER_CONSTANT, value=255)
    h = 0.5 * size * 320 / 240
    obj = np.array([[-h, h, 0], [h, h, 0], [h, -h, 0], [-h, -h, 0]])
    uv = cam.project_camera(pose.apply(T_CM, obj))
    src = np.array([[0, 0], [319, 0], [319, 319], [0, 319]], np.float32)
    # pixel centres: fine pixel j covers coarse [j/ss - 1/2, (j+1)/ss - 1/2)
    H = cv2.getPerspectiveTransform(src, (uv * ss + 0.5 * (ss - 1)).astype(np.float32))
    W_, H_ = cam.width * ss, cam.height * ss
    big = cv2.warpPerspective(tex.astype(np.float32), H, (W_, H_), flags=cv2.INTER_LINEAR, borderValue=bg)
    img = cv2.resize(big, (cam.width, cam.height), interpolation=cv2.INTER_AREA)
    return np.clip(cv2.GaussianBlur(img, (0, 0), 0.7), 0, 255).astype(np.uint8)


def test_a_small_markers_corners_and_both_solutions():
    """A 26 px marker (0.7 m): its refined corners on the drawn ones, not drawn in (edge
    profiles reaching 3 px took in the bits' white cells past the 4 px border: the refinement
    gave up on the detector's corners, or drew them in by 0.1 px and turned the pose by 2-3°);
    seen nearly head on, the frame is ambiguous and carries the other solution for the fusion."""
    from weldsense.vision.marker import marker_object_points

    cam = CameraModel.from_intrinsics(600, 600, 320, 240, (), 640, 480, T_WC=np.eye(4))
    rig = Rig(marker=MarkerSpec(T_TM=pose.make(t=[0, 0, -0.05])))
    flip = cv2.Rodrigues(np.array([math.pi, 0.0, 0.0]))[0]
    errs = []
    for k, rv in enumerate(([0.45, 0.1, 0.0], [0.0, -0.4, 0.2], [0.3, 0.35, -0.1])):
        T_CM = pose.make(R=flip @ cv2.Rodrigues(np.array(rv))[0], t=[0.01 * k, -0.01, 0.70])
        o = TorchTracker(cam, mode="marker", rig=rig).update(_supersampled_marker_view(cam, T_CM), 0.0)
        assert o is not None and o.is_good, (k, o and o.reason)
        true = cam.project_camera(pose.apply(T_CM, marker_object_points(0.03)))
        d = o.diagnostics["marker_corners"] - true
        assert 20.0 < o.diagnostics["marker_side_px"] < 30.0
        radial = np.sum(d * (true - true.mean(axis=0)), axis=1) / np.linalg.norm(true - true.mean(axis=0), axis=1)
        errs.append(np.linalg.norm(d, axis=1))
        assert abs(radial.mean()) < 0.05, radial
        # the corners' evidence between the two IPPE solutions: Δχ² = (SSE₂ − SSE₁)/σ²
        sse = []
        for rv_, tv_ in zip(*cv2.solvePnPGeneric(marker_object_points(0.03), o.diagnostics["marker_corners"],
                                                 cam.K, cam.dist, flags=cv2.SOLVEPNP_IPPE_SQUARE)[1:3], strict=True):
            proj = cv2.projectPoints(marker_object_points(0.03), rv_, tv_, cam.K, cam.dist)[0].reshape(-1, 2)
            sse.append(float(np.sum((proj - o.diagnostics["marker_corners"]) ** 2)))
        gap = (max(sse) - min(sse)) / o.diagnostics["corner_sigma_px"] ** 2
        assert o.diagnostics["solution_chi2_gap"] == pytest.approx(gap, rel=1e-3, abs=1e-6)
        assert o.diagnostics["pose_decided_by_corners"] == (gap >= 9.21)
    assert np.max(errs) < 0.15, np.max(errs)
    # head on: ambiguous, not good, with the other IPPE solution, its covariance and the
    # quality it would have apart from the ambiguity
    T_on = pose.make(R=flip @ cv2.Rodrigues(np.array([0.03, 0.0, 0.0]))[0], t=[0.0, 0.0, 0.7])
    o = TorchTracker(cam, mode="marker", rig=rig).update(_supersampled_marker_view(cam, T_on), 0.0)
    assert o is not None and o.reason == "ambiguous" and not o.is_good
    d = o.diagnostics
    assert d["quality_resolved"] >= 0.5 and d["pose_cov_alt"].shape == (6, 6)
    assert not d["pose_decided_by_corners"]  # nor do the corners tell the two apart
    R_a, R_b = o.pose_WT[:3, :3], d["pose_WT_alt"][:3, :3]
    turn = math.degrees(np.linalg.norm(cv2.Rodrigues(R_a.T @ R_b)[0]))
    assert 0.5 < turn < 20.0  # the mirror tilts of a near head-on view
    # the two share the marker's place
    np.testing.assert_allclose((o.pose_WT @ rig.marker.T_TM)[:3, 3], (d["pose_WT_alt"] @ rig.marker.T_TM)[:3, 3], atol=2e-3)


@pytest.mark.parametrize("seed", [3, 4, 7])
def test_a_far_marker_is_tracked(sim_session, seed):
    """gmaw-marker with the camera at 0.7 m (a 26 px marker): most frames good (29 % were,
    the rest ambiguous, with the edge profiles reaching into the bits), each pose within a few
    degrees of the truth and no good frame's axis wrong.  (Seed 7: the noise of so small a
    marker once made the wrong IPPE solution fit twice better than the right, 29° off and
    marked good; a solution that turns farther from the last good frame's than max_jump_deg
    while the other does not is flagged ambiguous.)"""
    root = sim_session("gmaw-marker", seed=seed, duration_s=6.0, camera_distance_m=0.7)
    s = load_session(root)
    obs = track_session(s)
    truth = pd.read_csv(root / "mav0" / "cam0" / "truth.csv")
    truth["t"] = (truth["t_ns"] - s.t0_ns) / 1e9
    tt = truth.set_index("t")
    good = [o for o in obs if o.is_good]
    assert len(good) >= 0.7 * len(truth)
    rot, ang = [], []
    for o in good:
        r = tt.loc[o.t]
        j = int(np.argmin(np.abs(s.truth.t - (r.t_capture_ns - s.t0_ns) / 1e9)))
        rot.append(math.degrees(quat.angle_between(quat.from_matrix(o.pose_WT[:3, :3]), s.truth.q[j])))
        ang.append(abs(math.degrees((o.angle_rad - r.axis_angle_rad + math.pi) % (2 * math.pi) - math.pi)))
    assert np.median(rot) < 2.0 and np.max(rot) < 5.0
    assert np.max(ang) < 5.0


def test_a_split_marker_run_equals_an_unsplit_one(sim_session):
    """The marker tracker's state (its search window, the last good rotation the per-frame turn
    is judged against) saved at points through the pass and restored into new trackers: the
    same observations as the unsplit run (without the state a restart differs here and there)."""
    root = sim_session("gmaw-marker", seed=3, duration_s=6.0, camera_distance_m=0.7)
    s = load_session(root)
    frames = list(s.frames())
    whole = TorchTracker(s.camera, mode="marker", rig=s.rig)
    a, saved = [], {}
    for i, (t, img) in enumerate(frames):
        if i % 7 == 6:
            saved[i] = whole.get_state()
        a.append(whole.update(img, t))
    assert sum(o is not None and o.reason == "ambiguous" for o in a) > 0
    for k, state in saved.items():
        second = TorchTracker(s.camera, mode="marker", rig=s.rig)
        second.set_state(state)
        for oa, (t, img) in zip(a[k:], frames[k:], strict=True):
            ob = second.update(img, t)
            assert (oa is None) == (ob is None), k
            if oa is not None:
                assert (oa.quality, oa.reason) == (ob.quality, ob.reason), k
                np.testing.assert_array_equal(oa.pose_WT, ob.pose_WT)


def test_a_clipped_margin_carries_its_edges_offset():
    """A margin at the sensor's top (the arc's light) clips the step: the half level is low
    and the crossing lies inward of the edge, by less than the crossing-to-clip distance d
    (for a margin up to twice as bright as the sensor's top above the border).  The corners
    stay where the crossings put them; that edge alone carries E[b²] = d²/3, and moving it
    moves its own two corners outward."""
    import cv2

    from weldsense.vision.marker import refine_quad

    rng = np.random.default_rng(11)
    true = np.array([[60.3, 52.7], [121.6, 57.1], [117.2, 118.4], [56.1, 113.9]])  # TL, TR, BR, BL
    ss = 8
    big = np.full((200 * ss, 200 * ss), 220.0, np.float32)
    big[:, int(150 * ss):] = 420.0  # right of the right edge (TR -> BR, edge 1) the light: clipped
    big[:, int(119.4 * ss) : int(150 * ss)] = 420.0
    cv2.fillPoly(big, [np.round((true * ss + 0.5 * (ss - 1)) * 16).astype(np.int32)], 30.0, lineType=cv2.LINE_8, shift=4)
    img = cv2.GaussianBlur(cv2.resize(big, (200, 200), interpolation=cv2.INTER_AREA), (0, 0), 0.8)
    img = np.clip(img + rng.normal(0.0, 2.0, img.shape), 0, 255).astype(np.uint8)
    out, sig, clip, shift = refine_quad(img, true.astype(np.float32))
    assert sig is not None
    assert clip[1] > 0 and clip[0] == clip[2] == clip[3] == 0, clip
    # the right edge's corners drawn in (inward, along -x), by less than d = sqrt(3 E[b²])
    b = true[1:3, 0] - out[1:3, 0]
    assert (b > 0.02).all() and (b < np.sqrt(3.0 * clip[1])).all(), (b, clip[1])
    # the unclipped corners where they were
    assert np.abs(out[[0, 3]] - true[[0, 3]]).max() < 0.15
    # edge 1 moved 1 px outward moves corners 1 and 2 (about +x), not 0 and 3
    s1 = shift[1].reshape(4, 2)
    assert np.abs(s1[[0, 3]]).max() < 1e-9 and (s1[1:3, 0] > 0.9).all()
    # with the margin not taken as clipped the same corners, no offset
    out2, _, clip2, _ = refine_quad(img, true.astype(np.float32), clip_level=256.0)
    np.testing.assert_array_equal(out, out2)
    assert not clip2.any()


def test_a_far_markers_poses_its_corners_cannot_decide_stay_out_of_camera_only_output(sim_session):
    """gmaw-marker seed 5 with the camera at 0.7 m, 14 s: in its last second the good frames lie
    on the marker's other IPPE solution, 6-10° off (31 good frames wrong by more than 5°), which
    fits 3-4x better than the right one on corners biased by a few hundredths of a pixel.  The
    corners' evidence between the two (Δχ² under 9.21) does not decide them; camera-only output
    leaves such frames out (NaN, vision_ok false), so it gives far fewer wrong answers and a
    better work angle than with them."""
    from weldsense import pipeline

    root = sim_session("gmaw-marker", seed=5, duration_s=14.0, camera_distance_m=0.7)
    s = load_session(root)
    obs = track_session(s)
    truth = pd.read_csv(root / "mav0" / "cam0" / "truth.csv")
    t_frame, t_capture = (truth["t_ns"].to_numpy() - s.t0_ns) / 1e9, (truth["t_capture_ns"].to_numpy() - s.t0_ns) / 1e9

    def truth_q(t):  # the truth at the frame's capture time
        tc = t_capture[int(np.argmin(np.abs(t_frame - t)))]
        return s.truth.q[int(np.argmin(np.abs(s.truth.t - tc)))]

    good = [o for o in obs if o.is_good]
    err = np.array([math.degrees(quat.angle_between(quat.from_matrix(o.pose_WT[:3, :3]), truth_q(o.t))) for o in good])
    decided = np.array([o.diagnostics["pose_decided_by_corners"] for o in good])
    assert (err > 5).sum() >= 15  # the wrong frames are there, marked good
    assert (decided & (err > 5)).sum() <= 2
    assert decided.sum() >= 0.15 * len(good)

    def camera_only(observations):
        df = pipeline.process(s, observations=observations, sensors=("vision",)).estimates
        ok = df["vision_ok"].to_numpy(bool)
        t = (df["t_ns"].to_numpy() - s.t0_ns) / 1e9
        q = df[["q_w", "q_x", "q_y", "q_z"]].to_numpy()
        e = [math.degrees(quat.angle_between(q[i], truth_q(t[i]))) for i in np.nonzero(ok)[0]]
        qt = np.array([truth_q(t[i]) for i in np.nonzero(ok)[0]])
        work = df["work_angle_deg"].to_numpy()[ok] - np.degrees(Q.work_angle(qt))
        return np.array(e), math.sqrt(np.mean(work**2)), ok.sum()

    e_out, work_out, n_out = camera_only(obs)
    undecided_too = []
    for o in obs:
        if o is not None and o.diagnostics and "pose_decided_by_corners" in o.diagnostics:
            o = replace(o, diagnostics={**o.diagnostics, "pose_decided_by_corners": True})
        undecided_too.append(o)
    e_all, work_all, n_all = camera_only(undecided_too)
    assert n_out == decided.sum() and n_all == len(good)
    assert (e_out > 5).sum() <= 2 and (e_all > 5).sum() >= 15
    assert work_out < work_all - 0.3, (work_out, work_all)
