"""Silhouette tracker (V3-V9) on tiny hand-made images with exact answers."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from vision_scene import render, side_camera, torch_points
from weldsense.session.model import Rig
from weldsense.vision import GOOD_QUALITY, CameraModel, Observation, TorchTracker, TrackerSettings
from weldsense.vision import kernels as K
from weldsense.vision.silhouette import torch_size_px
from weldsense.vision.sweep import moments_axis, sweep_axis, sweep_axis_py


def _angdiff(a, b):
    return math.degrees((a - b + math.pi) % (2 * math.pi) - math.pi)


# -- V3 denoise ---------------------------------------------------------------------------------
def test_gaussian_weights_match_the_thesis():
    g = K.gaussian_weights(3, 1.5)
    assert g[1, 1] == pytest.approx(0.1478, abs=5e-5)
    for v in (g[0, 1], g[1, 0], g[1, 2], g[2, 1]):
        assert v == pytest.approx(0.1183, abs=5e-5)
    for v in (g[0, 0], g[0, 2], g[2, 0], g[2, 2]):
        assert v == pytest.approx(0.0947, abs=5e-5)
    # OpenCV's blur with the reflect border is the same kernel: an impulse gives it back
    img = np.zeros((7, 7), np.float64)
    img[3, 3] = 1.0
    out = cv2.GaussianBlur(img, (3, 3), 1.5, borderType=cv2.BORDER_REFLECT)
    np.testing.assert_allclose(out[2:5, 2:5], g, atol=1e-12)
    # at the corner the mirrored neighbours add up: centre + 2 edges + corner
    img = np.zeros((5, 5), np.float64)
    img[0, 0] = 1.0
    out = cv2.GaussianBlur(img, (3, 3), 1.5, borderType=cv2.BORDER_REFLECT)
    assert out[0, 0] == pytest.approx(g[1, 1] + 2 * g[0, 1] + g[0, 0], abs=1e-12)


# -- V4 forward differences -------------------------------------------------------------------------
def test_boundary_gradient_is_the_forward_difference_at_the_edge():
    gray = np.full((20, 20), 50, np.uint8)
    gray[:, 10:] = 150
    labels = np.zeros((20, 20), np.int32)
    labels[:, 10:] = 1
    g, inner, outer = K.boundary_gradient(gray, labels, 1, 10, 0, 10, 20)
    assert g == pytest.approx(100.0)  # I(x+1) - I(x) across the step
    assert inner == pytest.approx(150.0) and outer == pytest.approx(50.0)


# -- V8 sweep line and the moments axis -------------------------------------------------------------
def _bar(angle_deg, size=200, length=120, width=14, center=(100.3, 99.6)):
    m = np.zeros((size, size), np.uint8)
    box = cv2.boxPoints((center, (length, width), angle_deg))
    cv2.fillPoly(m, [np.round(box * 16).astype(np.int32)], 255, lineType=cv2.LINE_8, shift=4)
    return m


@pytest.mark.parametrize("angle", [0.0, 0.4, 30.0, 45.0, 89.6, 90.0, 90.5, 135.0, 179.5, 180.0])
def test_sweep_line_on_a_drawn_bar(angle):
    m = _bar(angle)
    M = cv2.moments(m, True)
    cx, cy = M["m10"] / M["m00"], M["m01"] / M["m00"]
    th, fmin, counts = sweep_axis(m, 255, cx, cy, 100.0)
    # undirected axis angle in (-90, 90]; the rasterised bar is good to a degree
    assert abs(((math.degrees(th) - angle + 90) % 180) - 90) < 1.0
    assert fmin == pytest.approx(14.0, abs=2.5)  # the minimum count is the bar's width
    assert counts.shape == (120,) and np.all(np.isfinite(counts))
    th_py, fmin_py, counts_py = sweep_axis_py(m, 255, cx, cy, 100.0)
    assert th == pytest.approx(th_py, abs=1e-9)
    np.testing.assert_allclose(counts, counts_py, atol=1e-9)
    tm, length, width = moments_axis(M["m00"], M["mu20"], M["mu02"], M["mu11"])
    assert abs(((math.degrees(tm) - angle + 90) % 180) - 90) < 1.0
    assert length == pytest.approx(120, rel=0.03) and width == pytest.approx(14, rel=0.12)


def test_sweep_line_exact_on_axis_aligned_bars():
    for angle, want in ((0.0, 0.0), (90.0, 90.0)):
        m = _bar(angle, center=(100.0, 100.0), length=121, width=15)
        th, _, _ = sweep_axis(m, 255, 100.0, 100.0, 100.0)
        assert math.degrees(th) == pytest.approx(want, abs=1e-6)


def test_sweep_line_on_empty_mask_is_nan():
    th, fmin, counts = sweep_axis(np.zeros((50, 50), np.uint8), 255, 25.0, 25.0, 20.0)
    assert math.isnan(th) and np.all(counts == 0)


# -- the tracker on synthetic side views ---------------------------------------------------------------
@pytest.fixture()
def cam():
    return side_camera()


def _run(cam, frames, settings=None, fps=30.0):
    tr = TorchTracker(cam, mode="silhouette", rig=Rig(), settings=settings)
    return tr, [tr.update(img, k / fps) for k, (img, _) in enumerate(frames)]


@pytest.mark.parametrize("color", [False, True])
@pytest.mark.parametrize("seed", [0, 1])
def test_axis_and_tip_on_clean_views(cam, color, seed):
    rng = np.random.default_rng(seed)
    frames = [render(cam, (0.03 + 0.001 * k, 0, 0.003), 10 + 15 * math.sin(k / 5 + seed), rng=rng, color=color)
              for k in range(12)]
    _, obs = _run(cam, frames)
    for o, (_, truth) in zip(obs, frames, strict=True):
        assert isinstance(o, Observation) and o.is_good
        assert abs(_angdiff(o.angle_rad, truth["angle_rad"])) < 0.1
        assert np.hypot(*(o.tip_uv - truth["tip_uv"])) < 0.7
        assert o.axis_uv @ (truth["tip_uv"] - truth["tail_uv"]) > 0  # tail -> tip
        assert o.angle_rad == pytest.approx(math.atan2(o.axis_uv[1], o.axis_uv[0]))
        # tip on the side plane y = 0 from the ray through the tip pixel
        assert o.tip_W is not None and abs(o.tip_W[1]) < 1e-12
        assert np.all(np.isfinite([o.quality, *o.tip_uv, *o.tail_uv]))
        d = o.diagnostics
        for k in ("moments_angle_rad", "sweep_angle_rad", "edges_angle_rad"):
            assert abs(_angdiff(d[k], truth["angle_rad"])) < 0.5


def test_tip_W_is_the_true_point_on_the_side_plane(cam):
    img, truth = render(cam, (0.05, 0.0, 0.003), 15.0)
    o = TorchTracker(cam, rig=Rig()).update(img, 0.0)
    p = cam.project(o.tip_W[None])[0]
    np.testing.assert_allclose(p, o.tip_uv, atol=1e-6)
    assert np.linalg.norm(o.tip_W - np.array([0.05, 0.0, 0.003])) < 1e-3


def test_bright_torch_on_dark_background(cam):
    frames = [render(cam, (0.04, 0, 0.003), 12.0 + k, bg=40, torch=200, plate=90, rng=np.random.default_rng(k))
              for k in range(5)]
    _, obs = _run(cam, frames)
    for o, (_, truth) in zip(obs, frames, strict=True):
        assert o.is_good and o.diagnostics["polarity"] == "bright"
        assert abs(_angdiff(o.angle_rad, truth["angle_rad"])) < 0.1


def test_clutter_glove_rod_and_glare_do_not_steal_the_track(cam):
    def clutter(big, ss):
        # a glove: a wide dark ellipse near the top; a filler rod: a thin line; glare: a bright disc
        cv2.ellipse(big, (240 * ss, 60 * ss), (60 * ss, 45 * ss), 20, 0, 360, 80.0, -1)
        cv2.line(big, (380 * ss, 200 * ss), (560 * ss, 330 * ss), 60.0, 2 * ss)
        cv2.circle(big, (420 * ss, 120 * ss), 18 * ss, 255.0, -1)

    frames = [render(cam, (0.03, 0, 0.003), 14.0 + 0.5 * k, extra=clutter, rng=np.random.default_rng(k))
              for k in range(6)]
    _, obs = _run(cam, frames)
    for o, (_, truth) in zip(obs, frames, strict=True):
        assert o is not None
        err = abs(_angdiff(o.angle_rad, truth["angle_rad"]))
        assert err < 0.3 or not o.is_good


@pytest.mark.parametrize("fps", [30.0, 60.0])
def test_a_torch_split_by_a_highlight_is_not_half_a_torch(cam, fps):
    """A glossy body's highlight, as bright as the background, runs along one side of it:
    the dark part left is a straight bar of 65 % of the width, off the axis by a sixth of it
    — still within the calibration's width range.  While the torch is tracked at its full
    width that bar is flagged; once it has been lost that long (``max_lost_s``, a time: 10
    frames at 30 fps, 20 at 60) the bar is judged as a torch found again, and its width
    becomes the usual one."""
    tip_W, travel = (0.03, 0.0, 0.003), 15.0

    def highlight(big, ss):
        tip, tail = torch_points(tip_W, travel)
        a = (tip - tail) / np.linalg.norm(tip - tail)
        n = np.array([-a[2], 0.0, a[0]])
        quad = np.vstack([tail + 0.011 * n, tip + 0.011 * n, tip + 0.003 * n, tail + 0.003 * n])
        uv = cam.project(quad) * ss + 0.5 * (ss - 1)
        cv2.fillPoly(big, [np.round(uv * 8).astype(np.int32)], 190.0, lineType=cv2.LINE_8, shift=3)

    rng = np.random.default_rng(4)
    k = math.ceil(TrackerSettings.max_lost_s * fps) - 1  # frames after the last good one still within it
    assert k == round(10 * fps / 30.0)
    whole = [render(cam, tip_W, travel, rng=rng) for _ in range(6)]
    split = [render(cam, tip_W, travel, rng=rng, extra=highlight) for _ in range(k + 6)]
    tr, obs = _run(cam, whole + split, fps=fps)
    assert all(o.is_good for o in obs[:6])
    w_exp = torch_size_px(cam, Rig())[2]
    for o in obs[6:]:
        assert o is not None and 0.55 * w_exp < o.diagnostics["width_px"] < 0.7 * obs[5].diagnostics["width_px"]
    half = obs[6 : 6 + k]
    assert not any(o.is_good for o in half), [o.reason for o in half]
    assert all(o.reason == "occlusion" for o in half)
    # found again after the loss: good, and its width the usual one from then on
    assert all(o.is_good for o in obs[6 + k :]), [o.reason for o in obs[6 + k :]]


def test_flash_smoke_and_occlusion_are_flagged(cam):
    rng = np.random.default_rng(3)
    clean = [render(cam, (0.03, 0, 0.003), 15.0, rng=rng) for _ in range(4)]
    tr, obs = _run(cam, clean)
    assert all(o.is_good for o in obs)
    img, truth = render(cam, (0.03, 0, 0.003), 15.0, rng=rng)
    flash = np.clip(img.astype(float) * 2.5 + 160, 0, 255).astype(np.uint8)
    o = tr.update(flash, 1.0)
    assert o is None or (not o.is_good and o.reason in ("flash", "not_found", "smoke"))
    smoke, _ = render(cam, (0.03, 0, 0.003), 15.0, rng=rng, contrast=0.25, blur=2.5)
    o = tr.update(smoke, 1.1)
    assert o is None or not o.is_good

    def hand(big, ss):  # a dark hand over the torch's lower half
        cv2.ellipse(big, (300 * ss, 260 * ss), (70 * ss, 60 * ss), 0, 0, 360, 30.0, -1)

    occ, truth = render(cam, (0.03, 0, 0.003), 15.0, rng=rng, extra=hand)
    o = tr.update(occ, 1.2)
    assert o is None or not o.is_good or abs(_angdiff(o.angle_rad, truth["angle_rad"])) < 1.0


def test_a_torch_found_again_turned_after_flagged_frames_is_good_again(cam):
    """The per-frame jump limit holds between good frames only: a torch that turned by more
    than max_jump_deg while its frames were flagged (here smoke, still found where it was) is
    good again on its first clear frame — measured from the last good frame's angle, it was
    flagged as features lost on every frame after (the fallback to the other grey levels is
    off, so the smoke frames stay flagged)."""
    rng = np.random.default_rng(11)
    s = TrackerSettings(normalize_fallback=False)
    clean = [render(cam, (0.03, 0, 0.003), 5.0, rng=rng) for _ in range(4)]
    smoky = [render(cam, (0.03, 0, 0.003), 5.0 + 4.0 * k, rng=rng, contrast=0.3, blur=2.0) for k in range(1, 6)]
    after = [render(cam, (0.03, 0, 0.003), 25.0, rng=rng) for _ in range(4)]
    tr, obs = _run(cam, clean + smoky + after, settings=s)
    assert all(o.is_good for o in obs[:4])
    assert all(o is not None and not o.is_good for o in obs[4:9])  # flagged, and still found
    assert s.max_jump_deg < 20.0
    for o, (_, truth) in zip(obs[9:], after, strict=True):
        assert o.is_good, (o.reason, o.quality)
        assert abs(_angdiff(o.angle_rad, truth["angle_rad"])) < 0.3


def test_usual_values_just_learned_yield_to_a_steady_run_of_smoke_flags(cam):
    """Frames flagged smoke against the usual contrast and sharpness alone, the usual values
    taught by only 4 good frames (as just after a switch of grey levels): where the frames
    drift (smoke thins and thickens) they stay flagged however long it lasts; where they hold
    one level for smoke_relearn_frames frames, that level is learned as the usual one and the
    frames after are good (and right).  Usual values taught by more frames than that stand:
    the same steady run stays flagged (real smoke holds a level while it is thickest)."""
    rng = np.random.default_rng(12)
    s = TrackerSettings(normalize_fallback=False)
    clean = [render(cam, (0.03, 0, 0.003), 5.0, rng=rng) for _ in range(4)]
    drifting = [render(cam, (0.03, 0, 0.003), 5.0, rng=rng, contrast=float(c), blur=2.0)
                for c in rng.uniform(0.2, 0.45, 3 * s.smoke_relearn_frames)]
    _, obs = _run(cam, clean + drifting, settings=s)
    assert all(o.is_good for o in obs[:4])
    assert all(o is not None and not o.is_good and o.reason == "smoke" for o in obs[4:])
    n = s.smoke_relearn_frames
    steady = [render(cam, (0.03, 0, 0.003), 5.0, rng=rng, contrast=0.3, blur=2.0) for _ in range(4 * n)]
    _, obs = _run(cam, clean + steady, settings=s)
    assert all(o is not None and not o.is_good and o.reason == "smoke" for o in obs[4 : 4 + n])
    # good again once the run has held its level for n frames (the run's noise may put the
    # first window's spread just over smoke_steady_cv): within 2 n, and good from then on
    first = next(k for k in range(4, len(obs)) if obs[k].is_good)
    assert first <= 4 + 2 * n
    for o, (_, truth) in zip(obs[first:], steady[first - 4 :], strict=True):
        assert o.is_good, (o.reason, o.quality)
        assert abs(_angdiff(o.angle_rad, truth["angle_rad"])) < 0.5
    longer = [render(cam, (0.03, 0, 0.003), 5.0, rng=rng) for _ in range(n + 2)]
    _, obs = _run(cam, longer + steady, settings=s)
    assert all(o.is_good for o in obs[: n + 2])
    assert all(o is not None and not o.is_good and o.reason == "smoke" for o in obs[n + 2 :])


@pytest.mark.parametrize("frame", [
    np.full((480, 640), 128, np.uint8),
    np.zeros((480, 640, 3), np.uint8),
    np.zeros((0, 0), np.uint8),
    np.full((480, 640), np.nan),
])
def test_constant_empty_and_nan_frames_give_none(cam, frame):
    tr = TorchTracker(cam, rig=Rig())
    assert tr.update(frame, 0.0) is None
    assert tr.last_reason == "not_found"


def test_without_camera_pose_the_tracker_still_works():
    cam0 = side_camera()
    cam = CameraModel(K=cam0.K, dist=cam0.dist, width=640, height=480)  # no T_WC
    frames = [render(cam0, (0.03, 0, 0.003), 15.0, rng=np.random.default_rng(k)) for k in range(4)]
    _, obs = _run(cam, frames)
    for o, (_, truth) in zip(obs, frames, strict=True):
        assert o is not None and o.tip_W is None
        assert abs(_angdiff(o.angle_rad, truth["angle_rad"])) < 0.2


def test_state_roundtrip_split_equals_unsplit(cam):
    rng = np.random.default_rng(7)
    frames = [render(cam, (0.03 + 0.0005 * k, 0, 0.003), 12 + k * 0.7, rng=rng) for k in range(10)]
    _, whole = _run(cam, frames)
    tr1 = TorchTracker(cam, rig=Rig())
    first = [tr1.update(img, k / 30) for k, (img, _) in enumerate(frames[:5])]
    tr2 = TorchTracker(cam, rig=Rig())
    tr2.set_state(tr1.get_state())
    second = [tr2.update(img, (k + 5) / 30) for k, (img, _) in enumerate(frames[5:])]
    for a, b in zip(whole, first + second, strict=True):
        assert a.angle_rad == pytest.approx(b.angle_rad, abs=1e-12)
        np.testing.assert_allclose(a.tip_uv, b.tip_uv, atol=1e-9)
        assert a.quality == b.quality


def test_otsu_option_and_settings(cam):
    frames = [render(cam, (0.03, 0, 0.003), 15.0, rng=np.random.default_rng(k)) for k in range(3)]
    _, obs = _run(cam, frames, TrackerSettings(threshold="otsu", polarity="dark", roi=False))
    for o, (_, truth) in zip(obs, frames, strict=True):
        assert o is not None and abs(_angdiff(o.angle_rad, truth["angle_rad"])) < 0.3
    assert GOOD_QUALITY == 0.5


def test_public_names():
    import weldsense as ws
    from weldsense.geometry.camera import CameraModel as GeoCamera

    assert ws.vision.CameraModel is GeoCamera
    assert callable(ws.vision.track_session) and callable(ws.vision.observations_to_frame)
    with pytest.raises(Exception, match="vision mode"):
        TorchTracker(side_camera(), mode="laser")


def test_label_stats_match_opencv():
    rng = np.random.default_rng(4)
    mask = (cv2.GaussianBlur(rng.random((90, 130)).astype(np.float32), (0, 0), 2.0) > 0.52).astype(np.uint8) * 255
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8, ltype=cv2.CV_32S)
    assert n > 5
    out = np.zeros((n, 10), np.int64)
    mom = np.zeros((n, 6))
    K.label_stats(labels, n, out, mom)
    np.testing.assert_array_equal(out[1:, :5], stats[1:, :5])
    for k in range(1, n):
        # bit for bit what the per-component kernel gives for the label's box ...
        assert tuple(mom[k]) == K.component_moments(labels, k, *out[k, :4])
        # ... and OpenCV's moments of that label
        M = cv2.moments((labels == k).astype(np.uint8), True)
        np.testing.assert_allclose(mom[k, :3], (M["m00"], M["m10"] / M["m00"], M["m01"] / M["m00"]), rtol=1e-12)
        np.testing.assert_allclose(mom[k, 3:], (M["mu20"], M["mu02"], M["mu11"]), rtol=1e-9, atol=1e-6)


def test_the_cut_of_the_morphed_grey_levels_is_the_morphology_of_the_cut(cam):
    """V6 on the grey levels once per search, then each threshold a cut: the very mask that
    cutting first and opening (ellipse) then closing (cross) the binary image gives."""
    img, _ = render(cam, (0.04, 0, 0.003), 14.0, rng=np.random.default_rng(8), noise=6.0)
    impl = TorchTracker(cam, rig=Rig())._impl
    impl.update(img, 0.0)  # the first frame: a full-frame search fills the segmentation image
    assert impl.keep is not None  # (the plate's removal is part of the comparison)
    H, W = img.shape[:2]
    for width, (x0, y0, w, h) in [(None, (0, 0, W, H)), (None, (W // 3, 17, W // 3 + 1, H // 2)), (40.0, (0, 0, W, H))]:
        if width:
            impl._set_open_kernel(width)  # a wider torch's larger ellipse
            assert impl._ellipse.shape[0] > 5
        impl._n_search += 1  # a new search (its region, its kernel): its morphology is made anew
        seg = impl._seg[y0 : y0 + h, x0 : x0 + w]
        keep = impl.keep[y0 : y0 + h, x0 : x0 + w]
        for pol in ("dark", "bright"):
            for thr in (-1.0, 0.0, 44.5, 90.0, 121.7, 150.0, 254.9, 255.0):
                cut = cv2.THRESH_BINARY_INV if pol == "dark" else cv2.THRESH_BINARY
                _, want = cv2.threshold(seg, thr, 255, cut)
                want = cv2.morphologyEx(want, cv2.MORPH_OPEN, impl._ellipse, borderType=cv2.BORDER_REPLICATE)
                want = cv2.morphologyEx(want, cv2.MORPH_CLOSE, impl._cross, borderType=cv2.BORDER_REPLICATE) & keep
                impl._segment(x0, y0, w, h, pol, thr)
                np.testing.assert_array_equal(impl._mask[y0 : y0 + h, x0 : x0 + w], want, err_msg=f"{pol} {thr}")


def test_frame_photometry_matches_numpy():
    rng = np.random.default_rng(5)
    img = rng.integers(0, 256, (480, 640, 3)).astype(np.uint8)
    for frame, sub in ((img, img[::8, ::8, 1]), (img[:, :, 2].copy(), img[::8, ::8, 2])):
        mean, sat = K.frame_photometry(frame, 8, 1, 250)
        assert mean == pytest.approx(float(sub.mean()), rel=1e-12)
        assert sat == pytest.approx(np.count_nonzero(sub >= 250) / sub.size, rel=1e-12)


def test_tip_world_matches_ray_plane(cam):
    from weldsense.vision.plane import ray_plane_y0
    from weldsense.vision.silhouette import SilhouetteTracker

    tr = SilhouetteTracker(cam, rig=Rig())
    for uv in ((100.0, 50.0), (320.5, 240.25), (600.0, 400.0)):
        np.testing.assert_allclose(tr._tip_world(uv), ray_plane_y0(cam, uv), atol=1e-12)


def test_scalar_projection_matches_the_camera_model():
    """SilhouetteTracker._project (floats, per frame) against CameraModel.project (cv2) through
    a strongly distorting lens with tangential terms, over points across the frame."""
    from weldsense.vision.silhouette import SilhouetteTracker

    lens = side_camera(dist=(-0.25, 0.07, 0.0003, 0.0009, -0.0064))
    tr = SilhouetteTracker(lens, rig=Rig())
    rng = np.random.default_rng(4)
    P = np.column_stack([rng.uniform(-0.15, 0.15, 50), rng.uniform(-0.05, 0.05, 50), rng.uniform(0.0, 0.2, 50)])
    want = lens.project(P)
    got = np.array([tr._project(p) for p in P])
    np.testing.assert_allclose(got, want, atol=1e-6)


def test_glare_kernels_match_numpy():
    rng = np.random.default_rng(6)
    img = rng.integers(200, 256, (60, 80, 3)).astype(np.uint8)
    for step in (1, 3):
        sub = img[5:50:step, 7:70:step]
        sat = (sub >= 250).all(axis=2)
        n, u, v = K.saturated_centroid(img, 7, 5, 70, 50, 250, step)
        ys, xs = np.nonzero(sat)
        assert n == sat.sum()
        assert u == pytest.approx(7 + step * xs.mean(), abs=1e-9) and v == pytest.approx(5 + step * ys.mean(), abs=1e-9)
    g = img[:, :, 1].copy()
    for frame, ch in ((img, 1), (g, 0)):
        for lvl in (250, 256):
            want = bool((g[5:50:2, 7:70:2] >= lvl).any())
            assert K.any_at_least(frame, 7, 5, 70, 50, lvl, ch, 2) == want


def test_boundary_gradient_row_step_keeps_the_means():
    gray = np.full((40, 20), 50, np.uint8)
    gray[:, 10:] = 150
    labels = np.zeros((40, 20), np.int32)
    labels[:, 10:] = 1
    for step in (1, 2, 3):
        g, inner, outer = K.boundary_gradient(gray, labels, 1, 10, 0, 10, 40, step)
        assert g == pytest.approx(100.0) and inner == pytest.approx(150.0) and outer == pytest.approx(50.0)


def test_tip_under_glare_is_placed_at_the_glare_centre_and_flagged(cam):
    """A saturated disc (the arc's glare) centred on the torch's end hides it: the tip is then
    the disc's centre projected on the axis (the arc column's luminance peaks at the
    electrode), never tip-good, with σ >= glare_tip_sigma_px."""
    rng = np.random.default_rng(8)
    tip_W = (0.03, 0.0, 0.003)
    clean = [render(cam, tip_W, 15.0 + 0.3 * k, rng=rng) for k in range(5)]
    tr, obs = _run(cam, clean)
    assert all(o.is_good for o in obs)

    def glare(big, ss, uv):
        cv2.circle(big, (int(round(uv[0] * ss)), int(round(uv[1] * ss))), 11 * ss, 255.0, -1)

    for k in range(5):
        _, truth = render(cam, tip_W, 16.5 + 0.3 * k)
        uv = truth["tip_uv"] + np.array([0.0, -1.5])  # a little above the end, toward the torch
        img, truth = render(cam, tip_W, 16.5 + 0.3 * k, rng=rng, noise=0.5, extra=lambda b, s, uv=uv: glare(b, s, uv))
        o = tr.update(img, 1.0 + k / 30)
        assert o is not None and o.diagnostics["glare_at_tip"]
        d = o.diagnostics
        assert d["tip_source"] == "glare" and d["tip_quality"] <= 0.3
        assert d["tip_sigma_px"] >= TrackerSettings().glare_tip_sigma_px and not o.tip_is_good
        # on the axis, at the disc centre's projection on it (the work surface is further on)
        e = o.axis_uv
        assert abs((uv - o.tip_uv) @ e) < 0.6
        assert abs((o.tip_uv - uv) @ np.array([-e[1], e[0]])) < 1.5  # the disc's centre is ~1 px off the axis


@pytest.mark.parametrize("level", [120, 230])
def test_tip_sigma_is_honest_with_an_electrode(cam, level):
    """A 5 mm electrode (r 1.2 mm, 1.2 mm ground point) beyond the body, darker or brighter
    than the background (another renderer than the simulator's): wherever the tracker puts
    the tip, it is within 3 of its own σ, and a tip-good tip within 3 px (Observation.tip_is_good)."""
    rng = np.random.default_rng(level)
    for k in range(10):
        img, truth = render(cam, (0.03 + 0.001 * k, 0, 0.003), 12 + 6 * math.sin(k / 4), rng=rng,
                            electrode=(0.005, 0.0012, 0.0012, level))
        if k == 0:
            tr = TorchTracker(cam, rig=Rig())
        o = tr.update(img, k / 30)
        assert o is not None and o.is_good
        err = float(np.hypot(*(o.tip_uv - truth["tip_uv"])))
        assert err <= 3.0 * o.diagnostics["tip_sigma_px"]
        assert not o.tip_is_good or err <= 3.0


@pytest.mark.parametrize("stick, height", [(0.014, 0.005), (0.010, 0.010)])
def test_an_unseen_electrode_puts_the_tip_mid_way_along_its_possible_stick_out(cam, stick, height):
    """A long electrode of the plate's own grey, its end seen against the plate's top face
    (unresolved): the tip is not left at the body's end, a whole stick-out short, under the σ of
    a stick-out uniform over [0, l] — it is placed at that interval's middle, so it lies within
    the interval's half-width √3 σ of the truth (the old placement, 14 px short under σ 6.5 px,
    fails the first case)."""
    rng = np.random.default_rng(21)
    tr = TorchTracker(cam, rig=Rig())
    placed = 0
    for k in range(8):
        img, truth = render(cam, (0.03 + 0.001 * k, 0, height), 12 + 4 * math.sin(k / 3), rng=rng,
                            electrode=(stick, 0.0012, 0.0012, 120))
        o = tr.update(img, k / 30)
        assert o is not None and o.is_good
        d = o.diagnostics
        if d["tip_source"] != "rod" or d["tip_quality"] != 0.5:
            continue
        placed += 1
        along = float((o.tip_uv - truth["tip_uv"]) @ o.axis_uv)
        assert abs(along) <= math.sqrt(3.0) * d["tip_sigma_px"], (along, d["tip_sigma_px"])
        assert not o.tip_is_good
    assert placed >= 6


def _rim_scene(stick_px, level, ss=8, sigma=1.5, r_e=1.4):
    """A lit body (bright half, shaded half, 14 px wide) ending at row 25 and an electrode of
    ``stick_px`` px and grey ``level`` beyond it on a 120 grey background, blurred like the
    tracker's image (pixel-index coordinates: pixel i's centre at i)."""
    H = W = 60
    yy, xx = (np.mgrid[0 : H * ss, 0 : W * ss] + 0.5) / ss - 0.5
    big = np.full((H * ss, W * ss), 120.0, np.float32)
    body = (yy < 25.0) & (np.abs(xx - 30.0) < 7.0)
    big[body & (xx < 30.0)], big[body & (xx >= 30.0)] = 150.0, 90.0
    big[(yy >= 25.0) & (yy < 25.0 + stick_px) & (np.abs(xx - 30.0) < r_e)] = level
    img = cv2.resize(big, (W, H), interpolation=cv2.INTER_AREA)
    return cv2.GaussianBlur(img, (0, 0), sigma, borderType=cv2.BORDER_REFLECT).astype(np.float32)


@pytest.mark.parametrize("short", [0.0, 1.5, 2.5])
def test_an_electrode_half_hidden_by_the_body_rim_is_still_measured(short):
    """The body's end found ``short`` px before it is: its blurred rim keeps the side samples on
    the lit and shaded body (contrast ≤ −thr) over the electrode's first px, so only 2–3 px of a
    4 px electrode stand above the threshold — less than its diameter.  Counted from where the
    rim lets go, the electrode is measured (to its end, within half a px); without an electrode
    nothing is."""
    sigma, r_e, thr = 1.5, 1.4, 4.0
    prof = np.zeros(400)

    def end(img):
        return K.electrode_end(img, 30.0, 25.0 - short, 0.0, 1.0, 1.0, 0.0, 15.0, 0.7 * r_e, r_e + 2 * sigma + 0.5, thr,
                               2 * sigma, 2 * r_e, prof, 0.0)

    s, strict = end(_rim_scene(4.0, 135.0))
    assert abs(s - (4.0 + short)) <= 0.5, s
    assert not strict  # it needed the rim's share: a sighting, not a track point
    assert end(_rim_scene(0.0, 135.0))[0] == 0.0
    # a clear electrode stands above the threshold over its diameter on its own
    s, strict = end(_rim_scene(8.0, 170.0))
    assert abs(s - (8.0 + short)) <= 0.5 and strict


def test_the_learned_tip_distance_follows_the_electrode_once_seen(cam):
    """The distance from the silhouette's end to the tip is learned from the body's end while no
    electrode was seen; the first electrode seen replaces it (not blended with the body's
    values, which would leave it short by most of the stick-out), and body-only ends after
    that are not mixed in."""
    from weldsense.vision.silhouette import SilhouetteTracker

    tr = SilhouetteTracker(cam, rig=Rig())
    diag = dict(contrast=100.0, edge_gradient=20.0, width_px=28.0, frame_mean=120.0, axis_level=45.0,
                centroid_uv=(300.0, 200.0), threshold=80.0, score=1.0, edge_fit_rms_px=0.2)

    def learn(rod, seen):
        tr._learn(diag, 1.3, (300.0, 300.0), (300.0, 300.0 + rod), (250.0, 100.0), 200.0, None, 1, rod, seen)

    for _ in range(4):
        learn(50.0, False)
    assert tr.state.tip_offset == pytest.approx(50.0) and not tr.state.tip_elec
    learn(58.0, True)
    assert tr.state.tip_offset == pytest.approx(58.0) and tr.state.tip_elec
    learn(50.0, False)
    assert tr.state.tip_offset == pytest.approx(58.0)
    learn(59.0, True)  # later electrode ends are averaged in at the tracking rate
    a4 = 4.0 * tr.s.reference_rate
    assert tr.state.tip_offset == pytest.approx((1 - a4) * 58.0 + a4 * 59.0)


def test_electrode_geometry_from_settings_then_rig_then_process():
    """The tip's electrode: the settings where set, else weld.yaml's torch.electrode, else the
    process's usual (a GMAW wire is thinner than a tungsten and has no ground point)."""
    from weldsense.session.model import ElectrodeSpec, Rig
    from weldsense.vision.settings import ELECTRODE_DEFAULTS, TrackerSettings, electrode_geometry

    assert electrode_geometry(TrackerSettings(), Rig(process="GMAW")) == ELECTRODE_DEFAULTS["GMAW"]
    assert electrode_geometry(TrackerSettings(), None) == ELECTRODE_DEFAULTS["GTAW"]
    rig = Rig(process="GTAW", electrode=ElectrodeSpec(radius_m=0.0008, point_m=None, stickout_max_m=0.01))
    assert electrode_geometry(TrackerSettings(), rig) == (0.0008, ELECTRODE_DEFAULTS["GTAW"][1], 0.01)
    assert electrode_geometry(TrackerSettings(electrode_point_m=0.0), rig) == (0.0008, 0.0, 0.01)


