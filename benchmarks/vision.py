"""Vision speed and accuracy: the silhouette tracker, marker mode and a plain OpenCV pipeline.

All three run single-threaded (cv2.setNumThreads(1)) on the same 640x480 simulated frames
(held in memory, so decoding is not timed) in the same run (the silhouette tracker and the
plain pipeline in alternating passes, their speed ratio the median over the pairs); angle errors are against the
simulator's truth (mav0/cam0/truth.csv).  The plain pipeline is what one would write first:
full frame blur -> Otsu -> open -> largest component -> moments.

    python benchmarks/vision.py [--seconds 2] [--keep DIR]

Prints a table and writes benchmarks/results/vision.json.
"""

from __future__ import annotations

import argparse
import atexit
import json
import math
import platform
import shutil
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
import pandas as pd

from weldsense.session.reader import load_session
from weldsense.sim import simulate
from weldsense.vision import TorchTracker


def plain_pipeline():
    """Full-frame blur -> Otsu -> open -> largest component -> moments; returns update(img) -> angle."""
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5))

    def update(img):
        g = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY) if img.ndim == 3 else img
        b = cv2.GaussianBlur(g, (3, 3), 1.5)
        _, m = cv2.threshold(b, 0, 255, cv2.THRESH_BINARY_INV + cv2.THRESH_OTSU)
        m = cv2.morphologyEx(m, cv2.MORPH_OPEN, k)
        n, lab, st, _ = cv2.connectedComponentsWithStats(m)
        if n < 2:
            return float("nan")
        i = 1 + int(np.argmax(st[1:, cv2.CC_STAT_AREA]))
        M = cv2.moments((lab == i).astype(np.uint8), True)
        th = 0.5 * math.atan2(2 * M["mu11"], M["mu20"] - M["mu02"])
        return th if math.sin(th) >= 0 else th + math.pi  # point down the image (toward the tip)

    return update


def timed(fn, frames, seconds):
    """Frames per second of fn over the frames, repeated for at least ``seconds``."""
    n, t0 = 0, time.perf_counter()
    while True:
        for f in frames:
            fn(f)
        n += len(frames)
        dt = time.perf_counter() - t0
        if dt >= seconds:
            return n / dt


def paired(fa, fb, frames, seconds):
    """Speed of two methods timed in alternating passes over the frames (a pass of fa, then
    one of fb, ...) for at least ``seconds`` each, so that a changing machine load hits both
    alike.  Returns (fps_a, fps_b, median of the per-pair speed ratios a/b)."""
    ta = tb = 0.0
    n = 0
    ratios = []
    while ta < seconds or tb < seconds:
        t0 = time.perf_counter()
        for f in frames:
            fa(f)
        t1 = time.perf_counter()
        for f in frames:
            fb(f)
        t2 = time.perf_counter()
        ta += t1 - t0
        tb += t2 - t1
        n += len(frames)
        ratios.append((t2 - t1) / (t1 - t0))
    return n / ta, n / tb, float(np.median(ratios))


def angle_errors(angles, truth):
    a = np.asarray(angles, float)
    d = np.degrees((a - truth + np.pi) % (2 * np.pi) - np.pi)
    return d


def rms(x):
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    return float(np.sqrt(np.mean(x**2))) if x.size else float("nan")


def _tip_rms(obs, tip_true, good):
    """Tip error (px) on good frames: all, those whose electrode end was seen (tip_quality 1),
    the tip-good ones (Observation.tip_is_good: tip_sigma_px <= 1 px) and how many of those
    are more than 3 px off, those placed from the arc's glare, and those placed on the rigid
    torch from the body's end with weld.yaml's stated distance (and what fraction of the good)."""
    err = np.array([np.hypot(*(o.tip_uv - tip_true[k])) if o is not None else np.nan for k, o in enumerate(obs)])
    tq = np.array([o.diagnostics.get("tip_quality", 0.0) if o is not None else 0.0 for o in obs])
    tg = np.array([o is not None and o.tip_is_good for o in obs])
    src = np.array([o.diagnostics.get("tip_source") if o is not None else "" for o in obs])
    gl, st = good & (src == "glare"), good & (src == "stated")
    return dict(tip_rms_good_px=rms(err[good]), tip_rms_seen_px=rms(err[good & (tq >= 1.0)]),
                tip_seen_frac=float(np.mean(tq[good] >= 1.0)) if good.any() else 0.0,
                tip_good_frac=float(np.mean(tg[good])) if good.any() else 0.0,
                tip_rms_tip_good_px=rms(err[tg]), tip_good_over_3px=int(np.sum(tg & (err > 3.0))),
                tip_rms_glare_px=rms(err[gl]), tip_rms_stated_px=rms(err[st]),
                tip_stated_frac=float(np.mean(st[good])) if good.any() else 0.0)


