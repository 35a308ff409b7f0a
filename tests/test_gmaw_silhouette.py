"""GMAW seen by its silhouette (the ``weave`` scenario): the tip DESIGN.md means is the contact
tip, inside the nozzle.  What the camera sees beyond the body — the wire's end, the arc's
glare — lies a stick-out further on, which the welder varies.  The tracker used to place the
tip there, 14 px past the contact tip with a claimed σ of 3 px, and the fused CTWD was
12-20 mm wrong (travel speed 1.6-5.6 mm/s).  Now the contact tip is placed from the dark
insulator's front with the distance weld.yaml states (``torch.body_end_to_tip_m``), and
without that statement it is not claimed at all.
"""

from __future__ import annotations

import logging

import numpy as np
import pytest
import yaml

from frame_truth import frame_table
from weldsense import pipeline
from weldsense.geometry import quantities as Q
from weldsense.geometry import quaternion as quat
from weldsense.session.reader import load_session
from weldsense.vision import TrackerSettings


@pytest.fixture(scope="module")
def weave(tracked):
    path, obs = tracked("weave", seed=2, duration_s=12.0)
    return path, [o for o in obs if o is not None]


def test_the_contact_tip_is_placed_from_the_insulator_and_never_claimed_seen(weave):
    path, obs = weave
    df = frame_table(path, obs)
    g = df[df["good"]]
    assert len(g) >= 0.25 * len(df), f"{len(g)} of {len(df)} frames good"
    # the contact tip is never seen: no frame measures it, none claims a 1 px tip
    assert not g["measured"].any() and not g["tip_good"].any()
    assert set(g["src"]) <= {"stated", "silhouette"}, set(g["src"])
    # from the insulator's front (its step found on most good frames) with the stated distance
    st = g[g["src"] == "stated"]
    assert st["body"].all() and len(st) >= 0.4 * len(g), (len(st), len(g))
    assert np.sqrt(np.mean(st["err"] ** 2)) < 1.5, st["err"].describe()
    # every claim honest: none beyond 4 σ, >= 90 % within 2 σ, per source
    for src, k in g.groupby("src"):
        z = (k["err"] / k["sig"]).to_numpy()
        assert z.max() <= 4.0 and np.mean(z <= 2.0) >= 0.9, (src, np.sort(z)[-5:])


def _errors(path, s, df):
    """CTWD and travel speed errors while the arc burns (the simulator's timeline)."""
    tl = yaml.safe_load((path / "sim_truth.yaml").read_text())["timeline"]
    tt = (df.t_ns.to_numpy() - s.t0_ns) * 1e-9
    qt = quat.normalize(np.column_stack([np.interp(tt, s.truth.t, s.truth.q[:, i]) for i in range(4)]))
    pt = np.column_stack([np.interp(tt, s.truth.t, s.truth.p[:, i]) for i in range(3)])
    arc = (tt > tl["t_arc_on_s"]) & (tt < tl["t_arc_off_s"])
    ctwd = (df.ctwd_mm.to_numpy() - 1000 * Q.ctwd(qt, pt))[arc]
    speed = (df.travel_speed_mm_s.to_numpy() - np.interp(tt, s.truth.t, 1000 * Q.travel_speed(s.truth.t, s.truth.p[:, 0])))[arc]
    return ctwd, speed


def test_the_fused_ctwd_and_speed_follow_the_contact_tip(weave, caplog):
    path, obs = weave
    s = load_session(path)
    assert s.rig.process == "GMAW" and s.rig.body_end_to_tip_m == pytest.approx(0.046)
    res = pipeline.process(s, observations=obs)
    ctwd, speed = _errors(path, s, res.estimates)
    assert np.isfinite(ctwd).mean() > 0.8 and np.isfinite(speed).mean() > 0.8
    rms = lambda e: float(np.sqrt(np.nanmean(e**2)))  # noqa: E731
    # this pass: 1.41 mm and 1.61 mm/s (the tip taken at the wire's end: 21.1 mm, 3.4 mm/s); a
    # third of its frames good, vision lost for most of its second half (the glove over the
    # neck, whose lit side matches the background).  12 s passes of seeds 1-5: 0.28-1.41 mm,
    # 0.57-1.61 mm/s; 20 s ones 0.45-1.33 mm, 0.34-0.63 mm/s
    assert rms(ctwd) < 2.0 and rms(speed) < 2.0, (rms(ctwd), rms(speed))
    assert res.summary["rigid_tip"]["offline_distance_from"] == "stated"

    # without the statement nothing places the contact tip: CTWD and speed are not output,
    # rather than the wire's end taken for the tip, and the pass says why
    s.rig.body_end_to_tip_m = None
    from weldsense.vision import track_session

    with caplog.at_level(logging.WARNING, logger="weldsense"):
        bare = pipeline.process(s, observations=track_session(s))
    assert np.isnan(bare.estimates.ctwd_mm).all() and np.isnan(bare.estimates.travel_speed_mm_s).all()
    assert any("contact tip is inside the nozzle" in r.getMessage() for r in caplog.records)
    # the angles stay what both sensors give
    assert np.isfinite(bare.estimates.travel_angle_deg).all()


