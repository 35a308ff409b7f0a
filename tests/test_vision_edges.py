"""The edge fit's line through the edges' steepest points (settings.edge_locator).

A dark bar rendered at 8x and averaged down (the area of each pixel, as a sensor
integrates it), then blurred: its axis is known exactly.  Along one edge a 2 px strip
inside the body changes its grey from one end to the other, as the shaded limb of a lit
cylinder, a section's change of finish or the arc's glow do.  The half-level crossing of
that edge moves with the strip's level; the steepest point does not.
"""

import math

import cv2
import numpy as np
import pytest

from weldsense.vision import kernels

BG, BODY = 110.0, 30.0


def _bar(theta_deg, strip_from, strip_to, half_width=15.0, strip=2.0, supersample=8, size=200, blur_sigma=1.0):
    """(uint8 image, unit axis direction) of a dark bar through the image centre."""
    th = math.radians(theta_deg)
    u = np.array([math.cos(th), math.sin(th)])
    yy, xx = np.mgrid[0 : size * supersample, 0 : size * supersample]
    x = (xx + 0.5) / supersample - 0.5 - size / 2
    y = (yy + 0.5) / supersample - 0.5 - size / 2
    s = x * u[0] + y * u[1]
    d = -x * u[1] + y * u[0]
    img = np.full(x.shape, BG)
    inside = (np.abs(d) <= half_width) & (np.abs(s) < 70)
    img[inside] = BODY
    level = strip_from + (strip_to - strip_from) * np.clip((s + 50) / 100, 0, 1)
    limb = inside & (d > half_width - strip)
    img[limb] = level[limb]
    small = cv2.resize(img.astype(np.float32), (size, size), interpolation=cv2.INTER_AREA)
    return np.clip(cv2.GaussianBlur(small, (0, 0), blur_sigma) + 0.5, 0, 255).astype(np.uint8), u


def _fit_angle_deg(img, u, steep):
    """The fitted line's angle against the true axis (deg), and the fit's tuple."""
    c = img.shape[1] / 2  # x = 0 of _bar at pixel centre size / 2
    fit = kernels.midline_fit(img, c, c, u[0], u[1], -45.0, 45.0, 24, 21.0, 70.0, True, 4.0, np.zeros((7, 64)), steep)
    return math.degrees(math.atan(fit[1])), fit


@pytest.mark.parametrize("theta", [63.0, 80.0, 100.0])
def test_a_uniform_body_gives_its_axis_either_way(theta):
    img, u = _bar(theta, BODY, BODY)
    for steep in (False, True):
        ang, fit = _fit_angle_deg(img, u, steep)
        assert fit[2] == 24
        assert abs(ang) < 0.03, (steep, ang)
        assert abs(fit[0]) < 0.02  # the midline's offset (px)


@pytest.mark.parametrize("theta", [63.0, 80.0, 100.0])
@pytest.mark.parametrize("strip", [(15.0, 45.0), (45.0, 15.0)])
def test_a_limb_shaded_along_the_body_turns_the_crossings_not_the_steepest_points(theta, strip):
    """Measured: crossings 0.143°, steepest points 0.02–0.06°."""
    img, u = _bar(theta, *strip)
    level, _ = _fit_angle_deg(img, u, False)
    steepest, fit = _fit_angle_deg(img, u, True)
    # the effect is there: the limb 15 -> 45 grey moves its edge's half level by ~0.5 px
    assert abs(level) > 0.12, level
    assert abs(steepest) < 0.07 and abs(steepest) < 0.5 * abs(level), (steepest, level)
    # straightness is still judged on the crossings (the quality flags see the same residual);
    # the steepest points' own scatter comes back apart
    _, fit_level = _fit_angle_deg(img, u, False)
    assert fit[3] == pytest.approx(fit_level[3], abs=1e-12)
    assert fit_level[7] == fit_level[3]
    assert 0.0 < fit[7] < 0.1


def test_the_tracker_checks_its_edge_locator():
    from weldsense.geometry.camera import CameraModel
    from weldsense.vision.settings import TrackerSettings
    from weldsense.vision.silhouette import SilhouetteTracker

    cam = CameraModel.from_intrinsics(500.0, 500.0, 320.0, 240.0)
    with pytest.raises(ValueError, match="edge_locator"):
        SilhouetteTracker(cam, settings=TrackerSettings(edge_locator="canny"))
    assert SilhouetteTracker(cam, settings=TrackerSettings(edge_locator="level"))._steep is False
