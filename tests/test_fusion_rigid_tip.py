"""The rigid-torch tip: under the arc's glare the tip is the body's end plus a learned distance.

The tracker can only place the tip while the glare hides the electrode (its placement is
biased along the axis), but the step where the torch's body ends stays visible.  Frames
whose electrode is seen teach the distance D from that end to the tip along the filter's
torch axis; placed tips are then replaced by end + D a in 3-D.
"""

import numpy as np
import pytest

from weldsense import pipeline
from weldsense.fusion import FusionEstimator, FusionSettings, Geometry, observations_to_rows
from weldsense.fusion import layout as L
from weldsense.fusion.kernels import rigid_distance, rigid_place
from weldsense.fusion.synthetic import make_run, to_session
from weldsense.geometry import quantities as Q
from weldsense.geometry import quaternion as quat

D_TRUE = 0.04  # m, body end -> tip
GLARE = (4.0, 9.0)  # s of capture time: the electrode hidden, the tip only placed
BIAS_PX = -6.0  # the placed tip's error along the image axis (toward the torch)


def test_distance_and_placement_against_least_squares_and_construction():
    rng = np.random.default_rng(5)
    for _ in range(50):
        C = rng.normal(0.0, 0.2, 3) + np.array([0.0, -0.45, 0.1])
        a = rng.normal(0.0, 1.0, 3) + np.array([0.0, 0.0, -2.0])
        a /= np.linalg.norm(a)
        T = np.array([rng.uniform(-0.05, 0.05), 0.0, rng.uniform(0.0, 0.01)])
        D = rng.uniform(0.01, 0.08)
        E = T - D * a
        r = (E - C) / np.linalg.norm(E - C)
        # D from the tip and the end's ray: least squares of T − D a = C + l r over (D, l)
        sol = np.linalg.lstsq(np.column_stack([a, r]), T - C, rcond=None)[0]
        assert rigid_distance(*(T - C), *a, *r) == pytest.approx(sol[0], abs=1e-12)
        assert sol[0] == pytest.approx(D, abs=1e-12)
        # ... and back: the point D beyond the ray's end that lies on y = 0 is the tip
        np.testing.assert_allclose(rigid_place(*C, *r, *a, D), T, atol=1e-12)
    # a ray along the plane, or an axis along the ray, cannot place / measure anything
    assert np.isnan(rigid_place(0.0, -0.4, 0.1, 1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.04)[0])
    assert np.isnan(rigid_distance(0.0, 0.4, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 0.0))


def _with_body_end(run, rng, clear=(0.0, 0.5, 1.0), body_only_after=np.inf, jitter_px=0.0, before=None):
    """The synthetic run's observations as a tracker with a body end would give them: the
    end's pixel (truth + 0.3 px noise) and ray; inside GLARE the tip placed BIAS_PX along
    the axis (± jitter_px; quality 0.3, σ 3 px), elsewhere as ``clear`` says (its error
    along the axis in px, σ px, quality: by default measured, quality 1, σ 0.5 px) —
    from capture time ``body_only_after`` on, on the body's end only (+3 px, σ 4 px,
    quality 0.5)."""
    cam = run.camera
    out = []
    for stamp, ob in run.observations:
        if ob is None:
            out.append((stamp, ob))
            continue
        tc = stamp - run.latency_s
        k = int(np.clip(np.searchsorted(run.t, tc), 1, len(run.t) - 1))
        w = (tc - run.t[k - 1]) / (run.t[k] - run.t[k - 1])
        q = quat.normalize((1 - w) * run.q_WT[k - 1] + w * run.q_WT[k])
        p = (1 - w) * run.p_tip[k - 1] + w * run.p_tip[k]
        a = quat.rotate(q, [0.0, 0.0, 1.0])
        end_uv = cam.project((p - D_TRUE * a)[None])[0] + 0.3 * rng.standard_normal(2)
        ray, _ = cam.ray_world(end_uv[None])
        glare = GLARE[0] <= tc < GLARE[1]
        off, sig, tq = clear if tc < body_only_after else (3.0, 4.0, 0.5)
        if before is not None and tc < GLARE[0]:
            off, sig, tq = before
        if glare:
            off, sig, tq = BIAS_PX + jitter_px * rng.standard_normal(), 3.0, 0.3
        tip_uv = ob.tip_uv + off * ob.axis_uv
        r_tip, c0 = cam.ray_world(tip_uv[None])
        ob.tip_uv = tip_uv
        ob.tip_W = c0 + (-c0[1] / r_tip[0, 1]) * r_tip[0]
        ob.diagnostics = dict(tip_sigma_px=sig, tip_quality=tq,
                              tip_sigma_across_px=0.3, body_end_uv=tuple(end_uv), body_end_sigma_px=0.3,
                              body_end_ray_W=ray[0] / np.linalg.norm(ray[0]))
        out.append((stamp, ob))
    return out


