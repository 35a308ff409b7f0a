"""LiveProcessor: settled rows equal the batch, split runs equal unsplit ones, timing never matters."""

from __future__ import annotations

import random

import numpy as np
import pytest

from weldsense import pipeline
from weldsense.fusion import FusionSettings
from weldsense.fusion.synthetic import make_run, to_session


def _wrap(d):
    return (np.asarray(d) + 180.0) % 360.0 - 180.0


def _feed(lp, s, obs, delay_seed=None, split_at=None, make=None):
    """IMU samples and observations in stamp order; observations optionally late (seeded)."""
    rng = random.Random(delay_seed) if delay_seed is not None else None
    rows, held = [], []
    j = 0
    for k in range(len(s.imu.t)):
        while j < len(obs) and obs[j][0] <= s.imu.t[k]:
            if rng is None:
                lp.push_observation(*obs[j])
            else:  # tracked elsewhere: announced now, handed over up to 5 frames later
                lp.expect(obs[j][0])
                held.append(obs[j])
                if len(held) > 5 or rng.random() < 0.3:
                    lp.push_observation(*held.pop(0))
            j += 1
        lp.push_imu(s.imu.t[k], s.imu.gyr[k], s.imu.acc[k])
        if rng is not None and held and rng.random() < 0.2:
            lp.push_observation(*held.pop(0))
        rows += lp.final_rows()
        if split_at is not None and k == split_at:
            state = lp.get_state()
            lp = make()
            lp.set_state(state)
    for item in held:
        lp.push_observation(*item)
    rows += lp.flush()
    return rows, lp


def _col(rows, c):
    return np.array([r[c] for r in rows], float)


# offline, process also smooths the orientation with the pass played backwards, which live
# cannot: the live rows are compared with the batch's causal filter
CAUSAL = FusionSettings(smooth_orientation=0)


@pytest.fixture(scope="module")
def run():
    r = make_run(duration_s=8.0, seed=3)
    return r, to_session(r)


def test_settled_rows_equal_the_batch_with_the_same_time_offset(run):
    r, s = run
    res = pipeline.process(s, observations=r.observations, settings=CAUSAL)
    tau = res.summary["time_offset_s"]
    lp = pipeline.LiveProcessor(s.camera, s.rig, s.imu_sensor, time_offset_s=tau, t0_ns=s.t0_ns)
    rows, _ = _feed(lp, s, r.observations)
    b = res.estimates
    assert len(rows) == len(b)
    np.testing.assert_array_equal(_col(rows, "t_ns"), b["t_ns"].to_numpy(float))
    for c in ("travel_angle_deg", "work_angle_deg", "q_w", "q_x"):
        np.testing.assert_allclose(_col(rows, c), b[c].to_numpy(), atol=1e-9, rtol=0)
    assert _col(rows, "vision_ok").tolist() == b["vision_ok"].tolist()


@pytest.fixture(scope="module")
def tracked(sim_session):
    """Simulated side-view passes (the replay tests' sessions) and every frame's observation."""
    from weldsense.session.reader import load_session
    from weldsense.vision import TorchTracker

    out = {}

    def get(seed):
        if seed not in out:
            s = load_session(sim_session("gtaw-side", seed=seed, duration_s=12.0))
            tr = TorchTracker(s.camera, mode=s.rig.vision_mode, rig=s.rig)
            out[seed] = (s, [(t, tr.update(img, t)) for t, img in s.frames()])
        return out[seed]

    return get


