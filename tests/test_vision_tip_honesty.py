"""The tip's claimed σ against the simulator's truth, per way the tip was got (tip_source), and
the plate's image line under strong lens distortion (the cause of tips placed tens of px off
on gtaw-side seed 0: the joint line's projection folded back into the frame)."""

from __future__ import annotations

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
    assert checked >= 2  # the placed (glare) and a seen source at least
    # the glare tips (the arc burns from 3 s) are placed within a few px, not on the cup
    glare = g[g["src"] == "glare"]
    assert len(glare) >= 30 and glare["err"].median() < 6.0


def test_no_bad_angle_marked_good(seed0):
    s, truth, df = seed0
    bad = df[df["good"] & (df["dang"].abs() > 5.0)]
    assert len(bad) == 0, bad.to_string()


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
