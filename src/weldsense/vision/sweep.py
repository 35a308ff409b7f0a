"""Sweep-line orientation (METHODS.md V8) and the second axis estimator (image moments).

The thesis sweeps an auxiliary line through the object's centroid from 0 to
360° and counts, at each angle, the crossings with the object; the count has a
unique minimum (over a half turn) tied to the torch's orientation.  Here:

    r(θ)  = Σ_{s = 0, ds, 2ds, ...} m(c + s [cos θ, sin θ])      object samples on the ray at θ
    f(θ)  = r(θ) + r(θ + π)                                       crossings of the full line

for θ in [0, 2π) on a coarse grid (so the 360° ray sweep gives the line count over a
half turn), with m the binary mask.  For an elongated blob the minimum of f is the
direction *across* the torch, θ⊥; the axis is θ⊥ + 90°.  The minimum of a chord
count is flat (f ≈ w / cos φ), so it is located sub-degree by interpolation
around it: the two angles θ₁ < θ⊥ < θ₂ where f climbs to the level
f(θ⊥) · LEVEL are found by bisection on a bilinearly interpolated mask, and
θ⊥ = (θ₁ + θ₂) / 2 (exact for any blob mirror-symmetric about its axis, which
the side silhouette of a torch is).

The moments estimator: θ = ½ atan2(2 μ11, μ20 − μ02) from the blob's central
moments (its principal axis, PCA of the pixel coordinates).

Both return the axis as an *undirected* angle in (-π/2, π/2]; the caller picks
the tail -> tip direction.  ``sweep_axis`` is compiled with numba; ``sweep_axis_py``
is the plain numpy reference with the same equations (tests check they agree).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

#: level, as a fraction of the way from the minimum count to the maximum, bracketed on both sides.
LEVEL = 0.5

#: a ray ends after this many px outside the object (px).
GAP = 3.0


@njit(cache=True)
def _sample(mask, lab, x, y):
    # bilinear interpolation of the indicator (mask == lab) at (x, y); 0 outside
    h, w = mask.shape
    if x < 0.0 or y < 0.0 or x > w - 1.0 or y > h - 1.0:
        return 0.0
    x0 = int(x)
    y0 = int(y)
    x1 = min(x0 + 1, w - 1)
    y1 = min(y0 + 1, h - 1)
    fx = x - x0
    fy = y - y0
    a = 1.0 if mask[y0, x0] == lab else 0.0
    b = 1.0 if mask[y0, x1] == lab else 0.0
    c = 1.0 if mask[y1, x0] == lab else 0.0
    d = 1.0 if mask[y1, x1] == lab else 0.0
    return (a * (1 - fx) + b * fx) * (1 - fy) + (c * (1 - fx) + d * fx) * fy


@njit(cache=True)
def _ray(mask, lab, cx, cy, th, rmax, ds):
    # r(θ): object samples along the ray from (cx, cy), times the step (px)
    # (the ray stops once it has been outside the object for more than GAP px: the mask
    # holds one component, so what lies beyond such a gap is not this object's)
    c = math.cos(th)
    s = math.sin(th)
    acc = 0.0
    n = int(rmax / ds) + 1
    miss = 0
    nmiss = int(GAP / ds) + 1
    for k in range(n):
        t = k * ds
        v = _sample(mask, lab, cx + t * c, cy + t * s)
        acc += v
        if v == 0.0:
            miss += 1
            if miss > nmiss:
                break
        else:
            miss = 0
    return acc * ds


@njit(cache=True)
def _line(mask, lab, cx, cy, th, rmax, ds):
    # f(θ) = r(θ) + r(θ + π)
    return _ray(mask, lab, cx, cy, th, rmax, ds) + _ray(mask, lab, cx, cy, th + math.pi, rmax, ds)


@njit(cache=True)
def _bisect(mask, lab, cx, cy, lo, hi, level, rmax, ds, iters):
    # f(lo) < level <= f(hi) (or the reverse); returns the crossing angle
    flo = _line(mask, lab, cx, cy, lo, rmax, ds) - level
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        fm = _line(mask, lab, cx, cy, mid, rmax, ds) - level
        if (fm < 0.0) == (flo < 0.0):
            lo = mid
            flo = fm
        else:
            hi = mid
    return 0.5 * (lo + hi)


@njit(cache=True)
def _wrap_half(a):
    # undirected angle -> (-π/2, π/2]
    a = a - math.pi * math.floor(a / math.pi)  # [0, π)
    if a > 0.5 * math.pi:
        a -= math.pi
    return a


@njit(cache=True)
def sweep_axis(mask, lab, cx, cy, rmax, n_coarse=120, ds=1.0, iters=12):
    """Axis angle (rad, undirected, in (-π/2, π/2]), minimum count, and the coarse ray counts.

    ``mask`` an integer image (label image or binary mask), ``lab`` the object's value in it,
    ``(cx, cy)`` the centroid (px, mask coordinates),
    ``rmax`` the longest ray (px), ``n_coarse`` (even) rays over 360°, ``ds`` the step (px).
    Returns (nan, 0, counts) when the mask is empty along every ray.
    """
    counts = np.empty(n_coarse)
    step = 2.0 * math.pi / n_coarse
    for k in range(n_coarse):
        counts[k] = _ray(mask, lab, cx, cy, k * step, rmax, ds)
    half = n_coarse // 2
    kmin = 0
    fmin = 1e300
    fmax = 0.0
    for k in range(half):
        f = counts[k] + counts[k + half]
        if f < fmin:
            fmin = f
            kmin = k
        if f > fmax:
            fmax = f
    if fmax <= 0.0 or fmax <= fmin:
        return math.nan, fmin, counts
    level = fmin + LEVEL * (fmax - fmin)
    # bracket the level on the coarse half-turn on each side of the minimum (f is π-periodic)
    jl = -1
    jh = -1
    for j in range(1, half):
        k = (kmin + j) % half
        if counts[k] + counts[k + half] >= level:
            jh = j
            break
    for j in range(1, half):
        k = (kmin - j) % half
        if counts[k] + counts[k + half] >= level:
            jl = j
            break
    if jl < 0 or jh < 0:
        return (kmin * step + 0.5 * math.pi), fmin, counts
    th0 = kmin * step
    a2 = _bisect(mask, lab, cx, cy, th0 + (jh - 1) * step, th0 + jh * step, level, rmax, ds, iters)
    a1 = _bisect(mask, lab, cx, cy, th0 - (jl - 1) * step, th0 - jl * step, level, rmax, ds, iters)
    perp = 0.5 * (a1 + a2)
    return _wrap_half(perp + 0.5 * math.pi), fmin, counts


# -- plain numpy reference (same equations, vectorised) ------------------------------------------
def _sample_py(mask, lab, x, y):
    h, w = mask.shape
    m = (mask == lab).astype(float)
    inside = (x >= 0) & (y >= 0) & (x <= w - 1) & (y <= h - 1)
    xc = np.clip(x, 0, w - 1)
    yc = np.clip(y, 0, h - 1)
    x0 = xc.astype(int)
    y0 = yc.astype(int)
    x1 = np.minimum(x0 + 1, w - 1)
    y1 = np.minimum(y0 + 1, h - 1)
    fx = xc - x0
    fy = yc - y0
    v = (m[y0, x0] * (1 - fx) + m[y0, x1] * fx) * (1 - fy) + (m[y1, x0] * (1 - fx) + m[y1, x1] * fx) * fy
    return np.where(inside, v, 0.0)


def _ray_py(mask, lab, cx, cy, a, rmax, ds):
    t = np.arange(int(rmax / ds) + 1) * ds
    v = _sample_py(mask, lab, cx + t * math.cos(a), cy + t * math.sin(a))
    # stop after more than GAP px outside the object (same rule as _ray)
    nmiss = int(GAP / ds) + 1
    zero = (v == 0).astype(int)
    run = np.zeros(len(v), int)
    for k in range(len(v)):
        run[k] = (run[k - 1] + 1 if k else 1) if zero[k] else 0
    over = np.nonzero(run > nmiss)[0]
    end = over[0] + 1 if len(over) else len(v)
    return v[:end].sum() * ds


def _line_py(mask, lab, cx, cy, th, rmax, ds):
    return _ray_py(mask, lab, cx, cy, th, rmax, ds) + _ray_py(mask, lab, cx, cy, th + math.pi, rmax, ds)


def sweep_axis_py(mask, lab, cx, cy, rmax, n_coarse=120, ds=1.0, iters=12):
    """Reference implementation of :func:`sweep_axis` in plain numpy (slow; for tests)."""
    step = 2 * math.pi / n_coarse
    counts = np.array([_ray_py(mask, lab, cx, cy, a, rmax, ds) for a in np.arange(n_coarse) * step])
    half = n_coarse // 2
    f = counts[:half] + counts[half : 2 * half]
    fmin, fmax = f.min(), f.max()
    if fmax <= 0 or fmax <= fmin:
        return math.nan, fmin, counts
    kmin = int(np.argmin(f))
    level = fmin + LEVEL * (fmax - fmin)
    order = np.arange(1, half)
    hi_hits = order[f[(kmin + order) % half] >= level]
    lo_hits = order[f[(kmin - order) % half] >= level]
    th0 = kmin * step
    if len(hi_hits) == 0 or len(lo_hits) == 0:
        return kmin * step + 0.5 * math.pi, fmin, counts
    jh, jl = int(hi_hits[0]), int(lo_hits[0])

    def bis(a, b):
        fa = _line_py(mask, lab, cx, cy, a, rmax, ds) - level
        for _ in range(iters):
            m = 0.5 * (a + b)
            fm = _line_py(mask, lab, cx, cy, m, rmax, ds) - level
            if (fm < 0) == (fa < 0):
                a, fa = m, fm
            else:
                b = m
        return 0.5 * (a + b)

    a2 = bis(th0 + (jh - 1) * step, th0 + jh * step)
    a1 = bis(th0 - (jl - 1) * step, th0 - jl * step)
    perp = 0.5 * (a1 + a2)
    axis = perp + 0.5 * math.pi
    axis = axis - math.pi * math.floor(axis / math.pi)
    if axis > 0.5 * math.pi:
        axis -= math.pi
    return axis, fmin, counts


def moments_axis(m00, mu20, mu02, mu11):
    """Principal-axis angle θ = ½ atan2(2 μ11, μ20 − μ02) and the blob's length, width (px).

    For a uniform bar, μ20'/m00 = L²/12 along its axis, so length = √(12 λ₁), width = √(12 λ₂),
    with λ the eigenvalues of the pixel covariance.
    """
    if m00 <= 0:
        return math.nan, 0.0, 0.0
    a = mu20 / m00
    b = mu11 / m00
    c = mu02 / m00
    th = 0.5 * math.atan2(2 * b, a - c)
    tr = 0.5 * (a + c)
    disc = math.sqrt(max(0.0, 0.25 * (a - c) ** 2 + b * b))
    l1 = tr + disc
    l2 = max(0.0, tr - disc)
    return th, math.sqrt(12 * l1), math.sqrt(12 * l2)
