"""DESIGN.md §3 quantities on hand-computed poses, checked against scipy's Rotation."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from weldsense.geometry import quantities as wq
from weldsense.geometry import quaternion as quat


def q_from_scipy(rot: Rotation) -> np.ndarray:
    x, y, z, w = rot.as_quat()
    return np.array([w, x, y, z])


# A torch pointing straight down: Z_T = -Z_W.  Rotation of 180° about X.
VERTICAL = q_from_scipy(Rotation.from_euler("x", 180, degrees=True))


def test_vertical_torch_has_zero_travel_and_90_work():
    assert np.allclose(wq.pointing(VERTICAL), [0, 0, -1])
    assert np.degrees(wq.travel_angle(VERTICAL)) == pytest.approx(0.0, abs=1e-12)
    assert np.degrees(wq.work_angle(VERTICAL)) == pytest.approx(90.0, abs=1e-12)


@pytest.mark.parametrize("deg", [15.0, -10.0])
def test_push_and_drag(deg):
    # tilt the pointing direction toward +X (push) by rotating the vertical torch about world Y:
    # a = (sin d, 0, -cos d) needs a rotation of -d about +Y applied to (0,0,-1).
    q = q_from_scipy(Rotation.from_euler("y", -deg, degrees=True) * Rotation.from_euler("x", 180, degrees=True))
    a = wq.pointing(q)
    assert np.allclose(a, [np.sin(np.radians(deg)), 0, -np.cos(np.radians(deg))])
    assert np.degrees(wq.travel_angle(q)) == pytest.approx(deg, abs=1e-9)
    assert np.degrees(wq.work_angle(q)) == pytest.approx(90.0, abs=1e-9)
    assert (wq.travel_angle(q) > 0) == (deg > 0)  # > 0 push, < 0 drag


def test_45_degree_work_angle_handle_toward_plus_y():
    # b = -a = (0, cos45, sin45): the handle leans toward +Y, as on a fillet.
    q = q_from_scipy(Rotation.from_euler("x", 180 - 45, degrees=True))
    b = -wq.pointing(q)
    assert np.allclose(b, [0, np.sqrt(0.5), np.sqrt(0.5)])
    assert np.degrees(wq.work_angle(q)) == pytest.approx(45.0, abs=1e-9)
    assert np.degrees(wq.travel_angle(q)) == pytest.approx(0.0, abs=1e-9)


def test_ctwd_tip_height_aim():
    q = q_from_scipy(Rotation.from_euler("y", -15, degrees=True) * Rotation.from_euler("x", 180, degrees=True))
    p = np.array([0.05, -0.002, 0.003])
    assert wq.tip_height(p) == pytest.approx(0.003)
    assert wq.ctwd(q, p) == pytest.approx(0.003 / np.cos(np.radians(15)), rel=1e-12)
    assert wq.aim(p) == pytest.approx(-0.002)
    up = q_from_scipy(Rotation.identity())  # pointing up: no intersection with the work
    assert np.isnan(wq.ctwd(up, p))


def test_torch_from_angles_inverts_definitions():
    rng = np.random.default_rng(3)
    travel = rng.uniform(-0.6, 0.6, 50)
    work = rng.uniform(0.5, 2.6, 50)
    roll = rng.uniform(-3, 3, 50)
    q = wq.torch_from_angles(travel, work, roll)
    assert np.allclose(quat.norm(q), 1.0)
    assert np.allclose(wq.travel_angle(q), travel, atol=1e-12)
    assert np.allclose(wq.work_angle(q), work, atol=1e-12)


def test_travel_speed_is_causal_and_exact_on_a_ramp():
    t = np.arange(0, 5, 0.005)
    x = 0.004 * t + 0.01
    v = wq.travel_speed(t, x, window_s=0.5)
    assert np.isnan(v[0])
    assert np.allclose(v[1:], 0.004, atol=1e-9)
    # causal: a step in the future does not change earlier speeds
    x2 = x.copy()
    x2[600:] += 0.01
    v2 = wq.travel_speed(t, x2)
    assert np.array_equal(v[:600], v2[:600], equal_nan=True)
    with pytest.raises(ValueError):
        wq.travel_speed(t, x, window_s=1.0)


def test_travel_speed_waits_for_a_filled_window_after_a_gap():
    """30 fps positions with a 1 s gap: with min_span_s the slope is NaN until the window's
    valid samples span it, then the plain slope; without it the plain slope throughout (a
    tip 1 mm off in the second frame after the gap then reads 30 mm/s)."""
    t = np.arange(0, 4, 1 / 30)
    x = 0.004 * t
    x[(t > 1.5) & (t < 2.5)] = np.nan
    k = int(np.flatnonzero(t >= 2.5)[1])  # the second frame after the gap
    x[k] += 0.001
    plain = wq.travel_speed(t, x, 0.5)
    held = wq.travel_speed(t, x, 0.5, min_span_s=0.25)
    assert abs(plain[k] - 0.004) > 0.02  # two frames' slope, 1 mm over 33 ms
    first = np.flatnonzero(t >= 2.5)[0]
    span = t - np.maximum(t - 0.5, t[first])  # what the valid samples after the gap span
    after = (t >= 2.5) & np.isfinite(plain)
    assert np.isnan(held[after & (span < 0.25 - 1e-9)]).all() and (after & (span < 0.25)).sum() >= 7
    ok = after & (span >= 0.25)
    np.testing.assert_array_equal(held[ok], plain[ok])
    before = t < 1.5
    np.testing.assert_array_equal(held[before & (t >= 0.25)], plain[before & (t >= 0.25)])
    np.testing.assert_array_equal(wq.travel_speed(t, x, 0.5, min_span_s=0.0), plain)


def test_quaternion_core_against_scipy():
    rng = np.random.default_rng(7)
    r1, r2 = Rotation.random(200, random_state=rng), Rotation.random(200, random_state=rng)
    q1 = np.array([q_from_scipy(r) for r in r1])
    q2 = np.array([q_from_scipy(r) for r in r2])
    prod = quat.multiply(q1, q2)
    ref = np.array([q_from_scipy(r) for r in r1 * r2])
    assert np.allclose(quat.normalize(prod), quat.normalize(ref), atol=1e-12)
    v = rng.normal(size=(200, 3))
    assert np.allclose(quat.rotate(q1, v), r1.apply(v), atol=1e-12)
    assert np.allclose(quat.to_matrix(q1), r1.as_matrix(), atol=1e-12)
    assert np.allclose(quat.to_rotvec(q1), r1.as_rotvec(), atol=1e-9)


def test_travel_speed_hour_long_recording_keeps_precision():
    t = 1000.0 + np.arange(0, 3600, 0.001)  # one hour at 1 kHz, offset clock
    x = 0.003 * (t - t[0]) + 0.0005 * np.sin(0.1 * t)
    v = wq.travel_speed(t, x)
    ref = 0.003 + 0.0005 * 0.1 * np.cos(0.1 * (t - 0.25))  # slope of a line fit ≈ rate at window centre
    assert np.nanmax(np.abs(v[1000:] - ref[1000:])) < 1e-7
