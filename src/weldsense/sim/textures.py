"""Procedural textures and sprites for the camera renderer (pure numpy/OpenCV)."""

from __future__ import annotations

import cv2
import numpy as np


def fractal_noise(rng, h, w, octaves=((8, 1.0), (32, 0.5), (128, 0.25))):
    """Zero-mean, unit-std multi-octave value noise (h, w) float32: random grids upsampled bicubically."""
    out = np.zeros((h, w), np.float32)
    for cells, amp in octaves:
        gh, gw = max(2, int(round(cells * h / max(h, w)))), max(2, cells)
        g = rng.standard_normal((gh, gw)).astype(np.float32)
        out += amp * cv2.resize(g, (w, h), interpolation=cv2.INTER_CUBIC)
    out -= out.mean()
    return out / (out.std() + 1e-6)


def radial(h, w, cx, cy):
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    return np.hypot(xx - cx, yy - cy)


def glare_sprite(size=241, core_px=4.0, halo_px=14.0, bloom_px=45.0):
    """Arc glare: a saturated core with a halo and a wide bloom, peak > 1 (float32, size x size)."""
    c = size // 2
    r = radial(size, size, c, c)
    core = np.clip(1.5 - (r / core_px) ** 2 * 0.5, 0.0, None)
    halo = 1.2 * np.exp(-r / halo_px)
    bloom = 0.35 * np.exp(-((r / bloom_px) ** 2))
    # a few faint star rays, as from a lens aperture
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float32) - c
    ang = np.arctan2(yy, xx)
    rays = 0.25 * np.exp(-r / (2.5 * halo_px)) * np.abs(np.cos(3 * ang)) ** 40
    return (core + halo + bloom + rays).astype(np.float32)


def glow_sprite(size=361, sigma_px=60.0):
    """Soft illumination of the surroundings by the arc (float32, peak 1)."""
    c = size // 2
    r = radial(size, size, c, c)
    return np.exp(-0.5 * (r / sigma_px) ** 2).astype(np.float32)


def add_sprite(img, sprite, u, v, gain):
    """img[...] += gain * sprite centred at (u, v); gain may be a per-channel triple."""
    h, w = img.shape[:2]
    sh, sw = sprite.shape
    x0, y0 = int(round(u)) - sw // 2, int(round(v)) - sh // 2
    xa, ya, xb, yb = max(x0, 0), max(y0, 0), min(x0 + sw, w), min(y0 + sh, h)
    if xa >= xb or ya >= yb:
        return
    s = sprite[ya - y0 : yb - y0, xa - x0 : xb - x0]
    if img.ndim == 3:
        img[ya:yb, xa:xb] += s[:, :, None] * np.asarray(gain, np.float32)
    else:
        img[ya:yb, xa:xb] += s * float(np.mean(gain))


def mul_sprite(img, sprite, u, v, gain):
    """img *= 1 + gain * sprite, centred at (u, v) (sprite (h, w) or (h, w, 3) float32)."""
    h, w = img.shape[:2]
    sh, sw = sprite.shape[:2]
    x0, y0 = int(round(u)) - sw // 2, int(round(v)) - sh // 2
    xa, ya, xb, yb = max(x0, 0), max(y0, 0), min(x0 + sw, w), min(y0 + sh, h)
    if xa >= xb or ya >= yb:
        return
    s = sprite[ya - y0 : yb - y0, xa - x0 : xb - x0]
    roi = img[ya:yb, xa:xb]
    if s.ndim == 2 and roi.ndim == 3:
        s = np.repeat(s[:, :, None], roi.shape[2], axis=2)
    img[ya:yb, xa:xb] = cv2.scaleAdd(cv2.multiply(roi, np.ascontiguousarray(s)), float(gain), roi)