def run_tracker(session, mode, frames, stamps):
    tr = TorchTracker(session.camera, mode=mode, rig=session.rig)
    return [tr.update(f, t) for f, t in zip(frames, stamps, strict=True)]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=2.0, help="minimum timing per method (s)")
    ap.add_argument("--keep", help="simulate into this folder (kept) instead of a temporary one")
    args = ap.parse_args(argv)
    cv2.setNumThreads(1)
    base = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="ws-vision-bench-"))
    if not args.keep:
        atexit.register(shutil.rmtree, base, True)  # the simulated sessions go with the run
    sess, tips = {}, {}
    for name, scen, seed, dur in (("silhouette", "gtaw-side", 1, 6.0), ("marker", "gmaw-marker", 1, 5.0)):
        out = base / scen
        if not (out / "weld.yaml").exists():
            simulate(scen, seed=seed, out=out, duration_s=dur, force=True)
        s = load_session(out)
        frames = [img for _, img in s.frames()]
        truth = pd.read_csv(out / "mav0" / "cam0" / "truth.csv")
        sess[name] = (s, frames, list(s.frame_t), truth["axis_angle_rad"].to_numpy())
        tips[name] = truth[["tip_u", "tip_v"]].to_numpy()

    rows = []
    # silhouette tracker (ROI tracking, the session's frames over and over) and the plain
    # pipeline on the same frames, timed in alternating passes
    s, frames, stamps, truth = sess["silhouette"]
    obs = run_tracker(s, "silhouette", frames, stamps)
    tr = TorchTracker(s.camera, mode="silhouette", rig=s.rig)
    it = iter(range(10**12))
    plain = plain_pipeline()
    fps_sil, fps_plain, ratio = paired(lambda f: tr.update(f, next(it) / 30.0), plain, frames, args.seconds)
    good = np.array([o is not None and o.is_good for o in obs])
    ang = [o.angle_rad if o is not None else np.nan for o in obs]
    err = angle_errors(ang, truth)
    d = {k: [o.diagnostics.get(k, np.nan) if o is not None else np.nan for o in obs]
         for k in ("moments_angle_rad", "sweep_angle_rad", "edges_angle_rad")}
    rows.append(dict(method="silhouette tracker (ours)", fps=fps_sil, angle_rms_good_deg=rms(err[good]),
                     good_frac=float(good.mean()), moments_rms_good_deg=rms(angle_errors(d["moments_angle_rad"], truth)[good]),
                     sweep_rms_good_deg=rms(angle_errors(d["sweep_angle_rad"], truth)[good]),
                     edges_rms_good_deg=rms(angle_errors(d["edges_angle_rad"], truth)[good]),
                     bad_but_good=int(np.sum(good & (np.abs(err) > 5))),
                     **_tip_rms(obs, tips["silhouette"], good)))
    # plain pipeline on the same frames
    pa = [plain(f) for f in frames]
    perr = angle_errors(pa, truth)
    rows.append(dict(method="plain OpenCV pipeline", fps=fps_plain, angle_rms_all_deg=rms(perr),
                     angle_median_abs_deg=float(np.nanmedian(np.abs(perr)))))
    # marker mode
    s, frames, stamps, truth = sess["marker"]
    obs = run_tracker(s, "marker", frames, stamps)
    tr = TorchTracker(s.camera, mode="marker", rig=s.rig)
    fps_mk = timed(lambda f: tr.update(f, 0.0), frames, args.seconds)
    good = np.array([o is not None and o.is_good for o in obs])
    err = angle_errors([o.angle_rad if o is not None else np.nan for o in obs], truth)
    rows.append(dict(method="marker tracker (ours)", fps=fps_mk, angle_rms_good_deg=rms(err[good]),
                     good_frac=float(good.mean()), bad_but_good=int(np.sum(good & (np.abs(err) > 5)))))

    print(f"{'method':28s} {'fps':>8s}  angle error (deg)")
    for r in rows:
        extra = "  ".join(f"{k}={v:.3f}" if isinstance(v, float) else f"{k}={v}" for k, v in r.items()
                          if k not in ("method", "fps"))
        print(f"{r['method']:28s} {r['fps']:8.0f}  {extra}")
    print(f"silhouette / plain speed ratio: {ratio:.2f} (median over alternating passes; "
          f"ratio of the mean speeds {fps_sil / fps_plain:.2f})")
    res = dict(machine=dict(platform=platform.platform(), processor=platform.processor(), python=platform.python_version(),
                            opencv=cv2.__version__, threads=1),
               frames=dict(width=640, height=480), rows=rows, speed_ratio_silhouette_vs_plain=ratio,
               speed_ratio_of_mean_fps=fps_sil / fps_plain)
    out = Path(__file__).resolve().parent / "results" / "vision.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=2))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
