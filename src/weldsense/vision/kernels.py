"""Small numba kernels of the silhouette tracker (one pass over a region each, no allocation).

Every kernel works on a label image from ``cv2.connectedComponentsWithStats`` and one
label ``lab`` inside a bounding box, so no per-component mask is ever built.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def component_moments(labels, lab, x0, y0, w, h):
    """Raw and central moments of the pixels == lab in the box: (m00, cx, cy, mu20, mu02, mu11).

    cx = m10 / m00, cy = m01 / m00 (the centroid, V7); μpq = Σ (x - cx)^p (y - cy)^q,
    accumulated about the box origin and shifted (parallel axis theorem) for precision.
    """
    n = 0.0
    sx = 0.0
    sy = 0.0
    sxx = 0.0
    syy = 0.0
    sxy = 0.0
    for y in range(y0, y0 + h):
        yy = y - y0
        for x in range(x0, x0 + w):
            if labels[y, x] == lab:
                xx = x - x0
                n += 1.0
                sx += xx
                sy += yy
                sxx += xx * xx
                syy += yy * yy
                sxy += xx * yy
    if n == 0.0:
        return 0.0, math.nan, math.nan, 0.0, 0.0, 0.0
    mx = sx / n
    my = sy / n
    return n, mx + x0, my + y0, sxx - n * mx * mx, syy - n * my * my, sxy - n * mx * my


@njit(cache=True)
def axis_extent(labels, lab, cx, cy, ux, uy, rmax, gap):
    """Distance (px) from (cx, cy) along (ux, uy) to the last pixel == lab before a gap > ``gap`` px."""
    h, w = labels.shape
    last = 0.0
    miss = 0.0
    s = 0.0
    while s <= rmax:
        x = int(cx + s * ux + 0.5)
        y = int(cy + s * uy + 0.5)
        if x < 0 or y < 0 or x >= w or y >= h:
            break
        if labels[y, x] == lab:
            last = s
            miss = 0.0
        else:
            miss += 0.5
            if miss > gap:
                break
        s += 0.5
    return last


@njit(cache=True)
def edge_crossing(gray, cx, cy, ux, uy, s0, half, thr, dark):
    """Sub-pixel end of the object along a ray: where the grey profile crosses ``thr``.

    Searches s in [s0 - half, s0 + half] (px) for the last crossing from object to
    background (object = below thr when ``dark``), sampling the grey image bilinearly
    every 0.25 px and interpolating linearly between samples.  Returns s0 when none.
    """
    h, w = gray.shape
    best = s0
    prev_in = True
    prev_v = 0.0
    prev_s = 0.0
    first = True
    s = s0 - half
    while s <= s0 + half:
        x = cx + s * ux
        y = cy + s * uy
        if x < 0.0 or y < 0.0 or x > w - 1.0 or y > h - 1.0:
            break
        x0 = int(x)
        y0 = int(y)
        x1 = min(x0 + 1, w - 1)
        y1 = min(y0 + 1, h - 1)
        fx = x - x0
        fy = y - y0
        v = (gray[y0, x0] * (1 - fx) + gray[y0, x1] * fx) * (1 - fy) + (gray[y1, x0] * (1 - fx) + gray[y1, x1] * fx) * fy
        inside = v < thr if dark else v > thr
        if not first and prev_in and not inside:
            # linear interpolation of the crossing between prev_s and s
            dv = v - prev_v
            a = (thr - prev_v) / dv if dv != 0.0 else 0.5
            best = prev_s + a * (s - prev_s)
        prev_in = inside
        prev_v = v
        prev_s = s
        first = False
        s += 0.25
    return best


@njit(cache=True)
def boundary_gradient(gray, labels, lab, x0, y0, w, h, row_step=1):
    """Mean forward-difference gradient |dx| + |dy| at the object's boundary (V4), the mean
    grey level inside the object and the mean level of the pixels just outside it.

    dx = I(x+1, y) - I(x, y), dy = I(x, y+1) - I(x, y), taken where the label changes
    between the two pixels (the edge), so the value measures how sharp the silhouette is.
    ``row_step`` > 1 takes every so many rows (the means, not the sums, are returned).
    """
    H, W = labels.shape
    acc = 0.0
    n = 0
    inner = 0.0
    ni = 0
    outer = 0.0
    no = 0
    for y in range(max(y0 - 1, 0), min(y0 + h + 1, H - 1), row_step):
        for x in range(max(x0 - 1, 0), min(x0 + w + 1, W - 1)):
            a = labels[y, x] == lab
            if a:
                inner += gray[y, x]
                ni += 1
            b = labels[y, x + 1] == lab
            c = labels[y + 1, x] == lab
            if a != b:
                acc += abs(float(gray[y, x + 1]) - float(gray[y, x]))
                n += 1
                outer += gray[y, x + 1] if a else gray[y, x]
                no += 1
            if a != c:
                acc += abs(float(gray[y + 1, x]) - float(gray[y, x]))
                n += 1
                outer += gray[y + 1, x] if a else gray[y, x]
                no += 1
    g = acc / n if n > 0 else 0.0
    m = inner / ni if ni > 0 else math.nan
    o = outer / no if no > 0 else math.nan
    return g, m, o


@njit(cache=True)
def histogram_levels(hist, noise_k):
    """Background mode, its noise σ (from the half width at half maximum), and the modes of the
    bright and dark tails beyond ``noise_k`` σ with their pixel counts.

    hist: (256,) counts.  Returns (mode, sigma, bright_level, bright_count, dark_level, dark_count);
    a tail level is -1 when that tail is empty.
    """
    # smooth with a 5-bin box to find the mode robustly
    best = 0.0
    mode = 0
    for i in range(256):
        s = 0.0
        for j in range(max(0, i - 2), min(256, i + 3)):
            s += hist[j]
        if s > best:
            best = s
            mode = i
    peak = hist[mode]
    for j in range(max(0, mode - 2), min(256, mode + 3)):
        if hist[j] > peak:
            peak = hist[j]
            mode = j
    half = 0.5 * peak
    lo = mode
    while lo > 0 and hist[lo - 1] >= half:
        lo -= 1
    hi = mode
    while hi < 255 and hist[hi + 1] >= half:
        hi += 1
    hwhm = 0.5 * (hi - lo + 1)
    sigma = max(0.75, hwhm / 1.1774)
    cut_hi = int(mode + noise_k * sigma + 1)
    cut_lo = int(mode - noise_k * sigma - 1)
    bl = -1
    bc = 0.0
    bpk = 0.0
    for i in range(max(cut_hi, 0), 256):
        bc += hist[i]
        if hist[i] > bpk:
            bpk = hist[i]
            bl = i
    dl = -1
    dc = 0.0
    dpk = 0.0
    for i in range(0, min(cut_lo + 1, 256)):
        dc += hist[i]
        if hist[i] > dpk:
            dpk = hist[i]
            dl = i
    return mode, sigma, bl, bc, dl, dc


def gaussian_weights(ksize: int = 3, sigma: float = 1.5) -> np.ndarray:
    """V3: G(x, y) = exp(-(x² + y²) / (2σ²)) / (2πσ²), normalised to sum 1 (ksize x ksize)."""
    r = np.arange(ksize) - (ksize - 1) / 2
    g = np.exp(-(r[:, None] ** 2 + r[None, :] ** 2) / (2 * sigma**2)) / (2 * np.pi * sigma**2)
    return g / g.sum()


@njit(cache=True)
def histogram_peaks(hist, mode, sigma, noise_k, dark, out):
    """Peaks of the tail of the histogram beyond mode ± noise_k σ (dark: below), strongest first.

    The histogram is smoothed with a 5-bin box; a peak is a local maximum holding at
    least 0.1 % of the pixels.  Writes up to len(out) peak levels into ``out`` and
    returns how many.  These are the candidate object levels (torch, plate, glove ...).
    """
    total = 0.0
    for i in range(256):
        total += hist[i]
    sm = np.zeros(256)
    for i in range(256):
        a = 0.0
        for j in range(max(0, i - 2), min(256, i + 3)):
            a += hist[j]
        sm[i] = a
    if dark:
        lo = 0
        hi = int(mode - noise_k * sigma)
    else:
        lo = int(mode + noise_k * sigma) + 1
        hi = 255
    n = 0
    k = len(out)
    levels = np.full(k, -1.0)
    mass = np.zeros(k)
    for i in range(max(lo, 0), min(hi, 255) + 1):
        left = sm[i - 1] if i > 0 else -1.0
        right = sm[i + 1] if i < 255 else -1.0
        if sm[i] > 0.001 * total and sm[i] >= left and sm[i] > right:
            # insert by mass
            j = min(n, k - 1)
            if n < k or sm[i] > mass[k - 1]:
                while j > 0 and mass[j - 1] < sm[i]:
                    mass[j] = mass[j - 1]
                    levels[j] = levels[j - 1]
                    j -= 1
                mass[j] = sm[i]
                levels[j] = i
                if n < k:
                    n += 1
    for i in range(n):
        out[i] = levels[i]
    return n


@njit(cache=True)
def _bilinear(gray, x, y):
    h, w = gray.shape
    if x < 0.0 or y < 0.0 or x > w - 1.0 or y > h - 1.0:
        return -1.0
    x0 = int(x)
    y0 = int(y)
    x1 = min(x0 + 1, w - 1)
    y1 = min(y0 + 1, h - 1)
    fx = x - x0
    fy = y - y0
    return (gray[y0, x0] * (1 - fx) + gray[y0, x1] * fx) * (1 - fy) + (gray[y1, x0] * (1 - fx) + gray[y1, x1] * fx) * fy


@njit(cache=True)
def _edge_walk(gray, px, py, nx, ny, v0, sg, half, thr, dark, prof, m):
    """Signed distance along ±(nx, ny) (sg) where the profile from the axis crosses thr:
    walked every 0.5 px out to ``half``, linear interpolation between the samples; nan
    when not found or off the image.  The samples are cached in ``prof`` (v at t =
    0.5 (i + 1), −1 off the image; ``m`` of them filled), so a second walk on the same
    side at another level samples on only past them.  Returns (crossing, samples filled)."""
    prev = v0
    i = 0
    t = 0.5
    while t <= half:
        if i < m:
            v = prof[i]
        else:
            v = _bilinear(gray, px + sg * t * nx, py + sg * t * ny)
            prof[i] = v
            m += 1
        if v < 0.0:
            return math.nan, m
        if (v >= thr) if dark else (v <= thr):
            dv = v - prev
            a = (thr - prev) / dv if dv != 0.0 else 0.5
            return sg * (t - 0.5 + 0.5 * a), m
        prev = v
        i += 1
        t += 0.5
    return math.nan, m


@njit(cache=True)
def _outer_walk(gray, px, py, nx, ny, sg, half, gap, thr, dark, prof):
    """The outer edge along ±(nx, ny) (sg) of a body that may hold gaps (a highlight, its axis
    on one): walked every 0.5 px from the axis, the run of samples on the body's side of
    ``thr`` goes on across gaps of up to ``gap`` px and ends at the last such sample before a
    longer one; the edge is the crossing just past it (linear interpolation).  nan when the
    side holds none, or the run goes past ``half``.  The samples are cached in ``prof`` as by
    :func:`_edge_walk`.  Returns (signed crossing, the side's extreme inside level, samples)."""
    last = 0.0
    ext = math.nan
    i = 0
    t = 0.5
    n = prof.shape[0]
    while True:
        if t > half + gap or i >= n:
            return math.nan, ext, i
        v = _bilinear(gray, px + sg * t * nx, py + sg * t * ny)
        prof[i] = v
        i += 1
        if v < 0.0:
            return math.nan, ext, i
        if (v < thr) if dark else (v > thr):
            last = t
            if not ext == ext or ((v < ext) if dark else (v > ext)):
                ext = v
        elif t - last > gap:
            break
        t += 0.5
    if last == 0.0 or last > half:
        return math.nan, ext, i
    j = int(2.0 * last) - 1  # prof[j] is the run's last sample, prof[j + 1] the next
    vin = prof[j]
    vout = prof[j + 1]
    dv = vout - vin
    a = (thr - vin) / dv if dv != 0.0 else 0.5
    return sg * (last + 0.5 * a), ext, i


@njit(cache=True)
def _edge_back(prof, m, v0, e, sg, level, dark):
    """The crossing of ``level`` nearest the crossing ``e`` (signed, the first walk's:
    :func:`_edge_walk` or :func:`_outer_walk`, whose samples ``prof`` holds: v at
    t = 0.5 (i + 1), ``m`` of them) walking back toward the
    axis (v0 at t = 0): the outer edge's own crossing where the profile inside the body rises
    and falls again (a highlight along it).  Meant for a level on the body's side of the
    first walk's threshold; nan when the walk reaches the axis still outside."""
    j = int(2.0 * abs(e)) - 1  # the last sample inside e: t_j = 0.5 (j + 1) <= |e|
    if j >= m:
        j = m - 1
    while j >= 0:
        v = prof[j]
        if (v < level) if dark else (v > level):
            # inside at t_j, outside at t_{j+1} (or at e itself, beyond the last sample)
            vn = prof[j + 1] if j + 1 < m else level
            dv = vn - v
            a = (level - v) / dv if dv != 0.0 else 0.5
            return sg * (0.5 * (j + 1) + 0.5 * a)
        j -= 1
    if (v0 < level) if dark else (v0 > level):
        vn = prof[0] if m > 0 else level
        dv = vn - v0
        a = (level - v0) / dv if dv != 0.0 else 0.5
        return sg * 0.5 * a
    return math.nan


@njit(cache=True)
def _steepest(gray, px, py, nx, ny, e, sg, dark, v):
    """The steepest point of the profile along ±(nx, ny) within 1.5 px of its crossing e.

    The profile is sampled every 0.5 px over e ± 2.5 px into ``v`` (scratch, >= 11):
    v_j = v(e + (j − 5)/2), j = 0..10.  The outward difference over 2 px at t_k = e + (k − 3)/2,
    g_k = v(t_k + 1) − v(t_k − 1) = v_{k+4} − v_k, k = 0..6 (of the edge's sign: rising out of
    a dark torch), has its peak k refined by the parabola through its neighbours,
    t* = t_k + ½·(g_{k−1} − g_{k+1}) / (g_{k−1} − 2 g_k + g_{k+1}) (in 0.5 px steps).
    A blurred step's steepest point is where the step is, whatever levels lie on either
    side of it; a level crossing moves with them.  nan when the peak is at the
    window's end or more than 1 px from e.
    """
    for j in range(11):
        t = e + sg * 0.5 * (j - 5)
        x = _bilinear(gray, px + t * nx, py + t * ny)
        if x < 0.0:
            return math.nan
        v[j] = x
    best = 0.0
    kb = -1
    for k in range(7):
        g = (v[k + 4] - v[k]) if dark else (v[k] - v[k + 4])
        if g > best:
            best = g
            kb = k
    if kb <= 0 or kb >= 6:
        return math.nan
    sgn = 1.0 if dark else -1.0
    g_m = sgn * (v[kb + 3] - v[kb - 1])
    g_p = sgn * (v[kb + 5] - v[kb + 1])
    den = g_m - 2.0 * best + g_p
    shift = 0.5 * (kb - 3 + (0.5 * (g_m - g_p) / den if den < 0.0 else 0.0))
    if abs(shift) > 1.0:
        return math.nan
    return e + sg * shift


@njit(cache=True)
def _line_fit(ss, mm, use, n):
    S = 0.0
    Ss = 0.0
    Sss = 0.0
    Sm = 0.0
    Ssm = 0.0
    for i in range(n):
        if use[i]:
            S += 1.0
            Ss += ss[i]
            Sss += ss[i] * ss[i]
            Sm += mm[i]
            Ssm += ss[i] * mm[i]
    det = S * Sss - Ss * Ss
    if S < 3 or det <= 0.0:
        return 0.0, 0.0, 0, math.nan
    b = (S * Ssm - Ss * Sm) / det
    a = (Sm - b * Ss) / S
    r = 0.0
    for i in range(n):
        if use[i]:
            e = mm[i] - a - b * ss[i]
            r += e * e
    return a, b, int(S), math.sqrt(r / S)


@njit(cache=True)
def _refit_line(ss, mm, use, n, min_k):
    """:func:`_line_fit`, then (with at least ``min_k`` points) again without the points whose
    residual is above 2.5x the rms (at least 0.05 px); ``use`` is updated in place."""
    a, b, k, rms = _line_fit(ss, mm, use, n)
    if k >= min_k and rms > 0.0:
        lim = 2.5 * max(rms, 0.05)
        for i in range(n):
            if use[i] and abs(mm[i] - a - b * ss[i]) > lim:
                use[i] = False
        a, b, k, rms = _line_fit(ss, mm, use, n)
    return a, b, k, rms


@njit(cache=True)
def midline_fit(gray, cx, cy, ux, uy, s0, s1, n, half, thr, dark, out, buf, steep=True, outer=0.0, gap=0.0):
    """Line fit on the silhouette's two long edges (the second axis estimator).

    At n stations s in [s0, s1] along the axis (ux, uy) through (cx, cy), the grey
    profile across the axis (normal (-uy, ux)) is walked outward from the axis up to
    ``half`` px on each side; the edges are where it crosses ``thr`` (linear
    interpolation, sub-pixel), refined at the half level between the axis and the side's
    own background.  The midpoints m(s) = (e_left + e_right) / 2 are fit by least squares
    m(s) = a + b s, then refit without the stations whose residual is above 2.5x the rms
    (a rib, a glove's edge).

    With ``outer`` > 0 (a torch split lengthwise by a highlight, its outline completed, see
    :func:`outline_runs`) each station's cut is ``outer`` grey levels inside its own surround
    (the darker, for a ``dark`` blob, of the two sides ``half + out`` px out) instead of
    ``thr``; each side's first crossing is its outer edge, found across gaps of up to ``gap``
    px (:func:`_outer_walk`: the axis may lie on the highlight); each is refined at the half
    level between that side's extreme inside level (the body's own grey, not the highlight's)
    and its surround, at the crossing nearest the first walking back toward the axis
    (:func:`_edge_back`): the highlight's own flanks cross it too.  The inside level returned
    is then the mean of the stations' extremes.

    With ``steep`` the line itself is fit, over the stations kept, to the midpoints of the
    edges' steepest points (:func:`_steepest`) instead, with the same rejection.  A body
    shaded across its width (lit on one side, a darker limb on the other; the arc's glow
    and halo over it) has inner levels at its edges that are not the axis's: each half
    level then lies off its edge's middle by a different amount, and where the shading
    changes along the body (sections, ribs, the glow's fall-off) the midline turns —
    measured 0.05–0.15° on a 90 px torch.  The steepest points do not depend on the levels;
    they scatter more (their residual is about twice the crossings'), so the crossings'
    residual still judges straightness (the quality flags) and the steepest points'
    residual is returned apart, for the line's own uncertainty.

    ``buf`` is scratch, shape (7, >= max(n, 11)): rows 5 and 6 hold the two sides' profiles
    when they fit (2 (half + out) + 2 samples; else they are allocated).  Returns (a, b, k, rms, mean_width, inside,
    outside, rms_line): offset (px) and slope of the true axis relative to the given one,
    the stations used, the crossings' fit residual (px), the mean edge-to-edge width (px),
    the mean grey levels on the axis and ``out`` px beyond the edges (the local surround),
    and the residual of the line returned (px; = rms without ``steep``).
    """
    nx = -uy
    ny = ux
    ss = buf[0]
    mm = buf[1]
    ww = buf[2]
    gg = buf[3]
    use = np.zeros(n, np.bool_)
    # each side's walked profile (out to half + out every 0.5 px) in buf's rows 5 and 6
    n_prof = int(2.0 * (half + max(out, gap))) + 4
    if n_prof <= buf.shape[1]:
        prof0, prof1 = buf[5], buf[6]
    else:
        prof0, prof1 = np.empty(n_prof), np.empty(n_prof)
    Sin = 0.0
    Sout = 0.0
    nin = 0
    nout = 0
    for i in range(n):
        s = s0 + (s1 - s0) * (i + 0.5) / n
        px = cx + s * ux
        py = cy + s * uy
        v0 = _bilinear(gray, px, py)
        if v0 < 0.0:
            continue
        if outer > 0.0:
            sa = _bilinear(gray, px + (half + out) * nx, py + (half + out) * ny)
            sb = _bilinear(gray, px - (half + out) * nx, py - (half + out) * ny)
            if sa < 0.0 or sb < 0.0:
                continue
            t_st = min(sa, sb) - outer if dark else max(sa, sb) + outer
            e0, x0, m0 = _outer_walk(gray, px, py, nx, ny, 1.0, half, gap, t_st, dark, prof0)
            e1, x1, m1 = _outer_walk(gray, px, py, nx, ny, -1.0, half, gap, t_st, dark, prof1)
            if not (math.isfinite(e0) and math.isfinite(e1)):
                continue
        else:
            if (v0 >= thr) if dark else (v0 <= thr):
                continue
            t_st = thr
            x0 = x1 = v0
            # (each side's profile is sampled once: the refining walk reads the first's samples)
            e0, m0 = _edge_walk(gray, px, py, nx, ny, v0, 1.0, half, t_st, dark, prof0, 0)
            e1, m1 = _edge_walk(gray, px, py, nx, ny, v0, -1.0, half, t_st, dark, prof1, 0)
            if not (math.isfinite(e0) and math.isfinite(e1)):
                continue
        # refine each edge at the local half level between the axis and the side's own
        # background (a global threshold shifts an edge toward the darker background)
        vo0 = _bilinear(gray, px + (e0 + out) * nx, py + (e0 + out) * ny)
        vo1 = _bilinear(gray, px + (e1 - out) * nx, py + (e1 - out) * ny)
        if vo0 >= 0.0 and vo1 >= 0.0:
            lv0 = 0.5 * (x0 + vo0)
            lv1 = 0.5 * (x1 + vo1)
            if outer > 0.0 and ((lv0 < t_st) if dark else (lv0 > t_st)):
                r0 = _edge_back(prof0, m0, v0, e0, 1.0, lv0, dark)
            else:
                r0, m0 = _edge_walk(gray, px, py, nx, ny, v0, 1.0, half + out, lv0, dark, prof0, m0)
            if outer > 0.0 and ((lv1 < t_st) if dark else (lv1 > t_st)):
                r1 = _edge_back(prof1, m1, v0, e1, -1.0, lv1, dark)
            else:
                r1, m1 = _edge_walk(gray, px, py, nx, ny, v0, -1.0, half + out, lv1, dark, prof1, m1)
            if math.isfinite(r0) and math.isfinite(r1):
                e0, e1 = r0, r1
        ss[i] = s
        mm[i] = 0.5 * (e0 + e1)
        ww[i] = e0 - e1
        gg[i] = math.nan
        if steep:
            g0 = _steepest(gray, px, py, nx, ny, e0, 1.0, dark, buf[4])
            g1 = _steepest(gray, px, py, nx, ny, e1, -1.0, dark, buf[4])
            if math.isfinite(g0) and math.isfinite(g1):
                gg[i] = 0.5 * (g0 + g1)
        use[i] = True
        vi = v0
        if outer > 0.0:
            vi = min(x0, x1) if dark else max(x0, x1)
        Sin += vi
        nin += 1
        for e, sg in ((e0, 1.0), (e1, -1.0)):
            v = _bilinear(gray, px + (e + sg * out) * nx, py + (e + sg * out) * ny)
            if v >= 0.0:
                Sout += v
                nout += 1
    vin = Sin / nin if nin > 0 else math.nan
    vout = Sout / nout if nout > 0 else math.nan
    a, b, k, rms = _refit_line(ss, mm, use, n, 5)
    wsum = 0.0
    for i in range(n):
        if use[i]:
            wsum += ww[i]
    width = wsum / k if k > 0 else 0.0
    rms_line = rms
    if steep and k >= 6:
        # the line through the steepest points of the stations kept (those with both found;
        # ``use`` is done with: the width and k above are the crossings')
        m = 0
        for i in range(n):
            use[i] = use[i] and math.isfinite(gg[i])
            if use[i]:
                m += 1
        if m >= 6:
            ga, gb, gk, grms = _refit_line(ss, gg, use, n, 6)
            if gk >= 6 and math.isfinite(grms):
                a, b, rms_line = ga, gb, grms
    return a, b, k, rms, width, vin, vout, rms_line


@njit(cache=True)
def rod_tip(gray, ex, ey, ux, uy, nx, ny, s_far, side, thr, prof, inner=0.0):
    """End of the torch's body (cup, nozzle) continuing the axis beyond the silhouette's end.

    The contrast of the body against its two sides ``side`` px away (:func:`_rod_contrast`:
    the mean |level − m| on the axis and ``inner`` px to either side of it, m the mean of
    the sides l and r, less |l − r|/2, which discounts a background gradient; with
    ``inner`` = 0 the axis alone, |c − m| − |l − r|/2) is sampled every 0.5 px from the
    silhouette's end (ex, ey) out to ``s_far`` along (ux, uy) into ``prof``; the end is
    found by :func:`profile_end`.  Sampled beside the axis too, a lit body of the
    background's mean grey — bright on one side, shaded on the other — shows although its
    middle matches the background.  Returns s (px from the end), or -1.
    """
    n = min(int(s_far / 0.5) + 1, len(prof))
    for i in range(n):
        v = _rod_contrast(gray, ex + 0.5 * i * ux, ey + 0.5 * i * uy, nx, ny, inner, side)
        prof[i] = 0.0 if math.isnan(v) else v
    return profile_end(prof, n, thr)


@njit(cache=True)
def end_step(gray, ex, ey, ux, uy, nx, ny, back, reach, inner, plateau, dark, prof):
    """The body's end along the axis as the step in grey where it ends, not a threshold.

    The arc's glow multiplies everything near it: the body's last pixels brighten past the
    silhouette's threshold (its end is "eaten", by a body width or more), while the step
    between the body and what follows it (a lit cup, the background) keeps its place and
    its ratio.  The profile along the axis (the mean of the axis and ``inner`` px to
    either side of it, every 0.25 px over [−back, reach] from (ex, ey)) is searched for
    its steepest change toward the background (a rise when ``dark``); the end is where
    the profile crosses the half level between the two plateaus either side of that
    step (their means over ``plateau`` px, from 1 px beside it):

        s* = argmax_s ± (I(s + ½) − I(s − ½)),   lo = Ī[s* − 1 − l, s* − 1],  hi = Ī[s* + 1, s* + 1 + l]
        s_end: I(s_end) = (lo + hi) / 2 on [s* − 1, s* + 1]

    ``prof`` is scratch (>= (back + reach) / 0.25 + 1).  Returns (s_end, step): s_end in
    px from (ex, ey) along (ux, uy), step = ±(hi − lo) (> 0 toward the background); NaN
    when the profile leaves the image.
    """
    n = int((back + reach) / 0.25) + 1
    if n > len(prof) or n < 9:
        return math.nan, 0.0
    sg = 1.0 if dark else -1.0
    for i in range(n):
        s = -back + 0.25 * i
        px = ex + s * ux
        py = ey + s * uy
        v = _bilinear(gray, px, py)
        a = _bilinear(gray, px + inner * nx, py + inner * ny)
        b = _bilinear(gray, px - inner * nx, py - inner * ny)
        if v < 0.0 or a < 0.0 or b < 0.0:
            return math.nan, 0.0
        prof[i] = (v + a + b) / 3.0
    # steepest change toward the background: differences over 1 px (4 samples)
    best, ib = -1e30, -1
    for i in range(2, n - 2):
        d = sg * (prof[i + 2] - prof[i - 2])
        if d > best:
            best, ib = d, i
    if ib < 0:
        return math.nan, 0.0
    k = int(plateau / 0.25)
    lo_s, lo_n, hi_s, hi_n = 0.0, 0, 0.0, 0
    for i in range(max(0, ib - 4 - k), max(0, ib - 4) + 1):
        lo_s += prof[i]
        lo_n += 1
    for i in range(min(n - 1, ib + 4), min(n - 1, ib + 4 + k) + 1):
        hi_s += prof[i]
        hi_n += 1
    lo = lo_s / lo_n
    hi = hi_s / hi_n
    half = 0.5 * (lo + hi)
    s_end = -back + 0.25 * ib
    for i in range(max(1, ib - 4), min(n - 1, ib + 4) + 1):
        # the last crossing of the half level from the body's side within the step
        if sg * (prof[i - 1] - half) <= 0.0 < sg * (prof[i] - half):
            dv = prof[i] - prof[i - 1]
            a = (half - prof[i - 1]) / dv if dv != 0.0 else 0.5
            s_end = -back + 0.25 * (i - 1 + a)
    return s_end, sg * (hi - lo)


@njit(cache=True)
def noise_sigma(gray, blur, x0, y0, w, h, step):
    """Sensor noise σ (grey levels) from the residual of the 3x3 blur: I − G*I has
    σ_r = σ √(1 − 2 g₀ + Σ g²) = 0.904 σ for σ_G = 1.5; σ_r from the median absolute
    residual (1.4826 MAD), on every ``step``-th pixel."""
    hist = np.zeros(256)
    n = 0
    for y in range(y0, y0 + h, step):
        for x in range(x0, x0 + w, step):
            d = int(abs(np.int64(gray[y, x]) - np.int64(blur[y, x])))
            hist[int(min(d, 255))] += 1
            n += 1
    if n == 0:
        return 1.0
    half = 0.5 * n
    acc = 0.0
    for i in range(256):
        acc += hist[i]
        if acc >= half:
            # median of |d| (integers): interpolate within the bin
            prev = acc - hist[i]
            med = i - 0.5 + (half - prev) / max(hist[i], 1.0)
            return max(0.5, 1.4826 * max(med, 0.25) / 0.904)
    return 1.0


@njit(cache=True)
def _bilinear3(img, x, y, out):
    h, w = img.shape[0], img.shape[1]
    if x < 0.0 or y < 0.0 or x > w - 1.0 or y > h - 1.0:
        return False
    x0 = int(x)
    y0 = int(y)
    x1 = min(x0 + 1, w - 1)
    y1 = min(y0 + 1, h - 1)
    fx = x - x0
    fy = y - y0
    for k in range(3):
        out[k] = (img[y0, x0, k] * (1 - fx) + img[y0, x1, k] * fx) * (1 - fy) + (
            img[y1, x0, k] * (1 - fx) + img[y1, x1, k] * fx) * fy
    return True


@njit(cache=True)
def color_contrast_profile(img, ex, ey, ux, uy, nx, ny, s_far, side, prof):
    """rod_tip's contrast profile on a colour (HxWx3) image: the colour distance
    con(s) = ‖c − (l + r)/2‖ − ‖l − r‖/2 (a colour torch part on a grey background shows
    even where the grey levels match).  Fills prof[:n] and returns n."""
    n = min(int(s_far / 0.5) + 1, len(prof))
    c = np.empty(3)
    l = np.empty(3)
    r = np.empty(3)
    for i in range(n):
        s = 0.5 * i
        px = ex + s * ux
        py = ey + s * uy
        ok = _bilinear3(img, px, py, c)
        ok = ok and _bilinear3(img, px + side * nx, py + side * ny, l)
        ok = ok and _bilinear3(img, px - side * nx, py - side * ny, r)
        if not ok:
            prof[i] = 0.0
            continue
        a = 0.0
        b = 0.0
        for k in range(3):
            d = c[k] - 0.5 * (l[k] + r[k])
            a += d * d
            e = l[k] - r[k]
            b += e * e
        prof[i] = math.sqrt(a) - 0.5 * math.sqrt(b)
    return n


@njit(cache=True)
def profile_end(prof, n, thr):
    """End of the torch's body (cup, nozzle, electrode) from a contrast profile along the axis.

    The body's level is the median contrast of the first 8 px beyond the silhouette's
    end; the body ends where the contrast falls below half that level and stays there
    for 2 px (4 samples), interpolated linearly at the half level.  Returns s (px), or
    -1 when no body is seen (level <= thr).  A thin, faint electrode beyond a bright
    cup is not followed: the end is the last strong part.
    """
    m = min(n, 17)
    if m < 6:
        return -1.0
    win = np.sort(prof[1:m].copy())
    rod = win[len(win) // 2]
    if rod <= thr:
        return -1.0
    level = 0.5 * rod
    for i in range(2, n - 3):
        if prof[i] < level and prof[i + 1] < level and prof[i + 2] < level and prof[i + 3] < level:
            a = prof[i - 1] - prof[i]
            f = (prof[i - 1] - level) / a if a > 0 else 0.5
            return 0.5 * (i - 1) + 0.5 * min(max(f, 0.0), 1.0)
    return -1.0





@njit(cache=True)
def _rod_contrast(gray, px, py, nx, ny, inner, side):
    """Contrast of a thin rod at (px, py) across the normal n: the mean |level − m| of the
    centre and of ±inner against m, the mean of the two sides at ±side, less half the sides'
    own difference (a single edge is not a rod); NaN where a sample leaves the image.
    """
    c = _bilinear(gray, px, py)
    ca = _bilinear(gray, px + inner * nx, py + inner * ny)
    cb = _bilinear(gray, px - inner * nx, py - inner * ny)
    l = _bilinear(gray, px + side * nx, py + side * ny)  # noqa: E741
    r = _bilinear(gray, px - side * nx, py - side * ny)
    if c < 0.0 or l < 0.0 or r < 0.0 or ca < 0.0 or cb < 0.0:
        return math.nan
    m = 0.5 * (l + r)
    return (abs(c - m) + abs(ca - m) + abs(cb - m)) / 3.0 - 0.5 * abs(l - r)

@njit(cache=True)
def electrode_end(gray, ex, ey, ux, uy, nx, ny, s_far, inner, side, thr, skip, min_len, prof, clutter=0.0):
    """End of a thin electrode (or wire stub) continuing the axis beyond the torch body's end.

    From the body's end (ex, ey) the contrast of the electrode against its sides,
    con(s) = (|c − m| + |c₊ − m| + |c₋ − m|)/3 − |l − r|/2, m = (l + r)/2, c on the axis,
    c± ``inner`` px to either side (a lit cylinder is bright on one side and dark on the
    other: both count), l and r ``side`` px along ±(nx, ny) (just wider than the
    electrode), is sampled every 0.25 px out to ``s_far``
    along (ux, uy) on the blurred grey image into ``prof``.  The electrode's level is the
    stretch from where the contrast first exceeds ``thr`` (within 3 px of the
    body) to where it stays below ``thr`` for 1 px (4 samples); its level is the median
    over that stretch's plateau (the samples above half its peak; it must exceed ``thr``, and
    the stretch be ``min_len`` px long — counted from the end of the body's rim where the
    contrast within ``skip`` before it is at or below −thr, the sides still on the body — and
    the level exceed ``clutter``, the background
    texture's level, see :func:`contrast_clutter`) and its end the first fall through half that level
    after the peak, interpolated.  Returns (s, strict): s (px from the body's end), 0 when no
    electrode shows (level <= thr), or -1 when the profile never falls (the electrode runs into
    something: not measured); strict is True when the stretch above ``thr`` alone is
    ``min_len`` long (False: it needed the rim's share — a faint electrode whose end is less
    sure, or one partly hidden by the rim).
    """
    n = min(int(s_far / 0.25) + 1, len(prof))
    if n < 8:
        return -1.0, False
    for i in range(n):
        s = 0.25 * i
        px = ex + s * ux
        py = ey + s * uy
        v = _rod_contrast(gray, px, py, nx, ny, inner, side)
        prof[i] = 0.0 if math.isnan(v) else v
    # the electrode shows past the body's blurred rim (``skip`` px) and within 3 px of it
    i0 = int(skip / 0.25)
    start = -1
    for i in range(i0, min(n, i0 + 13)):
        if prof[i] > thr:
            start = i
            break
    if start < 0:
        return 0.0, False
    while start > 0 and prof[start - 1] > thr:
        start -= 1
    # the electrode's stretch: from the start to the first 1 px (4 samples) below thr
    stop = -1
    for i in range(start + 1, n - 3):
        if prof[i] < thr and prof[i + 1] < thr and prof[i + 2] < thr and prof[i + 3] < thr:
            stop = i
            break
    if stop < 0:
        return -1.0, False
    # its level: the median over the stretch's plateau (the samples above half its peak:
    # neither the body's blurred rim nor the background texture the stretch may run on into
    # beyond the end set it); the end: the first fall through half that level after the
    # peak, interpolated (a textured background beyond the end may rise again, the rod
    # does not fall through half its level before its end)
    pk = start
    for i in range(start, stop):
        if prof[i] > prof[pk]:
            pk = i
    top = 0.5 * prof[pk]
    m = 0
    for i in range(start, stop):
        if prof[i] >= top:
            m += 1
    plateau = np.empty(m)
    m = 0
    for i in range(start, stop):
        if prof[i] >= top:
            plateau[m] = prof[i]
            m += 1
    level = np.median(plateau)
    # the stretch's length counts from where the body's rim lets go of the sides: where the
    # contrast is at or below −thr within the blur's reach (``skip``) before the start, the
    # side samples still lie on the body (lit on one side, shaded on the other), so the
    # electrode, which begins at the body, was hidden there rather than absent
    first = start
    for i in range(start - 1, max(start - 1 - int(skip / 0.25), -1), -1):
        if prof[i] <= -thr:
            first = i + 1
            break
    if level <= thr or level <= clutter or 0.25 * (stop - first) < min_len:
        return 0.0, False  # a noise blip, the rim's tail or the background's texture, not an electrode
    half = 0.5 * level
    i = pk + 1
    while i < stop and prof[i] >= half:
        i += 1
    a = prof[i - 1] - prof[i]
    f = (prof[i - 1] - half) / a if a > 0 else 0.5
    return 0.25 * (i - 1) + 0.25 * min(max(f, 0.0), 1.0), 0.25 * (stop - start) >= min_len


@njit(cache=True)
def contrast_clutter(gray, ex, ey, ux, uy, nx, ny, s0, s_far, inner, side, off, q):
    """Clutter level of :func:`electrode_end`'s contrast: the same operator sampled (every
    0.5 px, s0 <= s <= s_far along (ux, uy) from (ex, ey)) on two control lines ``off`` px to
    either side of the axis along (nx, ny), where no electrode is; returns the q-quantile
    (0 <= q <= 1) of those values (0 when none lie in the image).  The contrast is rectified
    (|.|), so a textured background (a plate's surface, spatter, the bead's ripples) gives it
    a positive level that the sensor noise alone does not predict: an electrode must stand
    above this level to be told from the background (a constant false-alarm rate test)."""
    n = int((s_far - s0) / 0.5) + 1
    if n < 1:
        return 0.0
    vals = np.empty(2 * n)
    k = 0
    for i in range(n):
        s = s0 + 0.5 * i
        for sg in (-1.0, 1.0):
            px = ex + s * ux + sg * off * nx
            py = ey + s * uy + sg * off * ny
            v = _rod_contrast(gray, px, py, nx, ny, inner, side)
            if math.isnan(v):
                continue
            vals[k] = v
            k += 1
    if k == 0:
        return 0.0
    v = np.sort(vals[:k])
    return v[min(k - 1, int(q * (k - 1) + 0.5))]


@njit(cache=True)
def any_at_least(img, x0, y0, x1, y1, level, channel, step):
    """Is any value of img[y0:y1:step, x0:x1:step] (of ``channel`` when img is HxWxC) >= level?
    (Stops at the first.)"""
    for y in range(y0, y1, step):
        for x in range(x0, x1, step):
            if img.ndim == 3:
                if img[y, x, channel] >= level:
                    return True
            elif img[y, x] >= level:
                return True
    return False


@njit(cache=True)
def saturated_centroid(img, x0, y0, x1, y1, level, step):
    """Count and centroid (u, v) of the pixels of img[y0:y1:step, x0:x1:step] at or above
    ``level`` in every channel (saturated white: the arc's glare), in full-image coordinates."""
    n = 0
    su = 0.0
    sv = 0.0
    for y in range(y0, y1, step):
        for x in range(x0, x1, step):
            ok = True
            if img.ndim == 3:
                for ch in range(img.shape[2]):
                    if img[y, x, ch] < level:
                        ok = False
                        break
            elif img[y, x] < level:
                ok = False
            if ok:
                n += 1
                su += x
                sv += y
    if n == 0:
        return 0, 0.0, 0.0
    return n, su / n, sv / n


@njit(cache=True)
def label_stats(labels, n, out, mom):
    """Area, bounding box and moments of labels 1..n-1 in one pass (what
    ``cv2.connectedComponentsWithStats`` returns, and :func:`component_moments` of each, without
    their cost): out[k, :5] = (x, y, w, h, area), rows 0..n-1 of an (N, 10) int64 array (columns
    5..9 hold the sums below); mom[k] = (m00, cx, cy, μ20, μ02, μ11), rows of an (N, 6) float64
    array, as component_moments gives them for the label's box (bit for bit: the same sums,
    exact in integers).

    The pixels come in runs along each row; a run x = a .. b−1 on row y adds
        L = b − a,   Σx = (a + b − 1) L / 2,   Σx² = Q(b) − Q(a),   Q(m) = (m − 1) m (2m − 1) / 6,
        Σy = L y,    Σy² = L y²,   Σxy = y Σx
    and the sums about the box's corner (x₀, y₀) follow from those about the region's:
        Σ(x − x₀)² = Σx² − 2 x₀ Σx + L x₀²,   Σ(x − x₀)(y − y₀) = Σxy − y₀ Σx − x₀ Σy + L x₀ y₀
    """
    h, w = labels.shape
    acc = out[:, 5:]  # Σx, Σy, Σx², Σy², Σxy about the region's corner
    for k in range(n):
        out[k, 0] = w
        out[k, 1] = h
        out[k, 2] = -1
        out[k, 3] = -1
        for j in range(4, 10):
            out[k, j] = 0
    # run by run along each row: a component's pixels come in runs, so the box, the area and
    # the moments' sums change only once per run
    for y in range(h):
        x = 0
        while x < w:
            k = labels[y, x]
            if k <= 0:
                x += 1
                continue
            x0 = x
            x += 1
            while x < w and labels[y, x] == k:
                x += 1
            if x0 < out[k, 0]:
                out[k, 0] = x0
            if x - 1 > out[k, 2]:
                out[k, 2] = x - 1
            if y < out[k, 1]:
                out[k, 1] = y
            if y > out[k, 3]:
                out[k, 3] = y
            ln = x - x0
            out[k, 4] += ln
            sx = (x0 + x - 1) * ln // 2
            acc[k, 0] += sx
            acc[k, 1] += ln * y
            acc[k, 2] += ((x - 1) * x * (2 * x - 1) - (x0 - 1) * x0 * (2 * x0 - 1)) // 6
            acc[k, 3] += ln * y * y
            acc[k, 4] += y * sx
    for k in range(n):
        a = out[k, 4]
        if a > 0:
            out[k, 2] = out[k, 2] - out[k, 0] + 1
            out[k, 3] = out[k, 3] - out[k, 1] + 1
            bx = out[k, 0]
            by = out[k, 1]
            # sums about the box's corner, then component_moments' own float steps
            nf = float(a)
            mx = float(acc[k, 0] - a * bx) / nf
            my = float(acc[k, 1] - a * by) / nf
            sxx = float(acc[k, 2] - 2 * bx * acc[k, 0] + a * bx * bx)
            syy = float(acc[k, 3] - 2 * by * acc[k, 1] + a * by * by)
            sxy = float(acc[k, 4] - by * acc[k, 0] - bx * acc[k, 1] + a * bx * by)
            mom[k, 0] = nf
            mom[k, 1] = mx + bx
            mom[k, 2] = my + by
            mom[k, 3] = sxx - nf * mx * mx
            mom[k, 4] = syy - nf * my * my
            mom[k, 5] = sxy - nf * mx * my
        else:
            out[k, 2] = 0
            out[k, 3] = 0
            mom[k, 0] = 0.0
            mom[k, 1] = math.nan
            mom[k, 2] = math.nan
            mom[k, 3] = 0.0
            mom[k, 4] = 0.0
            mom[k, 5] = 0.0
    return n


@njit(cache=True)
def frame_photometry(img, step, channel, sat_level):
    """Mean grey level and fraction of pixels >= sat_level over every ``step``-th pixel of a
    frame (HxW, or HxWxC using ``channel``) -- the flash test's inputs, in one pass."""
    h, w = img.shape[0], img.shape[1]
    acc = 0.0
    nsat = 0
    n = 0
    for y in range(0, h, step):
        for x in range(0, w, step):
            v = img[y, x, channel] if img.ndim == 3 else img[y, x]
            acc += v
            if v >= sat_level:
                nsat += 1
            n += 1
    if n == 0:
        return 0.0, 0.0
    return acc / n, nsat / n


# ---- the lens (radial-tangential, OpenCV's k1 k2 p1 p2 k3) ------------------------------------


@njit(cache=True)
def undistort_px(u, v, fx, fy, cx, cy, k1, k2, p1, p2, k3):
    """Distorted pixel -> undistorted pixel by OpenCV's fixed-point iteration, with its
    default count of five (so the tracker's rays are the camera model's, which calls
    cv2.undistortPoints; five leave < 0.003 px at the corners of a k1 = −0.2 lens):

    x ← (x_d − Δx(x, y)) / ρ(x, y),  y ← (y_d − Δy(x, y)) / ρ(x, y)

    with ρ = 1 + k1 r² + k2 r⁴ + k3 r⁶ and the tangential terms Δx = 2 p1 x y + p2 (r² + 2x²),
    Δy = p1 (r² + 2y²) + 2 p2 x y (the model cv2.projectPoints applies).
    """
    xd = (u - cx) / fx
    yd = (v - cy) / fy
    x, y = xd, yd
    for _ in range(5):
        r2 = x * x + y * y
        rho = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        dx = 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
        dy = p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
        x = (xd - dx) / rho
        y = (yd - dy) / rho
    return fx * x + cx, fy * y + cy


# ---- a torch split lengthwise (the silhouette's outline completed) ----------------------------


@njit(cache=True)
def outline_runs(seg, mask, cx, cy, ux, uy, s_lo, s_hi, half, off, lim, min_w, max_w, gap, dark, lev):
    """The outline around a lengthwise part of a blob, station by station, into ``mask``.

    Stations every px along the axis (ux, uy) through (cx, cy), s in [s_lo, s_hi] (n = (−uy, ux)
    across).  Each station's cut is ``lim`` inside its own surround — the grey at ±``off``
    across, the darker of the two for a ``dark`` blob (a bright thing beside it, the arc's
    glare, does not raise the cut; a dark one lowers it: less is taken), median-filtered over
    5 stations: a glow that brightens the surround toward the tip brightens the body alike.
    From the axis the run on the blob's side of the cut is walked out every 0.5 px on either
    side, up to ``half``, across gaps of up to ``gap`` px (the axis itself may lie on the
    highlight; under the arc's glow a highlight may be as bright as the surround: the body
    resumes beyond it); a station whose run reaches ``half``,
    is wider than ``max_w`` (a glove, something merged) or narrower than ``min_w`` (nothing
    added to the part: the highlight as bright as the surround there) keeps nothing.  The mask (cleared
    first) holds every pixel within its station's run.  ``lev``: scratch of at least
    4 (s_hi − s_lo + 1) + 5.  Returns the median cut (nan when no station kept a run).
    """
    h, w = mask.shape
    nx = -uy
    ny = ux
    n = int(s_hi - s_lo) + 1
    mask[:, :] = 0
    if n < 1 or 4 * n + 5 > lev.shape[0]:
        return math.nan
    sur = lev[0:n]
    cut = lev[n : 2 * n]
    rp = lev[2 * n : 3 * n]
    rm = lev[3 * n : 4 * n]
    win = lev[4 * n : 4 * n + 5]
    for i in range(n):
        s = s_lo + i
        px = cx + s * ux
        py = cy + s * uy
        a = _bilinear(seg, px + off * nx, py + off * ny)
        b = _bilinear(seg, px - off * nx, py - off * ny)
        if a < 0.0 and b < 0.0:
            sur[i] = math.nan
        elif a < 0.0:
            sur[i] = b
        elif b < 0.0:
            sur[i] = a
        else:
            sur[i] = min(a, b) if dark else max(a, b)
    for i in range(n):
        k = 0
        for j in range(max(0, i - 2), min(n, i + 3)):
            v = sur[j]
            if v == v:
                q = k  # insertion into the sorted window
                while q > 0 and win[q - 1] > v:
                    win[q] = win[q - 1]
                    q -= 1
                win[q] = v
                k += 1
        if k == 0:
            cut[i] = math.nan
        else:
            med = win[k // 2] if k % 2 == 1 else 0.5 * (win[k // 2 - 1] + win[k // 2])
            cut[i] = med - lim if dark else med + lim
    # the runs
    kept = 0
    for i in range(n):
        rp[i] = -1.0
        rm[i] = -1.0
        t_c = cut[i]
        if t_c != t_c:
            continue
        s = s_lo + i
        px = cx + s * ux
        py = cy + s * uy
        if _bilinear(seg, px, py) < 0.0:
            continue
        ok = True
        for side in range(2):
            sg = 1.0 if side == 0 else -1.0
            t = 0.5
            last = 0.0
            while True:
                if t > half:
                    if last > half - 1.0:
                        ok = False  # the run reached the band's edge: not an outline
                    break
                v = _bilinear(seg, px + sg * t * nx, py + sg * t * ny)
                if v < 0.0:
                    break
                if (v < t_c) if dark else (v > t_c):
                    last = t
                elif t - last > gap:
                    break
                t += 0.5
            if not ok:
                break
            if side == 0:
                rp[i] = last
            else:
                rm[i] = last
        if not ok or rp[i] + rm[i] > max_w or rp[i] + rm[i] < min_w:
            rp[i] = -1.0
            rm[i] = -1.0
        else:
            kept += 1
    if kept == 0:
        return math.nan
    # the band's bounding box, then every pixel within its station's run
    xs0 = 1e9
    xs1 = -1e9
    ys0 = 1e9
    ys1 = -1e9
    for sa in (s_lo, s_hi):
        for da in (-half, half):
            x = cx + sa * ux + da * nx
            y = cy + sa * uy + da * ny
            xs0 = min(xs0, x)
            xs1 = max(xs1, x)
            ys0 = min(ys0, y)
            ys1 = max(ys1, y)
    bx0 = max(0, int(math.floor(xs0)))
    bx1 = min(w - 1, int(math.ceil(xs1)))
    by0 = max(0, int(math.floor(ys0)))
    by1 = min(h - 1, int(math.ceil(ys1)))
    for y in range(by0, by1 + 1):
        dy = y - cy
        for x in range(bx0, bx1 + 1):
            dx = x - cx
            s = dx * ux + dy * uy
            i = int(math.floor(s - s_lo + 0.5))
            if i < 0 or i >= n or rp[i] < 0.0:
                continue
            d = -dx * uy + dy * ux
            if -rm[i] - 0.5 <= d <= rp[i] + 0.5:
                mask[y, x] = 255
    # the median cut of the stations kept
    k = 0
    for i in range(n):
        if rp[i] >= 0.0:
            sur[k] = cut[i]
            k += 1
    for a in range(1, k):
        v = sur[a]
        b = a - 1
        while b >= 0 and sur[b] > v:
            sur[b + 1] = sur[b]
            b -= 1
        sur[b + 1] = v
    return sur[k // 2]