@pytest.fixture(scope="module")
def glare_run():
    run = make_run(duration_s=12.0, seed=21)
    run.observations = _with_body_end(run, np.random.default_rng(21))
    return run


def _ctwd_error_mm(run, est, window):
    tt = (est.t_ns.to_numpy() - est.t_ns.to_numpy()[0]) * 1e-9
    m = (tt >= window[0] + 0.5) & (tt < window[1])
    k = np.clip(np.searchsorted(run.t, tt[m]), 0, len(run.t) - 1)
    err = est.ctwd_mm.to_numpy()[m] - 1000.0 * Q.ctwd(run.q_WT[k], run.p_tip[k])
    return float(np.sqrt(np.nanmean(err**2)))


def test_the_rigid_torch_removes_the_placed_tips_bias(glare_run):
    run = glare_run
    s = to_session(run)
    res = pipeline.process(s, observations=run.observations)
    res_off = pipeline.process(s, observations=run.observations, settings=FusionSettings(rigid_tip=0.0))
    est, off = res.estimates, res_off.estimates
    e_rigid, e_placed = _ctwd_error_mm(run, est, GLARE), _ctwd_error_mm(run, off, GLARE)
    # the summary says what the rigid torch did: its distance, the glare's frames it placed
    rt = res.summary["rigid_tip"]
    assert rt["distance_mm"] == pytest.approx(1000.0 * D_TRUE, abs=0.3)
    n_glare = sum(1 for st, o in run.observations if o is not None and GLARE[0] <= st - run.latency_s < GLARE[1])
    assert 0.9 * n_glare <= rt["frames_placed"] <= n_glare
    assert res_off.summary["rigid_tip"]["frames_placed"] == 0
    # the placed tips are 6 px ≈ 3.4 mm off along the axis: without the rigid torch the fused
    # CTWD follows them (their σ is large, but nothing else measures the height)
    assert e_placed > 1.5, e_placed
    assert e_rigid < 0.3, (e_rigid, e_placed)
    # outside the glare both see the same measured tips (up to 0.3 s before it: without the
    # rigid torch the placed tips step 3.4 mm at the glare's start, and the tip smoother, which
    # takes such a run of one-signed residuals for a maneuver, follows the step over ±0.3 s)
    clear = (1.5, GLARE[0] - 0.3)
    assert _ctwd_error_mm(run, est, clear) == pytest.approx(_ctwd_error_mm(run, off, clear), abs=0.05)


