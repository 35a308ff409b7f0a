"""Sample-to-screen latency of the live dashboard with a 200 Hz IMU and a 30 fps camera (sim).

Starts ``weldsense live --source sim?imu_rate_hz=200&camera_fps=30``, opens the page in
headless Chromium, lets it run, then reads the latency the page reported back over the
socket (``GET /api/stats``): the time from a sample's arrival at the host to the
animation frame that drew it.  Prints a table, writes benchmarks/results/live_latency.json.

    .venv/bin/python benchmarks/live_latency.py [--seconds 15] [--scenario gtaw-side]

Needs Chromium (Debian: ``apt-get install -y chromium``) and Python playwright.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
import urllib.request
from pathlib import Path

from weldsense.live.launcher import LiveProcess

CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--no-first-run"]


def chromium_path() -> str:
    for p in (os.environ.get("WELDSENSE_CHROMIUM"), "/usr/bin/chromium", "/usr/bin/chromium-browser"):
        if p and Path(p).exists():
            return p
    raise SystemExit("chromium not found (apt-get install -y chromium, or set WELDSENSE_CHROMIUM)")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=15.0, help="how long the page watches (s)")
    ap.add_argument("--scenario", default="", help="sim scenario (default: the simulator's default)")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "live_latency.json"))
    args = ap.parse_args(argv)

    from playwright.sync_api import sync_playwright

    dur = args.seconds + 8.0
    spec = f"sim:{args.scenario}?imu_rate_hz=200&camera_fps=30&duration_s={dur:g}"
    with tempfile.TemporaryDirectory() as tmp:
        env = {"WELDSENSE_HISTORY": str(Path(tmp) / "history.db")}
        with LiveProcess(["--source", spec, "--record", str(Path(tmp) / "rec"), "--no-process"], env=env) as lp:
            token = lp.token
            with sync_playwright() as p:
                browser = p.chromium.launch(executable_path=chromium_path(), args=CHROMIUM_ARGS)
                page = browser.new_page(viewport={"width": 1600, "height": 1000}, bypass_csp=True)
                page.goto(lp.url)
                page.wait_for_function("document.querySelector('#latency').textContent.includes('latency')",
                                       timeout=60000)
                time.sleep(args.seconds)
                req = urllib.request.Request(lp.base + "/api/stats", headers={"X-Weldsense-Token": token})
                stats = json.loads(urllib.request.urlopen(req, timeout=10).read())
                shown = page.text_content("#latency")
                browser.close()
    src = stats["sources"][0]
    result = {
        "benchmark": "live_latency",
        "source": spec,
        "seconds": args.seconds,
        "latency_median_ms": stats.get("latency_median_ms"),
        "latency_p95_ms": stats.get("latency_p95_ms"),
        "latency_samples": stats.get("latency_n"),
        "estimator_median_ms": stats.get("process_median_ms"),
        "estimator_p95_ms": stats.get("process_p95_ms"),
        "imu_samples": stats.get("n_imu"),
        "frames": stats.get("n_frames"),
        "frames_skipped": stats.get("skipped_frames"),
        "source_rate_hz": src.get("rate_hz"),
        "page_shows": shown,
        "machine": f"{platform.machine()} {os.cpu_count()} cores, {platform.python_implementation()} {platform.python_version()}",
        "target_ms": 50.0,
    }
    rows = [("median sample-to-screen latency (ms)", result["latency_median_ms"]),
            ("95th percentile (ms)", result["latency_p95_ms"]),
            ("samples reported by the page", result["latency_samples"]),
            ("estimator per event, median (ms)", result["estimator_median_ms"]),
            ("estimator per event, p95 (ms)", result["estimator_p95_ms"]),
            ("IMU samples / frames processed", f"{result['imu_samples']} / {result['frames']}"),
            ("frames recorded but not tracked (behind)", result["frames_skipped"])]
    print(f"live latency, {spec}, {args.seconds:g} s, {result['machine']}")
    for name, v in rows:
        print(f"  {name:<40} {v if not isinstance(v, float) else f'{v:.1f}'}")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=2))
    ok = result["latency_median_ms"] is not None and result["latency_median_ms"] < 50.0
    print("target median < 50 ms:", "met" if ok else "NOT met")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
