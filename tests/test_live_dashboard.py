"""End to end: ``weldsense live --source sim`` driven in headless Chromium.

The simulated welder's push angle drifts up by 1 deg/s (fatigue): in its band for the
first 9 s of the stream, red from 15 s.  The page is watched for at least 10 s and
until the gauge has been red for 2 s: the travel angle gauge must go from green to
red with a "decrease" arrow ("less push"); the other gauges must keep updating.
(The browser is started before the live process, and the 9 s leave a slow machine time
to load the page; at 3.5 deg/s the band was left 5 s into the stream, before one
machine's page had read it.)  At the end
the pass is stopped from the page, the report link must appear and serve the
report, and the recorded session must reprocess offline to the estimates shown.
"""

from __future__ import annotations

import json
import os
import shutil
import time
import urllib.request
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from weldsense.live.launcher import LiveProcess
from weldsense.live.offline import reprocess
from weldsense.session.reader import load_session
from weldsense.weld.procedures import load_procedure

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--no-first-run"]
SPEC = "sim:gtaw-side?seed=3&duration_s=24&drift_travel_deg_s=1.0&habit_travel_deg=0&exact=1"
Q = ("travel_angle", "work_angle", "travel_speed", "ctwd")
# live rows are causal (a frame arrives ~50 ms after capture; the time offset is learnt on the
# way), the batch rows are not: they agree to this median difference, not sample for sample
BATCH_MEDIAN_DEG = 1.0

READ_PAGE = """() => {
  const out = {};
  for (const q of QUANTITIES) {
    const el = document.getElementById('g-' + q);
    out[q] = {state: el.dataset.state, arrow: el.dataset.arrow, text: el.querySelector('.num').textContent,
              advice: el.querySelector('.text').textContent};
  }
  const m = window.weldsense.shown();  // the message the gauges were drawn from
  out.seq = m ? m.seq : null;
  out.values = m ? Object.fromEntries(Object.entries(m.quantities).map(([k, v]) => [k, v.value])) : {};
  out.latency = document.getElementById('latency').textContent;
  out.health = Array.from(document.querySelectorAll('#health .light')).map(e => e.dataset.state);
  out.lights = Array.from(document.querySelectorAll('#health .light')).map(e => [e.textContent, e.title]);
  return out;
}""".replace("QUANTITIES", json.dumps(list(Q)))


def _wrap_deg(d):
    return (np.asarray(d) + 180.0) % 360.0 - 180.0


