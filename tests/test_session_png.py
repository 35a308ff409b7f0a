"""The replay's PNG reader gives OpenCV's pixels for every PNG row filter, and falls back for the rest."""

from __future__ import annotations

import struct
import zlib

import cv2
import numpy as np
import pytest

from weldsense.session.png import _parse, read_png

FILTERS = {0: cv2.IMWRITE_PNG_FILTER_NONE, 1: cv2.IMWRITE_PNG_FILTER_SUB, 2: cv2.IMWRITE_PNG_FILTER_UP,
           3: cv2.IMWRITE_PNG_FILTER_AVG, 4: cv2.IMWRITE_PNG_FILTER_PAETH}


def _image(rng, shape):
    """Noise over smooth shading with flat and saturated patches (every predictor branch)."""
    h, w = shape[:2]
    base = np.add.outer(np.linspace(0, 200, h), np.linspace(0, 55, w))
    img = base[..., None] if len(shape) == 3 else base
    img = img + rng.normal(0, 25, shape)
    img = np.clip(img, 0, 255).astype(np.uint8)
    img[: h // 4, : w // 3] = 7
    img[h // 2 :, w // 2 :] = 255
    return img


@pytest.mark.parametrize("kind", sorted(FILTERS))
@pytest.mark.parametrize("shape", [(37, 53), (37, 53, 3), (120, 161, 3)])
def test_every_row_filter_decodes_to_opencvs_pixels(tmp_path, kind, shape):
    img = _image(np.random.default_rng(kind * 10 + len(shape)), shape)
    ok, buf = cv2.imencode(".png", img, [cv2.IMWRITE_PNG_FILTER, FILTERS[kind]])
    assert ok
    data = buf.tobytes()
    w, h, ch, idat = _parse(data)
    raw = np.frombuffer(zlib.decompress(idat), np.uint8).reshape(h, -1)
    assert set(raw[:, 0].tolist()) == {kind}, "the file does not use the filter under test"
    path = tmp_path / "f.png"
    path.write_bytes(data)
    got = read_png(path)
    np.testing.assert_array_equal(got, cv2.imread(str(path), cv2.IMREAD_ANYCOLOR))
    np.testing.assert_array_equal(got, img)


def test_other_pngs_and_bad_files_go_to_opencv(tmp_path):
    rng = np.random.default_rng(3)
    cv2.imwrite(str(tmp_path / "16bit.png"), rng.integers(0, 65535, (20, 30), dtype=np.uint16))
    cv2.imwrite(str(tmp_path / "bgra.png"), rng.integers(0, 255, (20, 30, 4), dtype=np.uint8))
    for name in ("16bit.png", "bgra.png"):
        p = tmp_path / name
        np.testing.assert_array_equal(read_png(p), cv2.imread(str(p), cv2.IMREAD_ANYCOLOR))
    # a truncated stream and a file that is no PNG: what OpenCV says (None here)
    good = cv2.imencode(".png", _image(rng, (30, 40, 3)))[1].tobytes()
    (tmp_path / "cut.png").write_bytes(good[: len(good) // 2])
    (tmp_path / "text.png").write_bytes(b"not an image")
    for name in ("cut.png", "text.png"):
        p = tmp_path / name
        assert read_png(p) is None and cv2.imread(str(p), cv2.IMREAD_ANYCOLOR) is None
    assert read_png(tmp_path / "missing.png") is None


def test_a_png_with_a_palette_is_left_to_opencv(tmp_path):
    # a hand-made 2x2 palette PNG (colour type 3): OpenCV expands it, we must not touch it
    def chunk(kind, body):
        return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body) & 0xFFFFFFFF)

    ihdr = struct.pack(">IIBBBBB", 2, 2, 8, 3, 0, 0, 0)
    plte = bytes([255, 0, 0, 0, 255, 0, 0, 0, 255])
    idat = zlib.compress(bytes([0, 0, 1, 0, 2, 0]))
    data = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"PLTE", plte) + chunk(b"IDAT", idat) + chunk(b"IEND", b"")
    p = tmp_path / "pal.png"
    p.write_bytes(data)
    assert _parse(data) is None
    want = cv2.imread(str(p), cv2.IMREAD_ANYCOLOR)
    assert want is not None
    np.testing.assert_array_equal(read_png(p), want)