def test_a_glove_over_one_end_does_not_turn_the_axis(cam):
    """A glove's edge over the handle widens the torch's outline near one end: the edge fit
    over the middle turns by a third of a degree while staying within the straightness
    tolerance; the clear half's fit keeps the axis (tracked torch only)."""
    tip_W, travel, r_px = (0.03, 0, 0.003), 12.0, 15.2
    tip, tail = torch_points(tip_W, travel)
    uv_tip, uv_tail = cam.project(np.vstack([tip, tail]))
    length = np.linalg.norm(uv_tip - uv_tail)
    e = (uv_tip - uv_tail) / length
    n = np.array([-e[1], e[0]])

    def glove(big, ss):
        # a dark wedge along one edge from 10 % to 45 % of the way to the tip, 0 -> 4 px proud
        s = np.linspace(0.10, 0.45, 30)
        outer = [uv_tail + si * length * e + (r_px + 4.0 * (si - 0.10) / 0.35) * n for si in s]
        inner = [uv_tail + si * length * e + (r_px - 3.0) * n for si in s[::-1]]
        cv2.fillPoly(big, [np.round(np.array(outer + inner) * ss * 8).astype(np.int32)], 45.0, lineType=cv2.LINE_8, shift=3)

    rng = np.random.default_rng(8)
    frames = [render(cam, tip_W, travel, rng=rng) for _ in range(3)]
    frames += [render(cam, tip_W, travel, rng=rng, extra=glove) for _ in range(4)]
    _, obs = _run(cam, frames)
    for o, (_, truth) in zip(obs[3:], frames[3:], strict=True):
        assert o.is_good
        assert abs(_angdiff(o.angle_rad, truth["angle_rad"])) < 0.15  # the whole middle's fit: 0.33°


