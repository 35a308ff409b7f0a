"""Ambiguous marker frames: the prediction picks which of the two IPPE solutions is the torch,
the frame's marker origin then corrects the tip, and its rotation never the attitude."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from weldsense.fusion import FusionEstimator, FusionSettings, Geometry, observations_to_rows
from weldsense.fusion import layout as L
from weldsense.fusion.synthetic import make_run
from weldsense.geometry import pose
from weldsense.geometry import quaternion as quat

T_TM = np.array([0.0, 0.02, -0.06])  # the marker's origin in T: 6 cm up the torch, 2 cm aside
WINDOW = (3.0, 10.0)  # capture times (s) whose frames are made ambiguous


def _ambiguous_run(seed):
    """A marker run whose frames in WINDOW are ambiguous: a mirror solution 20° off (a turn
    about W's vertical, across the side camera's line of sight) beside the true one, either
    of them first at random, as the tracker reports them; the others carry the marker's
    origin too.  Returns (run, observations, which of each ambiguous frame's two is right)."""
    run = make_run(duration_s=12.0, seed=seed, marker=True)
    rng = np.random.default_rng(seed)
    flip = quat.from_rotvec(np.radians(20.0) * np.array([0.0, 0.0, 1.0]))
    out, right = [], []
    for stamp, ob in run.observations:
        if ob is None:
            out.append((stamp, ob))
            continue
        R, p = ob.pose_WT[:3, :3], ob.pose_WT[:3, 3]
        dg = dict(marker_origin_W=p + R @ T_TM + 0.0002 * rng.standard_normal(3),
                  marker_origin_cov_W=np.eye(3) * 0.0002**2, marker_origin_T=T_TM.copy())
        if WINDOW[0] <= stamp - run.latency_s < WINDOW[1]:
            wrong = pose.from_quat(quat.multiply(flip, quat.from_matrix(R)), p)
            first = int(rng.integers(2))  # 0: the true solution first
            a, b = (ob.pose_WT, wrong) if first == 0 else (wrong, ob.pose_WT)
            dg.update(pose_WT_alt=b, pose_cov_alt=ob.pose_cov.copy(), quality_resolved=ob.quality)
            ob = replace(ob, pose_WT=a, quality=0.3, reason="ambiguous", diagnostics=dg)
            right.append(first)
        else:
            ob = replace(ob, diagnostics=dg)
        out.append((stamp, ob))
    return run, out, np.array(right)


def _fuse(run, observations, **kw):
    geo = Geometry(R_TS=run.R_TS, t_TS=run.t_TS, torch_length_m=run.torch_length_m, camera=run.camera, marker=True)
    rows = observations_to_rows(observations, run.latency_s)
    return FusionEstimator(FusionSettings(**kw), geo).run(run.t, run.gyr, run.acc, rows)


def _window(run):
    return (run.t >= WINDOW[0] + 0.5) & (run.t < WINDOW[1])


@pytest.mark.parametrize("seed", [41, 42])
def test_the_prediction_picks_the_true_solution_and_the_origin_keeps_the_tip(seed):
    run, obs, right = _ambiguous_run(seed)
    fo = _fuse(run, obs)
    br = fo.frame_diag[:, L.D_BRANCH]
    amb = np.isfinite(br)
    assert amb.sum() == len(right)
    # every ambiguous frame resolved, each to the true solution
    assert (br[amb] >= 0).mean() >= 0.95
    picked = br[amb] >= 0
    np.testing.assert_array_equal(br[amb][picked], right[picked])
    # the tip: the origins keep it within a millimetre through the 7 s; without them it is
    # dead-reckoned from the IMU (several times worse)
    off = _fuse(run, obs, marker_resolve_ambiguity=0.0)
    w = _window(run)
    err = np.linalg.norm(fo.tip_W[w] - run.p_tip[w], axis=1)
    err_off = np.linalg.norm(off.tip_W[w] - run.p_tip[w], axis=1)
    assert np.sqrt(np.mean(err**2)) < 1e-3
    assert np.sqrt(np.mean(err**2)) < 0.5 * np.sqrt(np.nanmean(err_off**2))
    # the attitude through the window is the IMU's, the same as with the frames unused: their
    # rotations never corrected it
    np.testing.assert_allclose(fo.q_WT[w], off.q_WT[w], atol=1e-12)
    ang = np.degrees([quat.angle_between(a, b) for a, b in zip(fo.q_WT[w], run.q_WT[w], strict=True)])
    assert np.sqrt(np.mean(ang**2)) < 1.0


def test_an_ambiguous_frame_is_not_used_before_the_orientation_is_fixed():
    """Ambiguous from the first frame on: no prediction to choose by, so none of those frames
    is used; the first unambiguous frames fix the orientation, and the ambiguous ones after
    them are resolved."""
    run, obs, _ = _ambiguous_run(43)
    n0 = 30
    early = [(st, replace(ob, quality=0.3, reason="ambiguous",
                          diagnostics=dict(ob.diagnostics, pose_WT_alt=ob.pose_WT, pose_cov_alt=ob.pose_cov,
                                           quality_resolved=0.9)) if ob is not None else None)
             for st, ob in obs[:n0]] + obs[n0:]
    fo = _fuse(run, early)
    assert sum(ob is not None for _, ob in early[:n0]) >= 25
    assert not (fo.frame_diag[:n0, L.D_USED] == 1.0).any()
    assert np.isnan(fo.frame_diag[:n0, L.D_BRANCH]).all()
    later = fo.frame_diag[n0:, L.D_BRANCH]
    assert (later[np.isfinite(later)] >= 0).mean() >= 0.95