def test_a_short_ragged_piece_is_not_a_confident_axis(tracked):
    """weave seed 1 (20 s): just before the arc an outline is completed over the lit nozzle and
    the insulator above it, 46 px long — straight enough, its estimators agreeing, and passed
    as a torch cut by the glove, 5.5° off (three more such pieces 2-4° off).  Its fitted midline
    leaves a residual r = 0.39 px over a fit of ℓ = 32 px, which a step between the two parts
    turns by up to ε = 6 r / ℓ ≈ 4°: the axis is flagged where ε exceeds the estimators'
    allowed disagreement, while the tracker goes on from the piece as the torch (it is one)."""
    path, obs = tracked("weave", seed=1, duration_s=20.0)
    obs = [o for o in obs if o is not None]
    df = frame_table(path, obs)
    g = df[df["good"]]
    # (before: 63.5 % good, RMS 0.30°, one frame 5.5° off and four more beyond 2°)
    assert len(g) >= 0.55 * len(df), f"{len(g)} of {len(df)} frames good"
    assert np.abs(g["dang"]).max() <= 1.5, g.loc[np.abs(g["dang"]) > 1.5, ["t", "dang"]]
    assert np.sqrt(np.mean(g["dang"] ** 2)) <= 0.2
    mis = np.array([o.diagnostics["axis_misfit_rad"] for o in obs])
    loose = mis > np.radians(TrackerSettings().max_disagreement_deg)
    assert loose.any() and not df["good"].to_numpy()[loose].any()


def test_the_contact_tip_follows_the_lift_off_after_the_arc(tracked):
    """weave seed 4 (20 s): with the arc out the welder lifts the torch 12 mm.  The nozzle, no
    longer lit, is about as dark as the threshold and joins the silhouette, which then ends
    10-13 px past the insulator's front; its step was sought from 3 px back only, so no frame
    placed the contact tip and its height coasted 7 mm off (CTWD 2.5 mm RMS, speed 0.39 mm/s).
    Sought from a body width back, the insulator's front is found and the CTWD follows the lift."""
    path, obs = tracked("weave", seed=4, duration_s=20.0)
    s = load_session(path)
    obs = [o for o in obs if o is not None]
    tr = s.truth
    half = len(tr.t) // 2  # the lift-off: 6 mm above mid-pass height, in the pass's second half
    lift = tr.t[half + np.argmax(tr.p[half:, 2] > tr.p[half, 2] + 0.006)]
    assert lift > 0.6 * tr.t[-1]
    after = [o for o in obs if o.is_good and o.t > lift + 0.2]
    assert len(after) >= 20
    assert np.mean([o.diagnostics["body_end_uv"] is not None for o in after]) >= 0.8
    df = pipeline.process(s, observations=obs).estimates
    tt = (df.t_ns.to_numpy() - s.t0_ns) * 1e-9
    qt = quat.normalize(np.column_stack([np.interp(tt, tr.t, tr.q[:, i]) for i in range(4)]))
    pt = np.column_stack([np.interp(tt, tr.t, tr.p[:, i]) for i in range(3)])
    err = df.ctwd_mm.to_numpy() - 1000 * Q.ctwd(qt, pt)
    late = tt > lift + 0.5
    assert np.isfinite(err[late]).mean() > 0.9
    assert np.sqrt(np.nanmean(err[late] ** 2)) < 1.0, np.sqrt(np.nanmean(err[late] ** 2))
    assert np.sqrt(np.nanmean(err[tt > 3.0] ** 2)) < 0.5