def test_a_glove_darkening_to_the_torch_is_cut_off_nearer_the_torch_level(cam):
    """Tracking at a learned threshold, the glove over the handle darkens past it (as under the
    arc's glow, or a shadow): the torch and the glove merge at that threshold.  When the ROI's
    histogram offers no cut between them either (emulated: its cuts kept above the glove's
    level, as when the small torch makes no peak of its own), a cut nearer the torch's own
    level separates them again — the control without those cuts stays merged (flagged)."""
    tip_W, travel = (0.03, 0, 0.003), 12.0
    tip, tail = torch_points(tip_W, travel)
    uv_tip, uv_tail = cam.project(np.vstack([tip, tail]))
    c = uv_tail + 0.55 * (uv_tip - uv_tail)

    def glove(level):
        def draw(big, ss):
            cv2.ellipse(big, (int(c[0] * ss), int(c[1] * ss)), (40 * ss, 28 * ss), 0, 0, 360, float(level), -1)
        return draw

    def run(own_level_cuts):
        rng = np.random.default_rng(4)
        tr = TorchTracker(cam, mode="silhouette", rig=Rig())
        impl = tr._impl
        histogram_cuts = impl._thresholds
        if not own_level_cuts:
            impl._own_level_cuts = lambda lv: []
        out = []
        for k in range(12):
            if k == 6:  # the glove darkens past the learned threshold; no histogram cut below it
                impl._thresholds = lambda lv, pol, *a: [t for t in histogram_cuts(lv, pol, *a) if t > 100.0]
            img, truth = render(cam, tip_W, travel + 0.2 * k, rng=rng, extra=glove(140 if k < 6 else 68))
            out.append((tr.update(img, k / 30.0), truth))
        return out

    fixed, control = run(True), run(False)
    length = np.median([o.diagnostics["length_px"] for o, _ in fixed[:6]])
    for o, truth in fixed:
        assert o.is_good and abs(_angdiff(o.angle_rad, truth["angle_rad"])) < 0.3
        assert abs(o.diagnostics["length_px"] - length) < 3.0  # the torch below the glove, not both
    assert all(o.is_good for o, _ in control[:6]) and not any(o.is_good for o, _ in control[6:])
    assert all(o.diagnostics["length_px"] > 1.2 * length for o, _ in control[6:])  # merged with the glove