def test_the_learned_distance_is_the_true_one_and_survives_a_state_restore(glare_run):
    run = glare_run
    geo = Geometry(R_TS=run.R_TS, t_TS=run.t_TS, torch_length_m=run.torch_length_m, camera=run.camera)
    rows = observations_to_rows(run.observations, run.latency_s)
    whole = FusionEstimator(FusionSettings(), geo)
    out = whole.run(run.t, run.gyr, run.acc, rows)
    st = whole.get_state()
    b = L.RIG
    assert st[b + L.RD_N] > 20
    assert st[b + L.RD_SUM] / st[b + L.RD_W] == pytest.approx(D_TRUE, abs=3e-4)
    # split at 6 s (inside the glare): the second half goes on from the saved state
    k = int(np.searchsorted(run.t, 6.0))
    j = int(np.searchsorted(rows[:, L.O_T], run.t[k]))
    first = FusionEstimator(FusionSettings(), geo)
    first.run(run.t[:k], run.gyr[:k], run.acc[:k], rows[:j])
    second = FusionEstimator(FusionSettings(), geo)
    second.set_state(first.get_state())
    tail = second.run(run.t[k:], run.gyr[k:], run.acc[k:], rows[j:])
    np.testing.assert_allclose(tail.tip_W, out.tip_W[k:], atol=1e-12)
    # the glare frames were placed by the rigid torch: their tip measurement is the truth's
    d = out.frame_diag
    in_glare = (rows[:, L.O_T] >= GLARE[0] + 0.5) & (rows[:, L.O_T] < GLARE[1]) & np.isfinite(d[:, L.D_TIP_Z + 2])
    assert in_glare.sum() > 100
    tc = rows[in_glare, L.O_T]
    z_true = np.interp(tc, run.t, run.p_tip[:, 2])
    assert np.sqrt(np.mean((d[in_glare, L.D_TIP_Z + 2] - z_true) ** 2)) < 2e-4


def test_a_body_end_far_from_the_placed_tip_is_not_trusted(glare_run):
    """An end found somewhere else (the step of a glove, the saturated glare's rim) puts the
    rigid tip more than 3 σ from the tracker's own placement: the tracker's tip is kept."""
    run = glare_run
    moved = []
    for stamp, ob in run.observations:
        if ob is not None and GLARE[0] <= stamp - run.latency_s < GLARE[1]:
            d = dict(ob.diagnostics)
            uv = np.asarray(d["body_end_uv"]) - 40.0 * ob.axis_uv  # 40 px up the handle
            ray, _ = run.camera.ray_world(uv[None])
            d["body_end_ray_W"] = ray[0] / np.linalg.norm(ray[0])
            ob = type(ob)(**{**ob.__dict__, "diagnostics": d})
        moved.append((stamp, ob))
    s = to_session(run)
    est = pipeline.process(s, observations=moved).estimates
    off = pipeline.process(s, observations=moved, settings=FusionSettings(rigid_tip=0.0)).estimates
    np.testing.assert_allclose(est.ctwd_mm.to_numpy(), off.ctwd_mm.to_numpy(), atol=1e-9, equal_nan=True)




def _ctwd_bias_mm(run, est, window):
    """Mean signed CTWD error (mm) over a window of capture time (its first 0.5 s left out)."""
    tt = (est.t_ns.to_numpy() - est.t_ns.to_numpy()[0]) * 1e-9
    m = (tt >= window[0] + 0.5) & (tt < window[1])
    k = np.clip(np.searchsorted(run.t, tt[m]), 0, len(run.t) - 1)
    return float(np.nanmean(est.ctwd_mm.to_numpy()[m] - 1000.0 * Q.ctwd(run.q_WT[k], run.p_tip[k])))


def _speed_error_mm_s(run, est, windows):
    """RMS travel-speed error (mm/s) over windows of time."""
    tt = (est.t_ns.to_numpy() - est.t_ns.to_numpy()[0]) * 1e-9
    m = np.zeros(len(tt), bool)
    for a, b in windows:
        m |= (tt >= a) & (tt < b)
    truth = np.interp(tt[m], run.t, 1000.0 * Q.travel_speed(run.t, run.p_tip[:, 0]))
    return float(np.sqrt(np.nanmean((est.travel_speed_mm_s.to_numpy()[m] - truth) ** 2)))