@pytest.mark.slow
def test_dashboard_shows_a_live_simulated_pass(tmp_path):
    from playwright.sync_api import sync_playwright

    rec = tmp_path / "rec"
    env = {"WELDSENSE_HISTORY": str(tmp_path / "history.db")}
    band = load_procedure("gtaw-flat-butt").bands["travel_angle"]
    with sync_playwright() as p:
        # the browser first: on a busy machine it takes seconds to start, which the live pass
        # (streamed from when the process is up) would not wait for
        browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        page = browser.new_page(viewport={"width": 1600, "height": 1000}, bypass_csp=True)
        errors = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        with LiveProcess(["--source", SPEC, "--record", str(rec), "--welder", "Ada"], env=env, timeout=240) as lp:
            page.goto(lp.url)
            page.wait_for_function("window.weldsense && window.weldsense.latest() !== null", timeout=30000)
            page.click("#sound")  # the audio cue needs a click, as in any browser
            assert page.get_attribute("#sound", "aria-pressed") == "true"
            samples = []
            shot = None
            # read for 10 s (the screenshot's time aside: seconds on a busy machine), at least 60
            # times (a busy machine's page answers in a few tenths of a second) and on until the
            # gauge has been red for 2 s; give up at 60 s, the pass being over by then
            t_start = time.monotonic()
            t_min, t_out = t_start + 10.0, None
            while time.monotonic() < t_start + 60.0:
                s = page.evaluate(READ_PAGE)
                samples.append(s)
                if shot is None and s["travel_angle"]["state"] == "out":
                    t_shot = time.monotonic()
                    time.sleep(0.3)
                    shot = tmp_path / "dashboard.png"
                    page.screenshot(path=str(shot))
                    if os.environ.get("WELDSENSE_DOCS_SCREENSHOT"):
                        shutil.copy(shot, os.environ["WELDSENSE_DOCS_SCREENSHOT"])
                    t_min += time.monotonic() - t_shot
                    t_out = time.monotonic()
                if t_out is not None and time.monotonic() >= max(t_min, t_out + 2.0) and len(samples) >= 60:
                    break
                time.sleep(0.1)
            assert not errors, errors

            # the gauges update: many distinct estimates and displayed values
            seqs = [s["seq"] for s in samples]
            assert len(set(seqs)) > 50 and seqs == sorted(seqs)
            for q in ("travel_angle", "work_angle"):
                assert len({s[q]["text"] for s in samples}) >= 5, q
            # the drift takes the travel angle out of its band: red, with the "decrease" arrow
            ta = [s["travel_angle"] for s in samples]
            first = next(x["state"] for x in ta if x["state"] != "none")
            assert first in ("in", "near") and any(x["state"] == "in" for x in ta)
            assert any(x["state"] == "out" for x in ta), [(s["seq"], s["values"].get("travel_angle")) for s in samples]
            assert shot is not None and shot.stat().st_size > 10_000
            for s in samples:
                v = s["values"].get("travel_angle")
                st = s["travel_angle"]
                if v is None:
                    continue
                if st["state"] == "out":
                    # red means beyond the band by more than the near margin, arrow pointing back into it
                    assert v > band.high or v < band.low
                    assert st["arrow"] == ("down" if v > band.high else "up")
                    assert st["advice"] == ("LESS PUSH" if v > band.high else "MORE PUSH ANGLE")
                if st["state"] == "in":
                    assert band.low <= v <= band.high and st["arrow"] == "none"
            assert any(s["travel_angle"]["arrow"] == "down" for s in samples)
            assert page.evaluate("window.weldsense.beeps()") >= 1  # a tone when it left the band
            # sensor health lights and the latency corner
            assert "ok" in samples[-1]["health"]
            # and how the simulated camera sees the seam (square to it within 3°: no advice)
            view = [title for text, title in samples[-1]["lights"] if text.startswith("camera view")]
            assert len(view) == 1 and view[0].startswith("view of the seam at x") and "; the camera" not in view[0], view
            assert ("camera view: ok", view[0]) in [tuple(x) for x in samples[-1]["lights"]]
            lat = [float(s["latency"].split()[1]) for s in samples if s["latency"].startswith("latency")]
            assert lat and np.all(np.isfinite(lat)) and np.median(lat) > 0

            # stop the pass from the page: it is processed and the report link appears
            page.click("#stop")
            t0 = time.monotonic()
            while time.monotonic() - t0 < 300:
                req = urllib.request.Request(lp.base + "/api/stats", headers={"X-Weldsense-Token": lp.token})
                p0 = json.loads(urllib.request.urlopen(req, timeout=10).read())["passes"][0]
                if p0["state"] not in ("recording", "processing"):
                    break
                time.sleep(0.5)
            assert p0["state"] == "done", p0
            page.wait_for_selector("#report:not([hidden])", timeout=10000)
            href = page.get_attribute("#report", "href")
            resp = page.request.get(lp.base + href)
            assert resp.status == 200 and b"<html" in resp.body().lower()
            browser.close()

    (pass_dir,) = list(rec.iterdir())
    s = load_session(pass_dir)
    assert s.rig.welder == "Ada" and s.n_frames > 200
    live = pd.read_csv(pass_dir / "live_estimates.csv")
    # the recording is complete: reprocessed offline through the same per-sample path it gives
    # what the dashboard showed, sample for sample
    again = reprocess(s)
    m = live.merge(again, on="t_ns", suffixes=("_live", "_offline"))
    assert len(m) == len(live) == len(again)
    for col in ("travel_angle_deg", "work_angle_deg"):
        d = np.abs(_wrap_deg(m[col + "_live"] - m[col + "_offline"]))
        assert np.nanmax(d) <= 0.1, f"{col}: live and reprocessed differ by up to {np.nanmax(d):.3f} deg"
    # and the batch estimate (weldsense process, in report/) agrees with what was shown
    batch = pd.read_csv(pass_dir / "report" / "estimates.csv")
    m = live.merge(batch, on="t_ns", suffixes=("_live", "_batch"))
    assert len(m) >= 0.95 * len(batch)
    gaps = {}
    for col in ("travel_angle_deg", "work_angle_deg"):
        d = np.abs(_wrap_deg(m[col + "_live"] - m[col + "_batch"]))
        gaps[col] = (float(np.nanmedian(d)), float(np.nanpercentile(d, 99)), float(np.nanmax(d)))
    print("live vs batch (median, p99, max) deg:", gaps)
    assert all(g[0] <= BATCH_MEDIAN_DEG for g in gaps.values()), gaps
    assert Path(pass_dir / "report" / "report.html").is_file()