def test_the_arc_at_the_end_of_a_long_cup_is_seen(cam):
    """A cup longer than the body is wide (70 mm beyond a 20 mm wide body) puts the arc
    farther from the dark silhouette's end than the window searched around it; the glare is
    also looked for at the tip the learned distance beyond, so the tip is placed on the arc
    instead of at the learned distance from an end the glow may have moved."""
    tip_W, travel = (0.03, 0, 0.004), 12.0
    tip, _ = torch_points(tip_W, travel)
    uv_tip = cam.project(tip[None])[0]

    def arc(big, ss):
        cv2.circle(big, (int(uv_tip[0] * ss), int((uv_tip[1] + 2) * ss)), 16 * ss, 400.0, -1)

    rng = np.random.default_rng(5)
    tr = TorchTracker(cam, mode="silhouette", rig=Rig())
    for k in range(10):
        img, truth = render(cam, tip_W, travel, rng=rng, electrode=(0.07, 0.006, 0.0, 150), extra=arc if k >= 5 else None)
        o = tr.update(img, k / 30.0)
        if k >= 5:
            d = o.diagnostics
            assert d["glare_at_tip"] and d["tip_source"] == "glare", d["tip_source"]
            assert np.hypot(*(o.tip_uv - truth["tip_uv"])) < 2.5  # the arc's centre is 2 px below the tip


