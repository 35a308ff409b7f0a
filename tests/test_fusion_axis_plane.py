"""The silhouette's axis measured as a plane through the camera centre (vision_axis_plane).

The tracker's plane against the simulator's true axis; the filter's plane residual
(kernels.predict_plane) against its closed form with scipy ``Rotation``; the fused angles
with the plane against those with the in-image angle on the same real-tracker pass.
"""

import numpy as np
import pandas as pd
import pytest
from scipy.spatial.transform import Rotation

from weldsense import pipeline
from weldsense.fusion import FusionSettings, Geometry
from weldsense.fusion import layout as L
from weldsense.fusion.estimator import pack_coefficients
from weldsense.fusion.kernels import predict_plane
from weldsense.geometry import quaternion as quat
from weldsense.session.reader import load_session


def _coefficients(cam_centre):
    c = pack_coefficients(FusionSettings(), Geometry())
    c[L.C_CAM_C : L.C_CAM_C + 3] = cam_centre
    return c


def test_the_plane_residual_is_the_rotation_about_the_tip_ray_that_holds_the_axis():
    rng = np.random.default_rng(4)
    C = np.array([0.02, -0.35, 0.10])
    c = _coefficients(C)
    for _ in range(20):
        R = Rotation.from_rotvec(rng.normal(0.0, 0.4, 3)) * Rotation.from_euler("x", 180, degrees=True)
        qx, qy, qz, qw = R.as_quat()
        a = R.apply([0.0, 0.0, 1.0])
        p = np.array([rng.uniform(-0.05, 0.05), rng.uniform(-0.01, 0.01), rng.uniform(0.0, 0.02)])
        r = (p - C) / np.linalg.norm(p - C)
        n = np.cross(r, a)
        n /= np.linalg.norm(n)
        # the plane through C and the axis holds it: zero
        assert abs(predict_plane(c, qw, qx, qy, qz, *n, *p)) < 1e-12
        # that plane turned by δ about the ray to the tip: the residual is −δ (it takes −δ back)
        for delta in (1e-3, -4e-3):
            n2 = Rotation.from_rotvec(delta * r).apply(n)
            assert predict_plane(c, qw, qx, qy, qz, *n2, *p) == pytest.approx(np.tan(delta), rel=1e-9, abs=1e-12)


def test_an_axis_seen_end_on_gives_no_plane_residual():
    C = np.array([0.0, -0.4, 0.0])
    c = _coefficients(C)
    p = np.zeros(3)
    R = Rotation.from_euler("x", -90, degrees=True)  # z_T along +y: along the ray
    qx, qy, qz, qw = R.as_quat()
    assert np.isnan(predict_plane(c, qw, qx, qy, qz, 1.0, 0.0, 0.0, *p))


def _plane_and_angle_errors(path, obs):
    s = load_session(path)
    truth = pd.read_csv(path / "mav0" / "cam0" / "truth.csv")
    tt = (truth.t_ns.to_numpy() - s.t0_ns) * 1e-9
    tc = (truth.t_capture_ns.to_numpy() - s.t0_ns) * 1e-9
    ep, ea = [], []
    for o in obs:
        if o is None or not o.is_good:
            continue
        n = o.diagnostics["axis_plane_W"]
        j = int(np.argmin(np.abs(tt - o.t)))
        q = quat.normalize(np.array([np.interp(tc[j], s.truth.t, s.truth.q[:, i]) for i in range(4)]))
        a = quat.rotate(q, np.array([0.0, 0.0, 1.0]))
        ep.append(np.degrees(np.arcsin(abs(float(n @ a)))))
        ea.append(np.degrees(abs((o.angle_rad - truth.axis_angle_rad[j] + np.pi) % (2 * np.pi) - np.pi)))
    return np.array(ep), np.array(ea)


def test_the_trackers_plane_holds_the_true_axis_closer_than_its_angle_matches(tracked):
    """The fitted line is local; through the simulator's barrel lens (k1 ≈ −0.2) its angle
    drifts from the chord's as the torch moves, the plane through it does not.  Measured
    (gtaw-side seed 2, 20 s, good frames): angle 0.114° RMS, plane 0.074°."""
    path, obs = tracked("gtaw-side", seed=2, duration_s=20.0)
    ep, ea = _plane_and_angle_errors(path, obs)
    assert len(ep) > 400
    rms = lambda e: float(np.sqrt(np.mean(e**2)))  # noqa: E731
    assert rms(ep) < 0.2 and rms(ep) < 0.9 * rms(ea), (rms(ep), rms(ea))


def test_the_fused_travel_angle_gains_from_the_plane_and_the_ctwd_keeps(tracked):
    """Same real-tracker pass, the axis measured by the plane or by the angle.  The rigid
    tip's distance is left to the sightings (weld.yaml's stated one removed), whose 3-D
    distance rests on the axis.  Measured: travel 0.079 → 0.056°, CTWD 0.324 → 0.388 mm
    (0.123 → 0.134 mm while the electrode's tip was put l_p / 2 past its half-level crossing,
    right for this pass's ground point, which is about as bright as the rod; l_p / 4, the middle
    of the range a point of unknown brightness leaves, puts its tips 0.2 px short, and a sighted
    distance is all this CTWD rests on here).  Both inside the 0.5 mm the fusion issue asks."""
    from weldsense.geometry import quantities as Q

    path, obs = tracked("gtaw-side", seed=2, duration_s=20.0)
    s = load_session(path)
    s.rig.body_end_to_tip_m = None
    obs = [o for o in obs if o is not None]

    def errs(settings):
        df = pipeline.process(s, observations=obs, settings=settings).estimates
        tt = (df.t_ns.to_numpy() - s.t0_ns) * 1e-9
        qt = quat.normalize(np.column_stack([np.interp(tt, s.truth.t, s.truth.q[:, i]) for i in range(4)]))
        pt = np.column_stack([np.interp(tt, s.truth.t, s.truth.p[:, i]) for i in range(3)])
        m = tt > 3.0
        rms = lambda e: float(np.sqrt(np.nanmean(np.asarray(e)[m] ** 2)))  # noqa: E731
        return (rms(df.travel_angle_deg - np.degrees(Q.travel_angle(qt))), rms(df.ctwd_mm - 1000 * Q.ctwd(qt, pt)))

    plane, angle = errs(FusionSettings()), errs(FusionSettings(vision_axis_plane=0))
    assert plane[0] < 0.85 * angle[0] and plane[1] < 0.5, (plane, angle)