def test_without_a_sighting_live_learns_nothing_and_offline_pools_the_placements():
    """No frame shows the electrode: the clear frames' tips sit on the body's end (quality
    0.5, the stick-out placed mid-way: +3 px off), the glare's wander (−6 ± 2 px).  Live,
    carrying an early placement through the glare would only repeat its error: the causal
    filter learns nothing from them.  Offline the whole pass is there: every placement
    places the same rigid distance, so their weighted mean (−2.8 px from the truth) places
    all of them — the tip keeps one error through the pass instead of jumping by 9 px where
    the glare begins and ends, and the travel speed loses those jumps."""
    run = make_run(duration_s=12.0, seed=23)
    run.observations = _with_body_end(run, np.random.default_rng(23), clear=(3.0, 4.0, 0.5), jitter_px=2.0)
    s = to_session(run)
    causal = FusionSettings(tip_smooth=0.0)
    live = pipeline.process(s, observations=run.observations, settings=causal).estimates
    live_off = pipeline.process(s, observations=run.observations,
                                settings=FusionSettings(tip_smooth=0.0, rigid_tip=0.0)).estimates
    np.testing.assert_allclose(live.ctwd_mm.to_numpy(), live_off.ctwd_mm.to_numpy(), atol=1e-9, equal_nan=True)

    res = pipeline.process(s, observations=run.observations)
    off = pipeline.process(s, observations=run.observations, settings=FusionSettings(rigid_tip=0.0)).estimates
    rt = res.summary["rigid_tip"]
    assert rt["distance_mm"] is None and rt["offline_distance_from"] == "placements"
    assert res.summary["rigid_tip_replaced"] > 0.8 * sum(1 for _, o in run.observations if o is not None)
    est = res.estimates
    clear_a, glare, clear_b = (1.5, GLARE[0]), GLARE, (GLARE[1], 11.5)
    # the tracker's placements: the CTWD's error changes by the placements' 9 px (≈ 5 mm;
    # the glare's −6 px, toward the torch, lifts the tip)
    b_off = [_ctwd_bias_mm(run, off, w) for w in (clear_a, glare, clear_b)]
    assert b_off[1] - b_off[0] > 3.5 and b_off[1] - b_off[2] > 3.5, b_off
    # pooled: one error all through, about the placements' weighted mean (−2.8 px ≈ +1.6 mm
    # of CTWD), smaller than the placements' own in either part
    b = [_ctwd_bias_mm(run, est, w) for w in (clear_a, glare, clear_b)]
    assert max(b) - min(b) < 0.4, b
    assert abs(np.mean(b)) < min(abs(np.mean(b_off[::2])), abs(b_off[1])), (b, b_off)
    # ... and the travel speed loses the jumps (here 0.15 against 0.54 mm/s; on other
    # seeds the smoother's lag through the run's sudden speed shifts dominates both, so
    # only the direction is asserted)
    whole = [(1.5, 12.0)]
    e_speed, e_speed_off = _speed_error_mm_s(run, est, whole), _speed_error_mm_s(run, off, whole)
    assert e_speed < e_speed_off, (e_speed, e_speed_off)


def _stated(run, d_m):
    s = to_session(run)
    s.rig.body_end_to_tip_m = d_m
    return s


def test_a_stated_distance_places_every_tip_live_and_offline_without_a_sighting():
    """The same pass with no electrode sighting, and the distance measured on the torch
    stated in weld.yaml (torch.body_end_to_tip_m): it places the tips from the first frame,
    live as well as offline, and the CTWD is right all through; stated 1 mm long, the tip
    sits 1 mm further along the axis (the CTWD ~1 mm short) — the statement is used as given."""
    run = make_run(duration_s=12.0, seed=23)
    run.observations = _with_body_end(run, np.random.default_rng(23), clear=(3.0, 4.0, 0.5), jitter_px=2.0)
    windows = ((1.5, GLARE[0]), GLARE, (GLARE[1], 11.5))
    for settings in (FusionSettings(tip_smooth=0.0), FusionSettings()):
        res = pipeline.process(_stated(run, D_TRUE), observations=run.observations, settings=settings)
        for w in windows:
            assert _ctwd_error_mm(run, res.estimates, w) < 0.4, (settings.tip_smooth, w)
        assert res.summary["rigid_tip"]["stated_distance_mm"] == pytest.approx(1000.0 * D_TRUE)
    assert res.summary["rigid_tip"]["offline_distance_from"] == "stated"
    assert res.summary["rigid_tip"]["offline_distance_mm"] == pytest.approx(1000.0 * D_TRUE)
    long = pipeline.process(_stated(run, D_TRUE + 0.001), observations=run.observations).estimates
    a = quat.rotate(run.q_WT, [0.0, 0.0, 1.0])
    expect = 1000.0 * 0.001 * np.mean(np.abs(a[:, 2]))  # 1 mm along the axis, seen as height
    for w in windows:
        assert _ctwd_bias_mm(run, long, w) == pytest.approx(-expect, abs=0.3), w


