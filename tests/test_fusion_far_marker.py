"""Marker mode with the camera at 0.7 m (a 26 px marker): the arc's light clips the margin
beside an edge on most frames, which draws that edge in by a tenth of a pixel and tilts the
pose by about a degree about the seam.  The pose's covariance carries that edge's unknown
offset (vision.marker.refine_quad), so it is honest and the fusion takes the tilt from
gravity where the marker cannot give it."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from weldsense import pipeline
from weldsense.geometry import quantities as Q
from weldsense.geometry import quaternion as quat
from weldsense.session.reader import load_session
from weldsense.vision import track_session


@pytest.fixture(scope="module", params=[3, 4])
def far_marker(request, sim_session):
    s = load_session(sim_session("gmaw-marker", seed=request.param, duration_s=6.0, camera_distance_m=0.7))
    obs = track_session(s)
    return s, obs, pipeline.process(s, observations=obs)


def test_the_far_markers_pose_covariance_is_honest(far_marker):
    """χ²(3) of the good frames' rotation error against their covariance: median 2.37 if
    honest (5.4 and 7.4 on these passes with the corners' noise alone)."""
    s, obs, res = far_marker
    tr, tau = s.truth, res.summary["time_offset_s"]
    chi = []
    for o in obs:
        if o.is_good and o.pose_cov is not None:
            k = int(np.argmin(np.abs(tr.t - (o.t - tau))))
            r = cv2.Rodrigues(o.pose_WT[:3, :3] @ quat.to_matrix(tr.q[k]).T)[0].ravel()
            chi.append(float(r @ np.linalg.solve(o.pose_cov[:3, :3], r)))
    assert len(chi) >= 100
    assert 1.0 < np.median(chi) < 4.0, np.median(chi)
    assert sum(o.diagnostics["edges_clipped"] > 0 for o in obs) >= 0.3 * len(obs)


def test_the_far_markers_fused_work_angle(far_marker):
    """Fused work angle RMSE after 3 s under 0.6° (1.04° and 1.05° when the clipped edges'
    offset was left out of the covariance); travel angle and the time offset stay good."""
    s, obs, res = far_marker
    df, tr = res.estimates, s.truth
    tt = (df.t_ns.to_numpy() - s.t0_ns) * 1e-9
    qt = quat.normalize(np.column_stack([np.interp(tt, tr.t, tr.q[:, i]) for i in range(4)]))
    late = tt > 3.0
    work = df.work_angle_deg.to_numpy()[late] - np.degrees(Q.work_angle(qt[late]))
    travel = df.travel_angle_deg.to_numpy()[late] - np.degrees(Q.travel_angle(qt[late]))
    assert math.sqrt(np.mean(work**2)) < 0.6
    assert math.sqrt(np.mean(travel**2)) < 0.3


def test_a_far_pass_whose_marker_locks_on_its_other_pose_at_the_end(sim_session):
    """Seed 5 at 0.7 m, 14 s: the last second's good frames lie on the marker's other IPPE
    solution, 6–7° off, which the causal filter rejects.  Fused work angle 1.28° and speed
    0.37 mm/s while the smoother's backward filter took them (it starts there unsure of its
    heading) and while the pose's rotation counted with its covariance's diagonal alone;
    measured 0.54° and 0.23 mm/s."""
    s = load_session(sim_session("gmaw-marker", seed=5, duration_s=14.0, camera_distance_m=0.7))
    res = pipeline.process(s, observations=track_session(s))
    d = res.diagnostics
    late = d["frame_t"] > d["frame_t"].max() - 1.5
    rejected = (d["frame_used"] == 0) & np.isfinite(d["frame_nis"]) & ~(d["frame_marker_branch"] == -1)
    assert rejected[late].sum() >= 10  # the wrong frames are there, and the causal gate rejects them
    df, tr = res.estimates, s.truth
    tt = (df.t_ns.to_numpy() - s.t0_ns) * 1e-9
    qt = quat.normalize(np.column_stack([np.interp(tt, tr.t, tr.q[:, i]) for i in range(4)]))
    m = tt > 3.0
    work = df.work_angle_deg.to_numpy()[m] - np.degrees(Q.work_angle(qt[m]))
    speed = df.travel_speed_mm_s.to_numpy()[m] - np.interp(tt[m], tr.t, 1000 * Q.travel_speed(tr.t, tr.p[:, 0]))
    assert math.sqrt(np.mean(work**2)) < 0.8
    assert math.sqrt(np.nanmean(speed**2)) < 0.3
