"""Tiny synthetic side-view scenes with exact truth for the vision tests (no simulator needed).

A camera on the -Y side looks along +Y at the side plane y = 0 from slightly above; the
torch is a bar of radius r from tail to tip in that plane, drawn 4x supersampled and
area-averaged (anti-aliased), over a background, with the plate below z = 0.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from weldsense.geometry import pose
from weldsense.geometry.camera import CameraModel


def look_at(center, target, up=(0.0, 0.0, 1.0)):
    c = np.asarray(center, float)
    z = np.asarray(target, float) - c
    z /= np.linalg.norm(z)
    x = np.cross(z, np.asarray(up, float))
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return pose.make(np.column_stack([x, y, z]), c)


def side_camera(fx=600.0, dist=(-0.15, 0.05, 0.0005, -0.0003, 0.0), distance=0.40, elevation_deg=10.0,
                target=(0.05, 0.0, 0.06), width=640, height=480):
    el = math.radians(elevation_deg)
    f = np.array([0.0, math.cos(el), -math.sin(el)])
    t = np.asarray(target, float)
    T_WC = look_at(t - distance * f, t)
    return CameraModel.from_intrinsics(fx, fx * 1.001, width / 2 + 3.0, height / 2 - 2.0, dist, width, height, T_WC)


def torch_points(tip_W, travel_deg, length=0.20):
    """Tip and tail in W for a torch in the plane y = 0 tilted by travel_deg from vertical (push +)."""
    a = math.radians(travel_deg)
    axis = np.array([math.sin(a), 0.0, -math.cos(a)])  # tail -> tip
    tip = np.asarray(tip_W, float)
    return tip, tip - length * axis


def render(camera, tip_W, travel_deg, radius=0.010, length=0.20, bg=190, torch=45, plate=120, noise=2.0,
           rng=None, ss=4, extra=None, blur=0.0, contrast=1.0, color=False, electrode=None):
    """Frame (uint8) and truth dict (tip_uv, tail_uv, angle_rad) of one side view.

    ``electrode=(stick_out_m, radius_m, point_m, level)``: the body ends stick_out_m short of
    the tip and a rod of that radius and grey level continues to it, its last point_m a cone
    to the apex (the tip)."""
    W, H = camera.width, camera.height
    big = np.full((H * ss, W * ss), float(bg), np.float32)
    # plate: the region below the joint line (z < 0 on y = 0) and its top face up to y = +0.05
    xs = np.linspace(-0.6, 0.8, 200)
    top_far = np.column_stack([xs, np.full_like(xs, 0.05), np.zeros_like(xs)])
    front_bottom = np.column_stack([xs[::-1], np.full_like(xs, -0.05), np.full_like(xs, -0.30)])
    poly = np.vstack([top_far, front_bottom])
    uv = camera.project(poly) * ss + 0.5 * (ss - 1)
    cv2.fillPoly(big, [np.round(uv * 8).astype(np.int32)], float(plate), lineType=cv2.LINE_8, shift=3)
    tip, tail = torch_points(tip_W, travel_deg, length)
    # torch silhouette: points along the axis, offset ± r perpendicular in the plane y = 0
    a = (tip - tail) / np.linalg.norm(tip - tail)
    n = np.array([-a[2], 0.0, a[0]])
    end = tip if electrode is None else tip - electrode[0] * a
    s = np.linspace(0, 1, 40)[:, None]
    left = tail + s * (end - tail) + radius * n
    right = (tail + s * (end - tail) - radius * n)[::-1]
    tp = camera.project(np.vstack([left, right])) * ss + 0.5 * (ss - 1)
    cv2.fillPoly(big, [np.round(tp * 8).astype(np.int32)], float(torch), lineType=cv2.LINE_8, shift=3)
    if electrode is not None:
        stick, r_e, point, level = electrode
        cone = tip - point * a
        poly = np.vstack([end + r_e * n, cone + r_e * n, tip, cone - r_e * n, end - r_e * n])
        ep = camera.project(poly) * ss + 0.5 * (ss - 1)
        cv2.fillPoly(big, [np.round(ep * 8).astype(np.int32)], float(level), lineType=cv2.LINE_8, shift=3)
    if extra is not None:
        extra(big, ss)
    img = cv2.resize(big, (W, H), interpolation=cv2.INTER_AREA)
    if contrast != 1.0:
        img = bg + (img - bg) * contrast
    if blur > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur)
    rng = rng or np.random.default_rng(0)
    img = img + rng.normal(0, noise, img.shape)
    img = np.clip(np.round(img), 0, 255).astype(np.uint8)
    if color:
        img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    tip_uv, tail_uv = camera.project(np.vstack([tip, tail]))
    d = tip_uv - tail_uv
    return img, dict(tip_uv=tip_uv, tail_uv=tail_uv, angle_rad=math.atan2(d[1], d[0]))