def test_a_statement_is_combined_with_the_sightings_or_dropped_when_they_disagree(glare_run, caplog):
    """Measured tips (σ 0.5 px, ≈ 0.3 mm at the tip) all through the clear parts.  Their
    errors share the electrode end's bias, so together they weigh as one such frame against
    the statement's σ 0.5 mm: a statement 0.3 mm long moves the distance by the two's
    variance ratio, one 2 mm off (over 3 σ of their difference) is dropped, with a warning,
    and the CTWD is then as good as without it."""
    from weldsense.fusion.estimator import pack_coefficients

    run = glare_run
    unstated = pipeline.process(to_session(run), observations=run.observations)
    assert unstated.summary["rigid_tip"]["offline_distance_from"] == "electrode"
    assert unstated.summary["rigid_tip"]["stated_distance_used"] is None
    d_s = unstated.summary["rigid_tip"]["offline_distance_mm"]
    near = pipeline.process(_stated(run, D_TRUE + 0.0003), observations=run.observations)
    rt = near.summary["rigid_tip"]
    assert rt["offline_distance_from"] == "electrode and stated" and rt["stated_distance_used"] is True
    # the combination by variances (v_s a typical sighting's, from the causal filter's sums)
    geo = Geometry(R_TS=run.R_TS, t_TS=run.t_TS, torch_length_m=run.torch_length_m, camera=run.camera)
    est = FusionEstimator(FusionSettings(), geo)
    est.run(run.t, run.gyr, run.acc, observations_to_rows(run.observations, near.summary["time_offset_s"]))
    st = est.get_state()
    v_s = st[L.RIG + L.RD_VAR] / st[L.RIG + L.RD_W]
    v_0 = pack_coefficients(FusionSettings(), geo)[L.C_RIGID_D0_VAR]
    expect = (d_s / v_s + 1000.0 * (D_TRUE + 0.0003) / v_0) / (1.0 / v_s + 1.0 / v_0)
    assert rt["offline_distance_mm"] == pytest.approx(expect, abs=0.02)
    assert d_s < rt["offline_distance_mm"] < 1000.0 * (D_TRUE + 0.0003)
    with caplog.at_level("WARNING"):
        far = pipeline.process(_stated(run, D_TRUE + 0.002), observations=run.observations)
    rt = far.summary["rigid_tip"]
    assert rt["offline_distance_from"] == "electrode" and rt["stated_distance_used"] is False
    assert "disagrees" in caplog.text and "torch.body_end_to_tip_m" in caplog.text
    assert rt["offline_distance_mm"] == pytest.approx(d_s, abs=1e-9)
    e, e0 = _ctwd_error_mm(run, far.estimates, GLARE), _ctwd_error_mm(run, unstated.estimates, GLARE)
    assert e < e0 + 0.05, (e, e0)


def test_the_seen_electrodes_distance_also_places_later_body_end_tips():
    """Electrode-seen frames (exact) first, body-end frames (+3 px) from 2.5 s on: the
    glare and the later body-end frames are placed from the electrode's distance."""
    run = make_run(duration_s=12.0, seed=24)
    run.observations = _with_body_end(run, np.random.default_rng(24), body_only_after=2.5)
    est = pipeline.process(to_session(run), observations=run.observations).estimates
    assert _ctwd_error_mm(run, est, GLARE) < 0.3
    assert _ctwd_error_mm(run, est, (GLARE[1], 11.5)) < 0.3


