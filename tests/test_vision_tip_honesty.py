"""The tip's claimed σ against the simulator's truth, per way the tip was got (tip_source), and
the plate's image line under strong lens distortion (the cause of tips placed tens of px off
on gtaw-side seed 0: the joint line's projection folded back into the frame)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd
import pytest

from frame_truth import frame_table
from vision_scene import side_camera
from weldsense.session.reader import load_session
from weldsense.vision import track_session
from weldsense.vision.silhouette import SilhouetteTracker


def _per_frame(root):
    s = load_session(root)
    truth = pd.read_csv(root / "mav0" / "cam0" / "truth.csv")
    return s, truth, frame_table(root, track_session(s))


@pytest.fixture(scope="module")
def seed0(sim_session):
    # gtaw-side seed 0: a strongly distorting lens (k1 ≈ -0.25) and a plate top face seen
    # behind the electrode at rest (texture): both broke the tip's honesty before
    return _per_frame(sim_session("gtaw-side", seed=0, duration_s=10.0))


def test_tip_sigma_is_honest_per_source(seed0):
    s, truth, df = seed0
    g = df[df["good"]]
    assert len(g) >= 0.5 * len(truth), f"only {len(g)} of {len(truth)} frames good"
    assert (g["sig"] > 0).all() and np.isfinite(g["sig"]).all()
    checked = 0
    for src, k in g.groupby("src"):
        z = (k["err"] / k["sig"]).to_numpy()
        # every claim: none beyond 4 σ; with enough frames to count, >= 90 % within 2 σ
        assert z.max() <= 4.0, f"{src}: a tip {k['err'].to_numpy()[z.argmax()]:.1f} px off claims σ {k['sig'].to_numpy()[z.argmax()]:.1f}"
        if len(k) >= 10:
            assert np.mean(z <= 2.0) >= 0.9, f"{src}: only {np.mean(z <= 2.0):.0%} of {len(k)} tips within 2 σ"
            checked += 1
    assert checked >= 1
    # the electrode is never resolved against this plate, and the arc burns from 3 s: every
    # good frame's tip is placed on the rigid torch, weld.yaml's body_end_to_tip_m beyond the
    # cup's front (0.80 px RMS; the glare's centre placed them 2-3 px off)
    placed = g[g["src"] == "stated"]
    assert len(placed) >= 30 and np.sqrt(np.mean(placed["err"] ** 2)) < 1.0


def test_no_bad_angle_marked_good(seed0):
    s, truth, df = seed0
    bad = df[df["good"] & (df["dang"].abs() > 5.0)]
    assert len(bad) == 0, bad.to_string()


def test_without_the_stated_distance_the_glare_places_the_tip(seed0):
    """The same frames with weld.yaml's torch.body_end_to_tip_m left out: nothing carries the
    tip from the cup's front, so the arc's glare places it, 2-3 px off (what the tracker did
    with the distance stated, before it placed such tips on the rigid torch)."""
    s, truth, _ = seed0
    rig = dataclasses.replace(s.rig, body_end_to_tip_m=None)
    df = frame_table(s.path, track_session(dataclasses.replace(s, rig=rig)))
    g = df[df["good"]]
    assert not (g["src"] == "stated").any()
    assert np.sqrt(np.mean(g["err"] ** 2)) > 2.0


def test_a_foreshortened_torchs_stated_tip_widens_its_sigma(tracked):
    """dropouts seed 2: for 1.6 s (13.6-15.2 s) the welder turns the torch toward the camera.
    Its frames stay good while the axis is seen, but the cup's front, cast onto the side
    plane, no longer lies in it: placed from the stated distance the tip runs 5-20 px off.
    The visible length falls short of its usual value by about as much, and that deficit
    joins the placement's σ, so no placed tip claims to be better than 4 σ (with the 3 px
    floor alone the worst were 6-7 σ off)."""
    path, obs = tracked("dropouts", seed=2, duration_s=20.0)
    df = frame_table(path, [o for o in obs if o is not None])
    st = df[df["good"] & (df["src"] == "stated")]
    assert len(st) >= 200
    z = (st["err"] / st["sig"]).to_numpy()
    assert (st["err"] > 5.0).sum() >= 3, "no foreshortened frame placed: the test does not test"
    assert z.max() <= 4.0 and np.mean(z <= 2.0) >= 0.9, np.sort(z)[-5:]
    assert not st["tip_good"].any() and (st["sig"] >= 3.0).all()  # placed, not measured


def test_a_fillets_lean_keeps_its_tips_off_the_stated_distance(tracked):
    """gtaw-fillet (the procedure's work angle 45°: the torch leans out of the side plane and a
    length along it looks 29 % shorter there): no tip is placed from the stated distance,
    which assumes the torch in that plane; a side-view butt weld's procedure allows it."""
    from weldsense.session.model import Rig
    from weldsense.vision.silhouette import _in_side_plane

    _, obs = tracked("gtaw-fillet", seed=3, duration_s=20.0)
    assert not any(o.diagnostics["tip_source"] == "stated" for o in obs if o is not None)
    assert not _in_side_plane(Rig(procedure="gtaw-fillet"), 0.05)
    assert _in_side_plane(Rig(procedure="gtaw-flat-butt"), 0.05)
    assert _in_side_plane(Rig(procedure="no-such-procedure.toml"), 0.05)  # unknown: the side plane


def _plate_line_ok(cam):
    tr = SilhouetteTracker(cam)
    assert tr.keep is not None
    # the joint line's image, densely, where it is in the frame (forward projection, first-order
    # points only: within the image the lens model is one-to-one)
    xs = np.linspace(-0.6, 0.6, 6001)
    P = np.column_stack([xs, np.zeros_like(xs), np.zeros_like(xs)])
    uv = cam.project(P)
    back = cam.undistort_points(uv)
    Pc = (cam.T_CW[:3, :3] @ P.T).T + cam.T_CW[:3, 3]
    own = np.linalg.norm(back - Pc[:, :2] / Pc[:, 2:3], axis=1) < 1e-6
    inside = own & (uv[:, 0] >= 0) & (uv[:, 0] <= cam.width - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= cam.height - 1)
    assert inside.sum() > 100
    cols = np.round(uv[inside, 0]).astype(int)
    err = np.abs(tr.plate_v[cols] - uv[inside, 1])
    # the tracker's line is an interpolation of the same curve: within a pixel everywhere, and
    # no jumps between neighbouring columns (the fold-back showed as jumps of ~80 rows)
    assert err.max() < 1.0
    assert np.abs(np.diff(tr.plate_v[cols.min():cols.max() + 1])).max() < 3.0


@pytest.mark.parametrize("dist", [(-0.25, 0.07, 0.0003, 0.0009, -0.0064), (-0.15, 0.05, 0.0005, -0.0003, 0.0),
                                  (0.0, 0.0, 0.0, 0.0, 0.0)], ids=["strong", "mild", "none"])
def test_plate_line_under_lens_distortion(dist):
    _plate_line_ok(side_camera(fx=610.0, dist=dist, distance=0.39, elevation_deg=8.0))


def test_plate_line_of_the_seed0_camera(seed0):
    s, _, _ = seed0
    _plate_line_ok(s.camera)