# -- how a session was seen ------------------------------------------------------------------------
def _obs(quality, reason="", width=28.0):
    z = np.zeros(2)
    return Observation(0.0, np.array([0.0, 1.0]), math.pi / 2, z, z, quality=quality, reason=reason,
                       diagnostics={"width_px": width})


def test_frame_quality_counts_each_flag_and_warns_when_vision_barely_follows():
    from weldsense.vision.offline import frame_quality

    # 40 frames: 30 good, 6 occluded, 2 flashes, 2 not found (given as (stamp, None) pairs)
    obs = [_obs(0.9)] * 30 + [_obs(0.3, "occlusion")] * 6 + [_obs(0.05, "flash")] * 2
    q = frame_quality([(k, o) for k, o in enumerate(obs)] + [(38, None), (39, None)], 40, 28.0)
    assert q["frames"] == 40 and q["good_pct"] == pytest.approx(75.0) and q["found_pct"] == pytest.approx(95.0)
    assert q["flagged_pct"] == pytest.approx({"occlusion": 15.0, "flash": 5.0, "not_found": 5.0})
    assert list(q["flagged_pct"])[0] == "occlusion" and q["warning"] is None
    # 2 good frames of 40, the rest narrower than the expected width: the warning names the
    # flag, the widths and the setting to check
    few = [_obs(0.9)] * 2 + [_obs(0.3, "occlusion", width=11.0)] * 38
    q = frame_quality(few, 40, 28.0)
    assert q["good_pct"] == pytest.approx(5.0) and q["width_px_median"] == pytest.approx(11.0)
    assert "occlusion (95 %)" in q["warning"] and "11 px" in q["warning"] and "28 px" in q["warning"]
    assert "torch.radius_m" in q["warning"]
    # ... as wide as expected: flagged for something else, no radius hint
    q = frame_quality([_obs(0.2, "smoke")] * 40, 40, 28.0)
    assert q["warning"].startswith("vision: 0 % of 40 frames usable; most were smoke") and "radius" not in q["warning"]
    assert frame_quality([], 10)["warning"].endswith("cam0/sensor.yaml is this camera's")
