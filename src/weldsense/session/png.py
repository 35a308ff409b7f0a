"""A fast PNG reader for recorded frames (process and replay): the same pixels as ``cv2.imread``, in about a third of the time.

A recorded frame is a noisy 8-bit image that deflate barely compresses, so decoding it is
almost all inflate: libpng's zlib spends ~5 ms on a 640x480 BGR frame.  This reader
inflates with ISA-L (``isal.isal_zlib``, ~3x faster than zlib; zlib when isal is not
installed) and undoes the PNG row filters (PNG spec §9: None, Sub, Up, Average, Paeth)
in a compiled loop that releases the GIL, so several frames decode at once beside the
estimator.

Only what a camera recording holds is read here: 8-bit grey (colour type 0) or RGB
(colour type 2), not interlaced, no transparency chunk.  Anything else — and any file
this reader cannot parse — goes to ``cv2.imread(path, cv2.IMREAD_ANYCOLOR)``, so the
result is always what OpenCV would give: HxW grey or HxWx3 BGR uint8.
"""

from __future__ import annotations

import struct

import numpy as np
from numba import njit

try:  # ISA-L's inflate; the standard library's zlib gives the same bytes, slower
    from isal import isal_zlib as _zlib
except ImportError:  # pragma: no cover - isal is a dependency; the fallback is for odd platforms
    import zlib as _zlib

_SIGNATURE = b"\x89PNG\r\n\x1a\n"


@njit(cache=True, nogil=True)
def unfilter(raw, h, stride, bpp, out):
    """PNG row filters undone: ``raw`` (h rows of 1 filter byte + stride bytes) -> ``out`` (h, stride).

    With a = the byte bpp to the left (0 at the row start), b = the byte above (0 on the
    first row), c = the byte above a:

        0 None  x          1 Sub  x + a          2 Up  x + b
        3 Avg   x + ⌊(a + b) / 2⌋                4 Paeth  x + PaethPredictor(a, b, c)

    all mod 256.  Returns False for an unknown filter type.
    """
    for y in range(h):
        f = raw[y * (stride + 1)]
        src = y * (stride + 1) + 1
        row = out[y]
        if f == 0:
            for x in range(stride):
                row[x] = raw[src + x]
        elif f == 1 and bpp == 3:  # the common case (OpenCV writes Sub rows): sums kept in registers
            a0 = a1 = a2 = 0
            for x in range(0, stride, 3):
                a0 = (a0 + raw[src + x]) & 255
                a1 = (a1 + raw[src + x + 1]) & 255
                a2 = (a2 + raw[src + x + 2]) & 255
                row[x] = a0
                row[x + 1] = a1
                row[x + 2] = a2
        elif f == 1:
            for x in range(bpp):
                row[x] = raw[src + x]
            for x in range(bpp, stride):
                row[x] = (raw[src + x] + row[x - bpp]) & 255
        elif y == 0:  # Up, Avg, Paeth with a zero row above: Up = None, Avg = x + a/2, Paeth = Sub
            for x in range(stride):
                a = np.int32(row[x - bpp]) if x >= bpp else np.int32(0)
                p = np.int32(0) if f == 2 else (a >> 1 if f == 3 else a)
                if f > 4:
                    return False
                row[x] = (np.int32(raw[src + x]) + p) & 255
        else:
            up = out[y - 1]
            if f == 2:
                for x in range(stride):
                    row[x] = (raw[src + x] + up[x]) & 255
            elif f == 3:
                for x in range(bpp):
                    row[x] = (np.int32(raw[src + x]) + (np.int32(up[x]) >> 1)) & 255
                for x in range(bpp, stride):
                    row[x] = (np.int32(raw[src + x]) + ((np.int32(row[x - bpp]) + np.int32(up[x])) >> 1)) & 255
            elif f == 4:
                for x in range(bpp):
                    row[x] = (raw[src + x] + up[x]) & 255  # a = c = 0: the predictor is b
                for x in range(bpp, stride):
                    a = np.int32(row[x - bpp])
                    b = np.int32(up[x])
                    c = np.int32(up[x - bpp])
                    pa = abs(b - c)
                    pb = abs(a - c)
                    pc = abs(a + b - 2 * c)
                    if pa <= pb and pa <= pc:
                        p = a
                    elif pb <= pc:
                        p = b
                    else:
                        p = c
                    row[x] = (np.int32(raw[src + x]) + p) & 255
            else:
                return False
    return True


def _parse(data: bytes):
    """(width, height, channels, IDAT bytes) of a plain 8-bit grey/RGB PNG, else None."""
    if data[:8] != _SIGNATURE:
        return None
    pos, n = 8, len(data)
    ihdr = None
    idat = []
    while pos + 8 <= n:
        (length,) = struct.unpack_from(">I", data, pos)
        kind = data[pos + 4 : pos + 8]
        body = data[pos + 8 : pos + 8 + length]
        pos += 12 + length
        if kind == b"IHDR":
            ihdr = struct.unpack(">IIBBBBB", body)
        elif kind == b"IDAT":
            idat.append(body)
        elif kind in (b"tRNS", b"PLTE"):
            return None  # transparency or a palette: OpenCV's rules, not ours
        elif kind == b"IEND":
            break
    if ihdr is None or not idat:
        return None
    w, h, depth, ctype, _comp, _filt, interlace = ihdr
    if depth != 8 or ctype not in (0, 2) or interlace != 0 or w == 0 or h == 0:
        return None
    return int(w), int(h), 1 if ctype == 0 else 3, b"".join(idat)


def read_png(path):
    """The image of a PNG file, as ``cv2.imread(path, cv2.IMREAD_ANYCOLOR)`` gives it (None if unreadable)."""
    import cv2

    try:
        with open(path, "rb") as f:
            data = f.read()
    except OSError:
        return None
    parsed = _parse(data)
    if parsed is not None:
        w, h, ch, idat = parsed
        stride = w * ch
        try:
            raw = np.frombuffer(_zlib.decompress(idat), np.uint8)
        except Exception:  # a damaged stream: let OpenCV report it
            raw = None
        if raw is not None and raw.size == h * (stride + 1):
            out = np.empty((h, stride), np.uint8)
            if unfilter(raw, h, stride, ch, out):
                if ch == 1:
                    return out
                return cv2.cvtColor(out.reshape(h, w, 3), cv2.COLOR_RGB2BGR)
    return cv2.imread(str(path), cv2.IMREAD_ANYCOLOR)