def test_offline_the_whole_pass_teaches_the_distance():
    """Before the arc the electrode is only glimpsed (sightings 3 px short, σ 3 px, quality
    0.6); after it, it is measured (exact, σ 0.5 px).  Live, the glare is placed from the
    short sightings; ``process`` places it again with the distance learned over the whole
    pass, before the smoother reads the tips — the causal rows (what live shows) unchanged."""
    run = make_run(duration_s=12.0, seed=25)
    run.observations = _with_body_end(run, np.random.default_rng(25), before=(-3.0, 3.0, 0.6))
    s = to_session(run)
    res = pipeline.process(s, observations=run.observations)
    causal = pipeline.process(s, observations=run.observations, settings=FusionSettings(tip_smooth=0.0))
    assert res.summary["rigid_tip_replaced"] > 100
    assert _ctwd_error_mm(run, causal.estimates, GLARE) > 1.0
    assert _ctwd_error_mm(run, res.estimates, GLARE) < 0.3
    # the live filter's own rows are the causal ones: the last row (no frame after it to
    # smooth with) is the same either way
    assert res.estimates.tip_z_mm.iloc[-1] == pytest.approx(causal.estimates.tip_z_mm.iloc[-1], abs=1e-9)


def test_a_placed_tip_carries_its_own_error_not_the_shared_distances():
    """σ_w² = (σ_e Z_C / f_x)² + D̂² σ_θ²: the learned distance's own variance is the same
    offset in every placed frame, so it is left out of each frame's noise — but it still
    refuses a placement that would be no surer than the tracker's own."""
    from weldsense.fusion.estimator import pack_coefficients
    from weldsense.fusion.kernels import _rigid_placement

    c = pack_coefficients(FusionSettings(), Geometry())
    C = np.array([0.0, -0.4, 0.1])
    c[L.C_CAM_C : L.C_CAM_C + 3] = C
    c[L.C_FX] = fx = 600.0
    a = np.array([0.2, 0.0, -1.0])
    a /= np.linalg.norm(a)
    T = np.array([0.01, 0.0, 0.012])
    D = 0.04
    r = (T - D * a - C) / np.linalg.norm(T - D * a - C)
    o = np.full(L.N_OBS, np.nan)
    o[L.O_END : L.O_END + 3] = r
    o[L.O_END_SIG], o[L.O_TSIG], o[L.O_TQ] = 0.3, 3.0, 0.3
    zc, p_th = 0.4, 1e-6
    scale = zc / fx
    want = np.hypot(0.3 * scale, D * np.sqrt(p_th)) / scale
    for var_d in (0.0, (0.3e-3) ** 2, (0.8e-3) ** 2):
        t0, t1, t2, sig = _rigid_placement(c, o, *T, zc, *a, D, var_d, p_th)
        np.testing.assert_allclose([t0, t1, t2], T, atol=1e-12)
        assert sig == pytest.approx(want, rel=1e-12)
    # a distance known no better than the tracker's own placement (3 px / 0.3) places nothing
    assert np.isnan(_rigid_placement(c, o, *T, zc, *a, D, (10.0 * scale) ** 2, p_th)[0])


def test_live_places_with_the_stated_distance_as_the_batch_does():
    """The live processor builds its filter with weld.yaml's distance too: its settled rows'
    CTWD are the causal batch's, and right in the glare without a sighting."""
    run = make_run(duration_s=8.0, seed=26)
    run.observations = _with_body_end(run, np.random.default_rng(26), clear=(3.0, 4.0, 0.5), jitter_px=2.0)
    s = _stated(run, D_TRUE)
    causal = FusionSettings(smooth_orientation=0, tip_smooth=0.0)
    res = pipeline.process(s, observations=run.observations, settings=causal)
    lp = pipeline.LiveProcessor(s.camera, s.rig, s.imu_sensor, settings=causal,
                                time_offset_s=res.summary["time_offset_s"], t0_ns=s.t0_ns)
    rows, j, obs = [], 0, run.observations
    for k in range(len(s.imu.t)):
        while j < len(obs) and obs[j][0] <= s.imu.t[k]:
            lp.push_observation(*obs[j])
            j += 1
        lp.push_imu(s.imu.t[k], s.imu.gyr[k], s.imu.acc[k])
        rows += lp.final_rows()
    rows += lp.flush()
    assert len(rows) == len(res.estimates)
    live_ctwd = np.array([r["ctwd_mm"] for r in rows], float)
    np.testing.assert_allclose(live_ctwd, res.estimates.ctwd_mm.to_numpy(), atol=1e-9, equal_nan=True)
    assert _ctwd_error_mm(run, res.estimates, (GLARE[0], 7.5)) < 0.4
