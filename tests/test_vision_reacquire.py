"""Finding the torch again after it was lost (a flash at arc-on, smoke, the arc's light).

On these passes the tracker, once lost, searched the whole frame with thresholds from the
histogram, where the dark torch is too small a part to make a peak of its own, and took the
arc's bright glow for the torch: 10 % of the frames good in the second quarter.  A lost search
now tries the learned polarity and threshold first.
"""

import numpy as np
import pandas as pd
import pytest

from vision_scene import render, side_camera
from weldsense.vision import TorchTracker, TrackerSettings


# seed 2: under the arc's glare the sweep line disagreed with the edge fit by 4-6° and the
# frames were flagged although their axis was right (29 % good in the second quarter); seed
# 13: a glove over the handle turned the edge fit by 0.5° for seconds (0.35° RMS); seed 7: in
# the smoke before a flash an outline completed around a part was found anew, which leaves no
# threshold to continue with, and once lost the search had no learned cut to try first either
# (18 % good in the second quarter): the last cut that showed the torch whole is kept for it
@pytest.mark.parametrize("seed", [2, 3, 7, 13])
def test_torch_found_again_after_it_was_lost(tracked, seed):
    path, obs = tracked("gtaw-side", seed=seed, duration_s=20.0)
    truth = pd.read_csv(path / "mav0" / "cam0" / "truth.csv")
    assert len(obs) == len(truth)
    good, err = [], []
    for i, ob in enumerate(obs):
        ok = ob is not None and ob.is_good
        good.append(ok)
        if ok:
            err.append(np.degrees((ob.angle_rad - truth.axis_angle_rad[i] + np.pi) % (2 * np.pi) - np.pi))
    good = np.array(good)
    n = len(good)
    quarters = [good[k * n // 4 : (k + 1) * n // 4].mean() for k in range(4)]
    # no quarter of the pass mostly lost (the glove sliding down the handle cuts the torch:
    # its straight outline still gives the axis; before, these quarters were 45-67 % good)
    assert min(quarters) >= 0.6, quarters
    err = np.asarray(err)
    assert np.sqrt(np.mean(err**2)) < 0.3 and not np.any(np.abs(err) > 5.0)


@pytest.mark.parametrize("seed", [2, 12])
def test_a_torch_turned_toward_the_camera_while_lost_is_not_learned(tracked, seed):
    """dropouts: the torch turns toward the camera (features lost) after it was lost to smoke;
    its nearly straight outline is then off the axis by 12-15 deg.  The length the tracker
    expects is learned only from a torch tracked without a break (seed 2), and a weak candidate
    found after a loss must be clearly straight (seed 12), so none of those frames is good."""
    path, obs = tracked("dropouts", seed=seed, duration_s=20.0)
    truth = pd.read_csv(path / "mav0" / "cam0" / "truth.csv")
    assert len(obs) == len(truth)
    err, n = [], 0
    for i, ob in enumerate(obs):
        n += 1
        if ob is not None and ob.is_good:
            err.append(np.degrees((ob.angle_rad - truth.axis_angle_rad[i] + np.pi) % (2 * np.pi) - np.pi))
    err = np.asarray(err)
    assert len(err) >= 0.4 * n
    assert not np.any(np.abs(err) > 5.0), np.sort(np.abs(err))[-5:]


def test_a_straight_piece_above_the_glove_found_after_a_loss_is_not_taken_for_the_torch(tracked):
    """dropouts seed 5: while the torch is turned toward the camera (features lost), the only
    straight, torch-wide piece left is the handle above the glove, 150 px from the plate.  It
    scored ~0 against the torch's last place, yet was passed as good (quality 0.5): the
    continuity prior moved onto it and the real torch, back at the plate, scored ~0 for the
    rest of the pass — vision lost for the last 6 s, the fused CTWD off by 100 mm.  A
    candidate found after a frame that was not good, beyond the continuity prior's reach of
    where the torch was, is now never good: measured 0.74 of the frames good (was 0.51), the
    last quarter 0.96 (was 0.01)."""
    path, obs = tracked("dropouts", seed=5, duration_s=20.0)
    truth = pd.read_csv(path / "mav0" / "cam0" / "truth.csv")
    good = np.array([ob is not None and ob.is_good for ob in obs])
    err = np.array([np.degrees((ob.angle_rad - truth.axis_angle_rad[i] + np.pi) % (2 * np.pi) - np.pi)
                    if good[i] else np.nan for i, ob in enumerate(obs)])
    n = len(good)
    assert not np.any(np.abs(err[good]) > 5.0), np.sort(np.abs(err[good]))[-5:]
    # found again after the turn: the last quarter of the pass mostly good
    assert good[3 * n // 4 :].mean() >= 0.6, good[3 * n // 4 :].mean()
    # and every good frame's tip on the torch (within 10 mm of the true tip, latency included)
    tips = np.array([ob.tip_W for ob, g in zip(obs, good, strict=True) if g and ob.tip_W is not None])
    t_good = np.array([ob.t for ob, g in zip(obs, good, strict=True) if g and ob.tip_W is not None])
    from weldsense.session.reader import load_session

    tr = load_session(path).truth
    p = np.column_stack([np.interp(t_good, tr.t, tr.p[:, i]) for i in (0, 2)])
    assert np.max(np.hypot(tips[:, 0] - p[:, 0], tips[:, 2] - p[:, 1])) < 0.01


def _lost_then_moved(lost_frames, settings=None):
    """A bar tracked at x = −0.08 m, gone for ``lost_frames`` frames, back 0.26 m away:
    (good flags, angle errors in degrees) of the 20 frames after it is back."""
    cam = side_camera()
    rng = np.random.default_rng(3)
    tr = TorchTracker(cam, settings=settings)
    t = 0.0
    for _ in range(10):
        ob = tr.update(render(cam, (-0.08, 0.0, 0.0), 15.0, rng=rng)[0], t)
        t += 1 / 30
    assert ob is not None and ob.is_good
    empty = render(cam, (-0.08, 0.0, 0.0), 15.0, rng=rng, torch=190)[0]  # the scene without the torch
    for _ in range(lost_frames):
        tr.update(empty, t)
        t += 1 / 30
    good, err = [], []
    for _ in range(20):
        img, truth = render(cam, (0.18, 0.0, 0.0), 15.0, rng=rng)
        ob = tr.update(img, t)
        t += 1 / 30
        good.append(ob is not None and ob.is_good)
        if good[-1]:
            err.append(np.degrees((ob.angle_rad - truth["angle_rad"] + np.pi) % (2 * np.pi) - np.pi))
    return np.array(good), np.array(err)


def test_a_torch_that_moved_while_lost_is_found_where_it_is():
    """The continuity prior's reach grows with the frames lost (doubled after
    ``lost_reach_s``): a torch back 0.26 m (1.3 lengths) from where it was lost is found
    there — at once after 3 s, within a few frames after 5; with the reach held fixed it
    lies beyond it there (continuity 0.03), and is never found again."""
    good, err = _lost_then_moved(90)
    assert good.all() and np.all(np.abs(err) < 0.3), (good, err)
    good, err = _lost_then_moved(5)
    assert good[10:].all() and np.all(np.abs(err) < 0.3), (good, err)
    good, _ = _lost_then_moved(90, TrackerSettings(lost_reach_s=1e9))
    assert not good.any()


def test_a_blob_merged_with_the_torch_does_not_move_the_search(tracked):
    """The camera yawed 15° (gtaw-side seed 3, 14 s): in the second smoke the smoke and the
    arc's light merged with the torch into a 160 px blob, flagged, which moved the region of
    interest onto its middle — beside the torch, which was then not found for 1.1 s after the
    smoke had cleared (none of the 15 frames good).  A merged blob no longer anchors the
    region: after each smoke the torch is good again at once."""
    import yaml

    path, obs = tracked("gtaw-side", seed=3, duration_s=14.0, camera_yaw_deg=15.0)
    truth = pd.read_csv(path / "mav0" / "cam0" / "truth.csv")
    t0 = int(pd.read_csv(path / "mav0" / "imu0" / "data.csv").iloc[0, 0])
    tc = (truth["t_capture_ns"].to_numpy() - t0) * 1e-9
    events = yaml.safe_load((path / "sim_truth.yaml").read_text())["vision_events"]
    smoke = [e for e in events if e["kind"] == "smoke"]
    assert len(smoke) == 2
    for e in smoke:
        after = np.flatnonzero((tc >= e["t1_s"]) & (tc < e["t1_s"] + 0.5))
        good = [obs[i] is not None and obs[i].is_good for i in after]
        assert len(good) >= 10 and np.mean(good) >= 0.8, (e, np.mean(good))


def test_a_usual_sharpness_learned_in_smoke_does_not_flag_the_rest_of_the_pass(tracked):
    """The camera nearly level (gtaw-side seed 3, 14 s, 2° elevation): in the second smoke
    the tracker switched to the raw grey levels and learned their usual sharpness anew from
    its first good frame there, inside the smoke, whose bright haze sharpened the dark torch
    (edge gradient 14.8 against 7.2-7.7 after it).  Every arc-lit frame after the smoke was
    then flagged smoke until the pass ended (0.9 s, none good).  A steady run of such flags
    re-learns the usual values (TrackerSettings.smoke_relearn_frames): most of the frames
    from 0.5 s after the smoke to the arc's end are good, and none of them wrong."""
    import yaml

    path, obs = tracked("gtaw-side", seed=3, duration_s=14.0, camera_elevation_deg=2.0)
    truth = pd.read_csv(path / "mav0" / "cam0" / "truth.csv")
    t0 = int(pd.read_csv(path / "mav0" / "imu0" / "data.csv").iloc[0, 0])
    tc = (truth["t_capture_ns"].to_numpy() - t0) * 1e-9
    st = yaml.safe_load((path / "sim_truth.yaml").read_text())
    smoke = [e for e in st["vision_events"] if e["kind"] == "smoke"]
    last = max(smoke, key=lambda e: e["t1_s"])
    after = np.flatnonzero((tc >= last["t1_s"] + 0.5) & (tc < st["timeline"]["t_arc_off_s"]))
    good = [obs[i] is not None and obs[i].is_good for i in after]
    assert len(good) >= 10 and np.mean(good) >= 0.7, np.mean(good)
    err = [abs((obs[i].angle_rad - truth["axis_angle_rad"][i] + np.pi) % (2 * np.pi) - np.pi)
           for i in after if obs[i] is not None and obs[i].is_good]
    assert np.degrees(max(err)) < 1.0
