"""A torch seen split lengthwise (a glossy body's highlight along its middle, a lit side at the
background's grey): the outline completed around the part the cut shows, and the edges found
on their outer flanks — on drawn images with exact answers, and on the simulator's fillet view."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from test_vision_sim import _joined
from vision_scene import render, side_camera, torch_points
from weldsense.session.model import Rig
from weldsense.vision import TorchTracker
from weldsense.vision import kernels as K
from weldsense.vision.silhouette import torch_size_px

BG, BODY = 120.0, 40.0


def _split_body(angle_deg=8.0, width=24.0, stripe=(-3.0, 2.0), stripe_level=105.0, glove=None, size=240):
    """A dark bar of ``width`` px through (120.3, 119.6), its axis ``angle_deg`` from the image's
    v axis, with a stripe at ``stripe_level`` between ``stripe`` px across it (the highlight);
    ``glove``: (s0, s1, half_width) a darker patch wider than the body over that axial range.
    Returns (image as float, centre, axis unit vector, across unit vector)."""
    ss = 8
    c = np.array([120.3, 119.6])
    a = np.array([math.sin(math.radians(angle_deg)), math.cos(math.radians(angle_deg))])
    n = np.array([-a[1], a[0]])
    big = np.full((size * ss, size * ss), BG, np.float32)

    def quad(s0, s1, d0, d1, level):
        pts = np.array([c + s0 * a + d0 * n, c + s1 * a + d0 * n, c + s1 * a + d1 * n, c + s0 * a + d1 * n])
        cv2.fillPoly(big, [np.round((pts * ss + 0.5 * (ss - 1)) * 8).astype(np.int32)], level, shift=3)

    quad(-80, 80, -0.5 * width, 0.5 * width, BODY)
    quad(-80, 80, stripe[0], stripe[1], stripe_level)
    if glove is not None:
        quad(glove[0], glove[1], -glove[2], glove[2], 70.0)
    img = cv2.resize(big, (size, size), interpolation=cv2.INTER_AREA).astype(np.float64)
    return img, c, a, n


def test_outline_runs_complete_the_body_and_drop_the_glove():
    """From the axis of the part right of the stripe, each station's run goes across the
    stripe (darker than the surround) to the body's far edge; stations where a glove wider
    than the torch merges keep nothing."""
    img, c, a, n = _split_body(glove=(-70.0, -50.0, 22.0))
    seg = img.astype(np.uint8)
    part = c + 7.0 * n  # the axis of the bar right of the stripe (2 .. 12 px across)
    mask = np.zeros_like(seg)
    lev = np.zeros(4 * 200 + 5)
    cut = K.outline_runs(seg, mask, part[0], part[1], a[0], a[1], -75.0, 75.0, 30.0, 32.0, 8.0,
                         12.5, 31.0, 8.0, True, lev)
    assert cut == pytest.approx(BG - 8.0, abs=1.0)
    ys, xs = np.nonzero(mask)
    d = (xs - c[0]) * n[0] + (ys - c[1]) * n[1]
    s = (xs - c[0]) * a[0] + (ys - c[1]) * a[1]
    body = (s > -45) & (s < 70)
    # across the body: its whole width (24 px, ± half a pixel of rasterisation)
    assert d[body].min() == pytest.approx(-12.0, abs=1.0) and d[body].max() == pytest.approx(12.0, abs=1.0)
    assert not ((s > -68) & (s < -52)).any()  # the glove's stations (wider than 31 px) are dropped
    # a station whose run adds nothing to the part (min_w above the whole body) keeps nothing
    assert math.isnan(K.outline_runs(seg, mask, part[0], part[1], a[0], a[1], -75.0, 75.0, 30.0, 32.0, 8.0,
                                     26.0, 31.0, 8.0, True, lev))
    assert not mask.any()


@pytest.mark.parametrize("level", [105.0, 135.0])
def test_the_outer_edges_of_a_split_body_give_its_axis_and_width(level):
    """Outer-flank edges (midline_fit with ``outer``): the stripe — darker than the surround, or
    brighter and bridged as a gap — does not stop the walk; the fitted midline is the body's
    axis and the width its own, from a start axis on the part beside the stripe."""
    img, c, a, n = _split_body(stripe_level=level)
    blur = cv2.GaussianBlur(img, (3, 3), 1.5, borderType=cv2.BORDER_REFLECT)
    part = c + 7.0 * n
    buf = np.zeros((7, 400))
    fa, fb, k, rms, width, vin, vout, rms_line = K.midline_fit(blur, part[0], part[1], a[0], a[1], -60.0, 60.0, 24,
                                                                 0.5 * 10 + 20.0, 80.0, True, 4.0, buf, True, 8.0, 8.0)
    assert k == 24
    # the midline: offset −7 px from the part's axis (back to the body's), slope 0
    assert fa == pytest.approx(-7.0, abs=0.1) and abs(fb) < 1e-3
    assert width == pytest.approx(24.0, abs=0.3)
    assert vin == pytest.approx(BODY, abs=3.0) and vout == pytest.approx(BG, abs=2.0)
    # without ``outer`` the walk from the part's axis stops at the stripe: half the body
    fa0, _, _, _, width0, *_ = K.midline_fit(blur, part[0], part[1], a[0], a[1], -60.0, 60.0, 24, 25.0, 80.0, True,
                                             4.0, buf, True)
    assert width0 < 14.0


def _stripe(cam, tip_W, travel, d0, d1, level, short=0.0):
    def extra(big, ss):
        tip, tail = torch_points(tip_W, travel)
        a = (tip - tail) / np.linalg.norm(tip - tail)
        n = np.array([-a[2], 0.0, a[0]])
        end = tip - short * a
        quad = np.vstack([tail + d1 * n, end + d1 * n, end + d0 * n, tail + d0 * n])
        uv = cam.project(quad) * ss + 0.5 * (ss - 1)
        cv2.fillPoly(big, [np.round(uv * 8).astype(np.int32)], float(level), lineType=cv2.LINE_8, shift=3)
    return extra


@pytest.mark.parametrize("short", [0.0, 0.004], ids=["two bars", "joined at the tip"])
@pytest.mark.parametrize("level", [150.0, 205.0], ids=["darker", "brighter"])
def test_a_torch_split_by_a_highlight_along_its_middle_is_found_whole(level, short):
    """The highlight (5 mm of the 20 mm body, off its middle) leaves two bars each well below the
    calibration's width — the cut between the torch and the background shows no whole torch —
    or, stopping short of the tip, one blob around it whose axis lies on the highlight.  From the
    first frame the tracker completes the outline: good, the torch's width, its axis to a tenth
    of a degree.  Darker than the background, or brighter (bridged as a gap)."""
    cam = side_camera()
    rng = np.random.default_rng(11)
    tip_W, travel = (0.03, 0.0, 0.003), 12.0
    frames = [render(cam, tip_W, travel, rng=rng, extra=_stripe(cam, tip_W, travel, -0.0015, 0.0035, level, short))
              for _ in range(6)]
    tr = TorchTracker(cam, mode="silhouette", rig=Rig())
    w_exp = torch_size_px(cam, Rig())[2]
    for k, (img, truth) in enumerate(frames):
        o = tr.update(img, k / 30.0)
        assert o is not None and o.is_good, (o.quality, o.reason) if o else None
        assert o.diagnostics["completed"]
        assert o.diagnostics["width_px"] == pytest.approx(w_exp, rel=0.08)
        err = math.degrees((o.angle_rad - truth["angle_rad"] + math.pi) % (2 * math.pi) - math.pi)
        assert abs(err) < 0.1
        # the tip on the completed outline's end (no electrode drawn: the body's end)
        assert np.hypot(*(o.tip_uv - truth["tip_uv"])) < 1.5


def test_a_torch_of_its_own_narrow_width_is_not_completed():
    """A body narrower than weld.yaml says and nothing beside it: no run adds to it, so nothing
    is completed — it is measured as it is (width ~0.6 of the expected, its true axis)."""
    cam = side_camera()
    rng = np.random.default_rng(12)
    frames = [render(cam, (0.03, 0.0, 0.003), 15.0, radius=0.006, rng=rng) for _ in range(4)]
    tr = TorchTracker(cam, mode="silhouette", rig=Rig())
    w_exp = torch_size_px(cam, Rig())[2]
    for k, (img, truth) in enumerate(frames):
        o = tr.update(img, k / 30.0)
        assert o is not None and not o.diagnostics["completed"]
        assert o.diagnostics["width_px"] == pytest.approx(0.6 * w_exp, rel=0.1)
        err = math.degrees((o.angle_rad - truth["angle_rad"] + math.pi) % (2 * math.pi) - math.pi)
        assert abs(err) < 0.2


def test_a_torch_hidden_up_to_the_handle_is_not_taken_for_the_torch():
    """Only the handle shows above a glove that hides the torch's lower 60 %: a straight piece of
    the torch's width and direction, but ending far above the work (the torch reaches the
    work: its dark body ends within body_end_to_tip + stick-out + a width of the plate line).
    Flagged, never good."""
    cam = side_camera()
    rng = np.random.default_rng(13)
    tip_W, travel = (0.03, 0.0, 0.003), 15.0

    def glove(big, ss):
        tip, tail = torch_points(tip_W, travel)
        a = (tip - tail) / np.linalg.norm(tip - tail)
        n = np.array([-a[2], 0.0, a[0]])
        top = tip - 0.6 * 0.20 * a
        quad = np.vstack([top + 0.03 * n, tip + 0.01 * a + 0.03 * n, tip + 0.01 * a - 0.03 * n, top - 0.03 * n])
        uv = cam.project(quad) * ss + 0.5 * (ss - 1)
        cv2.fillPoly(big, [np.round(uv * 8).astype(np.int32)], 190.0, lineType=cv2.LINE_8, shift=3)

    frames = [render(cam, tip_W, travel, rng=rng, extra=glove) for _ in range(6)]
    rig = Rig(body_end_to_tip_m=0.04)
    tr = TorchTracker(cam, mode="silhouette", rig=rig)
    obs = [tr.update(img, k / 30.0) for k, (img, _) in enumerate(frames)]
    found = [o for o in obs if o is not None]
    assert found, "the handle is found (and flagged)"
    assert not any(o.is_good for o in found), [(o.quality, o.reason) for o in found]
    px_per_m, _, w_exp = torch_size_px(cam, rig)
    reach = (0.04 + 0.015) * px_per_m + w_exp  # GTAW's usual longest stick-out, 15 mm
    assert all(o.diagnostics["end_plate_px"] > reach for o in found)
    # the same view of the whole torch is good
    whole = [render(cam, tip_W, travel, rng=rng) for _ in range(3)]
    tr = TorchTracker(cam, mode="silhouette", rig=rig)
    assert all(tr.update(img, k / 30.0).is_good for k, (img, _) in enumerate(whole))


@pytest.mark.parametrize("scenario, seed", [("gtaw-fillet", 1), ("weave", 1)])
def test_the_split_torch_views_are_followed(sim_session, scenario, seed):
    """gtaw-fillet (work angle 45°: the torch leans toward the camera, a highlight runs along
    its black head and the glove sits low) and GMAW in silhouette mode (its grey neck's lit side
    at the background's grey): before the outline was completed no frame of either was good.
    Now most are, to the usual accuracy, and none is good yet wrong."""
    _, obs, m = _joined(sim_session(scenario, seed=seed, duration_s=6.0))
    g = m[m["good"]]
    assert len(g) >= 0.5 * len(m), f"{len(g)} of {len(m)} frames good"
    assert math.sqrt(np.mean(g["err_deg"] ** 2)) < 0.3
    assert not (g["err_deg"].abs() > 5.0).any()
    assert not m.loc[m["event"] == "flash", "good"].any()


def test_a_completed_outline_teaches_neither_the_tip_distance_nor_a_part_cut():
    """A completed outline ends where its stations did, not at the body's end: it teaches no
    distance to the tip (learned first, a wrong one turned every electrode seen later away as
    too far: a level camera's CTWD went from 0.16 to 5.8 mm).  Its part's cut is tried first
    only where the torch was never seen whole; once it was, a completed frame found after a
    loss leaves the next frame to search the histogram's cuts."""
    from weldsense.vision.silhouette import SilhouetteTracker

    tr = SilhouetteTracker(side_camera(), rig=Rig())
    st = tr.state
    diag = dict(contrast=100.0, edge_gradient=20.0, width_px=28.0, frame_mean=120.0, axis_level=45.0,
                centroid_uv=(300.0, 200.0), threshold=110.0, cut_threshold=60.0, completed=True, score=0.5,
                edge_fit_rms_px=0.1)

    def learn(d, rod, seen):
        tr._learn(d, 1.3, (300.0, 300.0), (300.0, 300.0 + rod), (250.0, 100.0), 200.0, None, "dark", rod, seen)

    learn(diag, 50.0, True)
    assert st.tip_offset == 0.0 and st.elec_n == 0 and st.tip_n == 0
    assert st.thr == 60.0  # never seen whole: the part's cut comes first
    whole = dict(diag, completed=False, threshold=70.0, cut_threshold=70.0)
    learn(whole, 58.0, True)
    assert st.tip_offset == 58.0 and st.elec_n == 1 and st.thr == 70.0
    st.last_good = True
    learn(diag, 40.0, True)  # completed while tracked: the whole cut stays
    assert st.thr == 70.0 and st.tip_offset == 58.0
    st.last_good = False
    learn(diag, 40.0, True)  # completed after a loss, the torch seen whole before: search anew
    assert st.thr == 0.0