def test_split_run_and_late_observations_give_the_same_settled_rows(tracked):
    s, obs = tracked(4)

    def make(**kw):
        return pipeline.LiveProcessor(s.camera, s.rig, s.imu_sensor, t0_ns=s.t0_ns, **kw)

    ref, lp_ref = _feed(make(), s, obs)
    assert lp_ref.n_restarts >= 2, "the time offset was not re-estimated"
    split, _ = _feed(make(), s, obs, split_at=len(s.imu.t) // 2, make=make)
    slow = make(background=True)
    fast_offset = slow._offset_from

    def slow_offset(*a):  # the worker takes a while: estimates land well after they were due
        import time

        time.sleep(0.05)
        return fast_offset(*a)

    slow._offset_from = slow_offset
    late, lp_late = _feed(slow, s, obs, delay_seed=7)
    assert lp_late.time_offset_s == lp_ref.time_offset_s
    for other in (split, late):
        assert len(other) == len(ref) == len(s.imu.t)
        for c in ("travel_angle_deg", "work_angle_deg", "tip_x_mm", "travel_speed_mm_s"):
            np.testing.assert_array_equal(_col(other, c), _col(ref, c))


@pytest.mark.parametrize("seed", [4, 5])
def test_estimated_time_offset_gives_rows_near_the_batch(tracked, seed):
    # τ is estimated from the data seen so far; the batch uses the whole pass (and may
    # refine τ in the filter).  With equal τ the rows are equal (the test above); what
    # remains is the τ difference.  Measured on these 12 s passes (about a third of the
    # frames usable): τ 3-7 ms apart, median 0.006-0.18 deg, p99 after 5 s 0.02-1.7 deg
    # (seed 4: no usable frame from 3 to 10 s, so live keeps the 3 s estimate while the
    # batch also has the last 2 s).  The 60 s benchmark pass: median 0.002 deg.
    s, obs = tracked(seed)
    res = pipeline.process(s, observations=obs, settings=CAUSAL)
    lp = pipeline.LiveProcessor(s.camera, s.rig, s.imu_sensor, t0_ns=s.t0_ns)
    rows, lp = _feed(lp, s, obs)
    assert abs(lp.time_offset_s - res.summary["time_offset_s"]) < 0.012
    late = s.imu.t > 5.0
    for c in ("travel_angle_deg", "work_angle_deg"):
        d = np.abs(_wrap(_col(rows, c) - res.estimates[c].to_numpy()))
        assert np.median(d) <= 0.3, (c, np.median(d))
        assert np.percentile(d[late], 99) <= 2.5, (c, np.percentile(d[late], 99))


def test_shown_rows_lack_only_the_frames_in_flight(run):
    # the newest row at each sample has every frame captured before (stamp − τ) that had
    # arrived; it differs from the settled row only while a frame is in flight
    r, s = run
    res = pipeline.process(s, observations=r.observations, settings=CAUSAL)
    tau = res.summary["time_offset_s"]
    lp = pipeline.LiveProcessor(s.camera, s.rig, s.imu_sensor, time_offset_s=tau, t0_ns=s.t0_ns)
    shown, j = [], 0
    obs = r.observations
    for k in range(len(s.imu.t)):
        while j < len(obs) and obs[j][0] <= s.imu.t[k]:
            lp.push_observation(*obs[j])
            j += 1
        shown.append(lp.push_imu(s.imu.t[k], s.imu.gyr[k], s.imu.acc[k]))
    d = np.abs(_wrap(_col(shown, "travel_angle_deg") - res.estimates["travel_angle_deg"].to_numpy()))
    stamps = np.array([o[0] for o in obs])
    t = s.imu.t
    # sample k has a frame in flight when a frame was captured (stamp − τ) by t_k but stamped after it
    i = np.searchsorted(stamps, t, side="right")  # first frame stamped after t_k
    in_flight = (i < len(stamps)) & (stamps[np.minimum(i, len(stamps) - 1)] - tau <= t)
    assert in_flight.mean() > 0.5  # τ ≈ 45 ms, frames every 33 ms
    assert np.max(d[~in_flight]) < 1e-9
    assert np.max(d[in_flight]) > 1e-3


def test_a_given_mounting_is_checked_live_as_process_checks_it(tracked, caplog):
    """imu0/sensor.yaml's T_BS checked against the motion seen so far (from 6 s of data on):
    the true one agrees; one turned 20° about the IMU's x axis is found about 20° off, as the
    offline check finds it, with one warning and a red light for the dashboard."""
    import copy
    import logging

    from weldsense.geometry import quaternion as quat

    s, obs = tracked(4)
    lp = pipeline.LiveProcessor(s.camera, s.rig, s.imu_sensor, t0_ns=s.t0_ns)
    _feed(lp, s, obs)
    assert lp.mounting_check["estimated"] and lp.mounting_check["agrees"], lp.mounting_check
    assert lp.mounting_check_status()["agrees"] and "within" in lp.mounting_check_status()["message"]

    turned = copy.copy(s)
    turned.imu_sensor = copy.copy(s.imu_sensor)
    T = np.array(s.imu_sensor.T_BS, float)
    T[:3, :3] = quat.to_matrix(quat.from_rotvec(np.radians(20.0) * np.array([1.0, 0.0, 0.0]))) @ T[:3, :3]
    turned.imu_sensor.T_BS = T
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="weldsense"):
        lp = pipeline.LiveProcessor(s.camera, s.rig, turned.imu_sensor, t0_ns=s.t0_ns)
        _feed(lp, turned, obs)
    live = lp.mounting_check
    assert live["estimated"] and not live["agrees"]
    assert abs(live["axis_disagreement_deg"] - 20.0) < 3.0, live
    warned = [r for r in caplog.records if r.levelname == "WARNING" and "T_BS" in r.getMessage()]
    assert len(warned) == 1
    status = lp.mounting_check_status()
    assert not status["agrees"] and "T_BS" in status["message"]
    offline = pipeline.process(turned, observations=obs).summary["mounting"]["check"]
    assert abs(offline["axis_disagreement_deg"] - live["axis_disagreement_deg"]) < 3.0, (offline, live)
    # the check off: never run
    lp = pipeline.LiveProcessor(s.camera, s.rig, turned.imu_sensor, t0_ns=s.t0_ns,
                                settings=FusionSettings(mounting_check_deg=0))
    _feed(lp, turned, obs)
    assert lp.mounting_check is None and lp.mounting_check_status() is None


def test_a_live_mounting_check_that_cannot_fit_says_so_and_goes_on(tracked, monkeypatch, caplog):
    import logging

    from weldsense.fusion import mounting

    def fail(*a, **k):
        raise ValueError("residuals are not finite in the initial point")

    monkeypatch.setattr(mounting, "estimate_mounting", fail)
    s, obs = tracked(4)
    with caplog.at_level(logging.WARNING, logger="weldsense"):
        rows, lp = _feed(pipeline.LiveProcessor(s.camera, s.rig, s.imu_sensor, t0_ns=s.t0_ns), s, obs)
    assert len(rows) == len(s.imu.t)
    status = lp.mounting_check_status()
    assert status["agrees"] is None and "could not fit" in status["message"]
    assert sum("could not fit" in r.getMessage() for r in caplog.records) == 1
