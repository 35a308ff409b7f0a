"""Trackers against the simulator's truth (mav0/cam0/truth.csv): accuracy on good frames and
honest quality during flash, occlusion, smoke and features lost."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
import yaml

from weldsense.session.reader import load_session
from weldsense.vision import observations_to_frame, track_session


def _joined(root, mode=None):
    s = load_session(root)
    obs = track_session(s, mode=mode)
    df = observations_to_frame(obs)
    truth = pd.read_csv(root / "mav0" / "cam0" / "truth.csv")
    truth["t"] = (truth["t_ns"] - s.t0_ns) / 1e9
    m = truth.merge(df, on="t", how="left", suffixes=("_true", ""))
    m["err_deg"] = np.degrees((m["angle_rad"] - m["axis_angle_rad"] + np.pi) % (2 * np.pi) - np.pi)
    m["tip_err_px"] = np.hypot(m["tip_u"] - m["tip_u_true"], m["tip_v"] - m["tip_v_true"])
    m["good"] = m["good"].fillna(False).astype(bool)
    return s, obs, m


# seed 5 was not used while developing the tip (hold-out against over-fitting)
CASES = [("gtaw-side", 1, dict(duration_s=6.0)), ("gtaw-side", 2, dict(duration_s=6.0)),
         ("gtaw-side", 5, dict(duration_s=6.0)), ("dropouts", 1, dict(duration_s=12.0))]


@pytest.fixture(scope="module", params=CASES, ids=lambda c: f"{c[0]}-{c[1]}")
def silhouette_run(request, sim_session):
    name, seed, ov = request.param
    return (name,) + _joined(sim_session(name, seed=seed, **ov))


def test_good_frames_are_accurate(silhouette_run):
    name, s, obs, m = silhouette_run
    g = m[m["good"]]
    assert len(g) >= 0.10 * len(m), f"only {len(g)} of {len(m)} frames good"
    assert math.sqrt(np.mean(g["err_deg"] ** 2)) < 0.3
    # the tip: every good frame, against the tracker's own tip σ (honest diagnostics), and
    # where the electrode's end is seen (tip_quality 1), close to the truth
    tips = observations_to_frame([o for o in obs if o.is_good])
    sig = np.array([o.diagnostics["tip_sigma_px"] for o in obs if o.is_good])
    tq = np.array([o.diagnostics["tip_quality"] for o in obs if o.is_good])
    assert ((tq >= 0.0) & (tq <= 1.0)).all() and (sig > 0).all()
    mm = m.set_index("t").loc[tips["t"]]
    err = np.hypot(tips["tip_u"].to_numpy() - mm["tip_u_true"].to_numpy(), tips["tip_v"].to_numpy() - mm["tip_v_true"].to_numpy())
    # tips seen (the body's end at least, tip_quality >= 0.5) are within the electrode's length
    assert math.sqrt(np.mean(err[tq >= 0.5] ** 2)) < 8.0
    assert math.sqrt(np.mean((err / sig) ** 2)) < 2.0
    seen = err[tq >= 1.0]
    # the electrode is not always resolved (weak contrast): unless its end is tracked on the
    # rigid torch (tip_quality >= 0.8), the tip must not claim a blur-sized σ
    assert (sig[tq < 0.8] >= 3.0).all()
    if len(seen) >= 10:
        # the ground point's apex, tracked on the rigid torch
        assert math.sqrt(np.mean(seen**2)) < 1.5
    # the placed tips (glare) are flagged as such
    placed = [o.diagnostics["tip_source"] in ("offset", "glare") for o in obs if o.is_good]
    assert (tq[placed] <= 0.3).all() and (sig[placed] >= 3.0).all()


def _arc(root, m):
    """Frames captured while the arc burns (sim_truth.yaml's timeline), as a mask over m."""
    st = yaml.safe_load((root / "sim_truth.yaml").read_text())
    tc = (m["t_capture_ns"] - st["t0_ns"]) / 1e9
    return ((tc >= st["timeline"]["t_arc_on_s"]) & (tc <= st["timeline"]["t_arc_off_s"])).to_numpy()


def _tip_table(obs, m):
    """Per good observation: tip error (px) against the truth, tip σ, quality, tip-good."""
    good = [o for o in obs if o.is_good]
    mm = m.set_index("t").loc[[o.t for o in good]]
    err = np.hypot([o.tip_uv[0] for o in good] - mm["tip_u_true"].to_numpy(),
                   [o.tip_uv[1] for o in good] - mm["tip_v_true"].to_numpy())
    sig = np.array([o.diagnostics["tip_sigma_px"] for o in good], float)
    tg = np.array([o.tip_is_good for o in good], bool)
    return good, err, sig, tg


def test_tip_good_frames_are_within_a_pixel(silhouette_run, sim_session):
    """Tip-good (Observation.tip_is_good: good and tip_sigma_px <= 1 px) means the tip was
    measured: within ~1 px RMS of the truth, and no tip-good frame is more than 3 px (3 σ)
    off.  During the arc (glare) the tip is placed, never tip-good, and its σ is honest."""
    name, s, obs, m = silhouette_run
    good, err, sig, tg = _tip_table(obs, m)
    wrong = err[tg] > 3.0
    assert not wrong.any(), f"{wrong.sum()} of {tg.sum()} tip-good frames more than 3 px off: {np.sort(err[tg])[-5:]}"
    if tg.sum() >= 10:
        assert math.sqrt(np.mean(err[tg] ** 2)) <= 1.0
    # under the glare: placed (tip_quality <= 0.3), not tip-good, within a few px, and the
    # error consistent with the stated σ
    arc = _arc(s.path, m.set_index("t").loc[[o.t for o in good]].reset_index())
    glare = np.array([o.diagnostics["tip_source"] == "glare" for o in good])
    assert not (tg & glare).any()
    if (arc & glare).sum() >= 10:
        e = err[arc & glare]
        assert math.sqrt(np.mean(e**2)) < 4.0
        assert math.sqrt(np.mean((e / sig[arc & glare]) ** 2)) < 1.5


def test_the_body_end_is_where_the_cup_starts_whatever_the_glare(silhouette_run):
    """The body's end found by its grey step (for the fusion's rigid-torch tip) lies at the
    simulated head-to-cup junction, to well under a pixel along the axis, before and during
    the arc alike; the raw levels' threshold end is eaten by the arc's glow (>= 5 px; the
    normalised levels' much less, see TrackerSettings.normalize_fallback)."""
    from weldsense.geometry import quaternion as quat
    from weldsense.sim.render import torch_sections

    name, s, obs, m = silhouette_run
    z_cup = torch_sections("GTAW", s.rig.torch_length_m, s.rig.torch_radius_m, 0.003)[3].z0
    tr, t0 = s.truth, s.t0_ns
    by_t = m.set_index("t")
    arc = _arc(s.path, by_t.loc[[o.t for o in obs]].reset_index())
    step, thr = {True: [], False: []}, {True: [], False: []}
    for o, burning in zip(obs, arc, strict=True):
        d = o.diagnostics
        if not o.is_good or d.get("body_end_uv") is None:
            continue
        tc = (by_t.loc[o.t, "t_capture_ns"] - t0) * 1e-9
        k = int(np.clip(np.searchsorted(tr.t, tc), 1, len(tr.t) - 1))
        w = (tc - tr.t[k - 1]) / (tr.t[k] - tr.t[k - 1])
        q = quat.normalize((1 - w) * tr.q[k - 1] + w * tr.q[k])
        p = (1 - w) * tr.p[k - 1] + w * tr.p[k]
        junction = s.camera.project((p + z_cup * quat.rotate(q, [0.0, 0.0, 1.0]))[None])[0]
        glare = bool(d["glare_at_tip"]) and burning
        step[glare].append(float(np.dot(np.asarray(d["body_end_uv"]) - junction, o.axis_uv)))
        if d["space"] == "raw":
            thr[glare].append(float(np.dot(o.tip_uv - d["tip_offset_px"] * o.axis_uv - junction, o.axis_uv)))
    n_good = sum(o.is_good for o in obs)
    assert len(step[False]) + len(step[True]) >= 0.9 * n_good
    for glare in (False, True):
        e = np.array(step[glare])
        if len(e) >= 10:
            assert np.sqrt(np.mean(e**2)) < 0.8 and e.std() < 0.3, (glare, e.mean(), e.std())
    if len(thr[True]) >= 10:
        assert np.mean(thr[True]) < -5.0  # what the step end is for


def test_some_tips_are_tip_good(sim_session):
    """The tip-good test is not vacuous: on a clean session the electrode's end is tracked.
    (Seed 2 at its full length: its rest phase shows the electrode against a background plain
    enough to measure its end to a pixel; where the plate's texture beyond the end is as strong
    as the electrode, as in the short sessions of CASES, the tracker no longer claims it.)"""
    root = sim_session("gtaw-side", seed=2, duration_s=20.0)  # the full length; shared with the tracked fixture
    _, obs, m = _joined(root)
    good, err, sig, tg = _tip_table(obs, m)
    assert tg.sum() >= 0.1 * len(good)
    assert math.sqrt(np.mean(err[tg] ** 2)) <= 1.0 and (err[tg] <= 3.0).all()


def test_a_lit_ground_point_does_not_push_the_tip_past_its_apex(sim_session):
    """gtaw-side seed 7 at its full length: its ground point, lit brighter than the rod, holds
    the contrast almost to the apex (the half-level crossing 0.27 px past it, 0.65-0.83 px
    short on seeds 1, 2 and 11).  Placed l_p / 2 past the crossing (a cone no brighter than
    the rod) its tip-good tips were 1.2 px beyond the apex (RMS 1.21 px); mid-way over the
    crossing's possible range (l_p / 4) they are within a pixel."""
    root = sim_session("gtaw-side", seed=7, duration_s=20.0)
    _, obs, m = _joined(root)
    good, err, sig, tg = _tip_table(obs, m)
    assert tg.sum() >= 10
    assert math.sqrt(np.mean(err[tg] ** 2)) <= 1.0 and (err[tg] <= 3.0).all()
    mm = m.set_index("t").loc[[o.t for o in good]]
    along = np.array([np.dot(np.subtract(o.tip_uv, (u, v)), o.axis_uv)
                      for o, u, v in zip(good, mm["tip_u_true"], mm["tip_v_true"], strict=True)])
    assert abs(np.mean(along[tg])) < 0.9, np.mean(along[tg])


def test_no_tip_good_claim_is_wrong_on_the_fillet_view(sim_session):
    """gtaw-fillet: the torch leans toward the camera (work angle 45 deg), its head split by a
    highlight and its electrode's end near the hot bead; whatever it reports, no tip is claimed
    good yet wrong (an electrode end at the work surface may be the pool or the bead run on:
    a sighting, not a measured tip: seed 2 at its full length ends with the arc out and the
    bead glowing below the tungsten, where 3 tips 5-6 px off were claimed tip-good)."""
    root = sim_session("gtaw-fillet", seed=2, duration_s=20.0)
    _, obs, m = _joined(root)
    assert len(obs) > 0.5 * len(m)  # it does find (and flag) something
    good, err, sig, tg = _tip_table(obs, m)
    assert not (err[tg] > 3.0).any()
    assert np.isfinite(sig).all() and (sig > 0).all()
    assert all(np.isfinite(o.diagnostics["tip_sigma_px"]) and o.diagnostics["tip_sigma_px"] > 0 for o in obs)


def test_no_frame_wrong_yet_marked_good(silhouette_run):
    name, s, obs, m = silhouette_run
    bad_good = m[m["good"] & (m["err_deg"].abs() > 5.0)]
    assert len(bad_good) == 0, bad_good[["t", "event", "err_deg", "quality", "reason"]].to_string()
    # during the flash, the occlusion and smoke the frame is flagged (or right)
    ev = m[m["event"].isin(["flash", "occlusion", "smoke"])]
    assert len(ev) > 0
    assert not ((ev["good"]) & (ev["err_deg"].abs() > 5.0)).any()
    assert all(0.0 <= o.quality <= 1.0 and o.reason in ("", "flash", "occlusion", "smoke", "features_lost",
                                                         "not_found", "ambiguous") for o in obs)
    # a flash is flagged (saturated, or the frame far brighter than usual); as it fades the
    # normalised levels may show the torch again, good only where right (gtaw-side seed 5's
    # third flash frame, 28 % brighter than usual and 4 % saturated: 0.1° off)
    flashed = m[m["event"] == "flash"]
    assert len(flashed) and (~flashed["good"]).mean() >= 0.5
    assert not (flashed["good"] & (flashed["err_deg"].abs() > 1.0)).any()


def test_observation_table(silhouette_run):
    name, s, obs, m = silhouette_run
    df = observations_to_frame(obs)
    assert list(df.columns[:5]) == ["t", "angle_rad", "angle_deg", "axis_u", "axis_v"]
    assert len(df) == len(obs) and df["t"].is_monotonic_increasing
    assert df.loc[df["good"], ["angle_rad", "tip_u", "tip_v", "tip_x", "tip_z"]].notna().all().all()
    assert (df["tip_y"].dropna().abs() < 1e-9).all()  # on the side plane


def test_a_monochrome_camera_sees_the_cup(sim_session):
    """A grey camera (gtaw-side seed 4, not used while developing this): the lit alumina cup
    has the background's mean grey — bright on one side, shaded on the other — so it shows
    only to a profile sampled beside the axis too.  Before the arc the tip is measured (the
    cup's end, the electrode beyond it), not placed a cup's length short under a σ that
    claimed a few px."""
    root = sim_session("gtaw-side", seed=4, duration_s=6.0, color=False)
    s, obs, m = _joined(root)
    assert next(s.frames(0, 1))[1].ndim == 2  # the frames really are grey
    good, err, sig, tg = _tip_table(obs, m)
    arc = _arc(s.path, m.set_index("t").loc[[o.t for o in good]].reset_index())
    src = np.array([o.diagnostics["tip_source"] for o in good])
    g = m[m["good"]]
    assert len(g) >= 0.5 * len(m) and math.sqrt(np.mean(g["err_deg"] ** 2)) < 0.3
    before = ~arc & (np.arange(len(good)) < np.argmax(arc))  # the rest before the arc
    assert before.sum() >= 30
    # the cup's end (and the electrode) found on most frames before the arc ...
    assert np.mean(src[before] == "rod") >= 0.5, pd.Series(src[before]).value_counts().to_dict()
    # ... every tip there close to the truth and within its claimed σ
    assert math.sqrt(np.mean(err[before] ** 2)) < 3.0, np.sort(err[before])[-5:]
    assert (err[before] <= 4.0 * sig[before]).all()
    assert not (err[tg] > 3.0).any()


@pytest.mark.parametrize("seed", [1, 3])
def test_a_far_camera_follows_the_torch_under_the_arc_in_the_normalised_levels(sim_session, seed):
    """Camera at 0.6 m (the torch ~12 px wide): the arc's glow lights the torch's lower part to
    the glove's grey, so no cut of the raw levels shows the torch apart from the glove.  The
    levels normalised by their local mean do (TrackerSettings.normalize_fallback): most arc-on
    frames without a simulated event are good, against a few without the fallback, and none
    of either is wrong by more than 5°."""
    from weldsense.vision import TrackerSettings

    root = sim_session("gtaw-side", seed=seed, duration_s=8.0, camera_distance_m=0.6)
    s = load_session(root)
    truth = pd.read_csv(root / "mav0" / "cam0" / "truth.csv")
    t_true = (truth["t_ns"].to_numpy() - s.t0_ns) * 1e-9
    clear = _arc(root, truth) & truth["event"].isna().to_numpy()
    share = {}
    for fallback in (True, False):
        good = np.zeros(len(truth), bool)
        err = np.full(len(truth), np.nan)
        for o in track_session(s, settings=TrackerSettings(normalize_fallback=fallback)):
            k = int(np.argmin(np.abs(t_true - o.t)))
            good[k] = o.is_good
            err[k] = math.degrees((o.angle_rad - truth["axis_angle_rad"].iloc[k] + math.pi) % (2 * math.pi) - math.pi)
        assert not (np.abs(err[good]) > 5.0).any()
        assert math.sqrt(np.mean(err[good] ** 2)) < 0.3
        share[fallback] = good[clear].mean()
    assert clear.sum() >= 100
    assert share[True] >= 0.7 and share[False] <= 0.5, share


def test_a_split_run_equals_an_unsplit_one_across_the_grey_level_switches(sim_session):
    """The tracker's state (get_state / set_state) carries the grey levels it searches first
    and what each space learned: a run restarted from the saved state, in the normalised levels
    under the arc, gives the same observations, frame for frame."""
    from weldsense.vision import TorchTracker

    s = load_session(sim_session("gtaw-side", seed=1, duration_s=8.0, camera_distance_m=0.6))
    frames = list(s.frames())

    def run(part, tracker):
        return [tracker.update(img, t) for t, img in part]

    whole = run(frames, TorchTracker(s.camera, rig=s.rig))
    for cut in (60, 150):
        first = TorchTracker(s.camera, rig=s.rig)
        head = run(frames[:cut], first)
        assert first.get_state().space == "norm"  # under the arc, in the normalised levels
        second = TorchTracker(s.camera, rig=s.rig)
        second.set_state(first.get_state())
        for a, b in zip(whole, head + run(frames[cut:], second), strict=True):
            assert (a is None) == (b is None)
            if a is not None:
                assert (a.angle_rad, a.quality, a.reason) == (b.angle_rad, b.quality, b.reason)
                np.testing.assert_array_equal(a.tip_uv, b.tip_uv)
