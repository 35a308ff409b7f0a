"""report.html: one self-contained file (PNG plots embedded as data URIs, inline CSS, no JS).

``write_report(out_dir)`` reads OUT/estimates.csv and OUT/summary.json (and
OUT/diagnostics.npz when the pipeline left one), completes the summary with
:func:`weldsense.report.summary.build_summary`, writes the completed summary.json
back and draws the report from that same dict — so report and summary agree.
Every number shown carries ``data-key="path.in.summary"`` for checking.
Optional columns and diagnostics may be missing; their sections say so.
"""

from __future__ import annotations

import base64
import datetime as _dt
import html as _html
import json
import os
from pathlib import Path

import numpy as np

from ..errors import SessionError
from ..weld.procedures import LABELS, QUANTITIES

CSS = """
@page { size: A4; margin: 14mm 13mm; }
* { box-sizing: border-box; }
body { font-family: "DejaVu Sans", Helvetica, Arial, sans-serif; color: #212121; margin: 0 auto;
       max-width: 190mm; padding: 8mm 4mm; font-size: 10.5pt; line-height: 1.35; }
h1 { font-size: 17pt; margin: 0 0 2mm 0; }
h2 { font-size: 12.5pt; margin: 6mm 0 2mm 0; border-bottom: 1.5px solid #0d47a1; padding-bottom: 1mm; }
.meta { color: #555; font-size: 9pt; }
.meta td { padding: 0 4mm 0 0; }
.scorebox { display: flex; align-items: center; gap: 6mm; margin: 4mm 0; padding: 3mm 4mm;
            border: 1.5px solid #0d47a1; border-radius: 2mm; }
.score { font-size: 34pt; font-weight: bold; color: #0d47a1; min-width: 32mm; text-align: center; }
.score small { font-size: 11pt; color: #555; }
table.data { border-collapse: collapse; width: 100%; font-size: 9.5pt; margin: 2mm 0; }
table.data th, table.data td { border-bottom: 0.6px solid #bdbdbd; padding: 1mm 1.5mm; text-align: right; }
table.data th:first-child, table.data td:first-child { text-align: left; }
table.data th { background: #eceff1; }
td.good { color: #2e7d32; font-weight: bold; } td.fair { color: #ef6c00; font-weight: bold; }
td.poor { color: #c62828; font-weight: bold; }
img { max-width: 100%; display: block; margin: 1mm auto; }
ul.findings li { margin: 0.8mm 0; }
.note { color: #757575; font-size: 9pt; font-style: italic; }
section { page-break-inside: auto; break-inside: auto; }
img, table.data, .scorebox, ul.findings { page-break-inside: avoid; break-inside: avoid; }
footer { margin-top: 6mm; color: #9e9e9e; font-size: 8pt; }
@media print { body { padding: 0; max-width: none; } h2 { page-break-after: avoid; } }
"""


def _esc(x) -> str:
    return _html.escape(str(x))


def _get(d, path):
    for k in path.split("."):
        if not isinstance(d, dict) or k not in d:
            return None
        d = d[k]
    return d


def num(summary, key, fmt="{:.1f}", scale=1.0, cls=None) -> str:
    """A number from the summary, with its key for checking; an en dash when missing."""
    v = _get(summary, key)
    if v is None or (isinstance(v, float) and not np.isfinite(v)):
        return f'<span class="num" data-key="{_esc(key)}">–</span>'
    if isinstance(v, bool):
        return f'<span class="num" data-key="{_esc(key)}">{"yes" if v else "no"}</span>'
    return f'<span class="num" data-key="{_esc(key)}" data-scale="{scale:g}">{fmt.format(float(v) * scale)}</span>'


def _img(png: bytes | None, alt: str) -> str:
    if not png:
        return f'<p class="note">({_esc(alt)}: no data)</p>'
    return f'<img alt="{_esc(alt)}" src="data:image/png;base64,{base64.b64encode(png).decode()}">'


def _grade(pct):
    if pct is None:
        return ""
    return "good" if pct >= 85 else ("fair" if pct >= 60 else "poor")


def _load_diagnostics(out: Path):
    """(t_s, gyro bias (N,3) rad/s) from OUT/diagnostics.npz or bias columns, or (None, None)."""
    p = out / "diagnostics.npz"
    if p.is_file():
        try:
            with np.load(p, allow_pickle=False) as z:
                keys = list(z.keys())
                bkey = next(
                    (
                        k
                        for k in keys
                        if "bias" in k and "acc" not in k and z[k].ndim == 2 and z[k].shape[1] == 3
                    ),
                    None,
                )
                if bkey is not None:
                    b = z[bkey]
                    for tk in ("t", "t_s", "bias_t", "t_bias"):
                        if tk in keys and len(z[tk]) == len(b):
                            return np.asarray(z[tk], float), b
                    for tk in ("t_ns",):
                        if tk in keys and len(z[tk]) == len(b):
                            tn = np.asarray(z[tk], np.int64)
                            return (tn - tn[0]) * 1e-9, b
        except (OSError, ValueError):
            pass
    return None, None


def _bias_from_columns(df, t):
    for pre in ("gyro_bias_", "b_w_", "b_g_", "bg_"):
        cols = [c for c in df.columns if c.startswith(pre)]
        if len(cols) >= 3:
            cols = sorted(cols)[:3]
            b = df[cols].to_numpy(float)
            scale = (
                np.deg2rad(1 / 3600.0)
                if cols[0].endswith("deg_h")
                else (np.deg2rad(1.0) if cols[0].endswith("deg_s") else 1.0)
            )
            return t, b * scale
    return None, None


def _fmt_bias(b):
    if b is None:
        return None
    if isinstance(b, dict):
        for k in ("rad_s", "value", "mean", "final"):
            if k in b:
                return _fmt_bias(b[k])
        vals = [b.get(k) for k in ("x", "y", "z")]
        return vals if all(v is not None for v in vals) else None
    try:
        a = np.asarray(b, float).ravel()
    except (TypeError, ValueError):
        return None
    return a.tolist() if a.size == 3 else None


def render(summary: dict, df, diag=(None, None)) -> str:
    """The HTML text of the report for a completed summary and its estimates."""
    from ..weld.arc import arc_on, times_s
    from . import plots
    from .summary import resolve_procedure

    s = summary
    proc = resolve_procedure(None, s)
    t = times_s(df) if len(df) else np.zeros(0)
    mask = arc_on(df, proc) if len(df) else np.zeros(0, bool)
    P = []
    w = P.append
    title = "weldsense pass report"
    w(f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>{title}</title>")
    w(f"<style>{CSS}</style></head><body>")
    w(f"<h1>{title}</h1>")
    pr = s.get("procedure") or {}
    meta = [
        ("Welder", s.get("welder") or "–"),
        (
            "Procedure",
            f"{pr.get('name', '–')} ({pr.get('process', '')}) — {pr.get('description', '')}",
        ),
        ("Date", s.get("date") or s.get("generated") or "–"),
        ("Session", s.get("session") or "–"),
    ]
    w(
        "<table class='meta'>"
        + "".join(f"<tr><td>{_esc(a)}</td><td>{_esc(b)}</td></tr>" for a, b in meta)
        + "</table>"
    )

    # -- score
    w("<section><div class='scorebox'>")
    w(f"<div class='score'>{num(s, 'score', '{:.0f}')}<small> / 100</small></div>")
    w(f"<div><b>Overall score.</b> {_esc(s.get('score_formula', ''))}<br>")
    w(
        f"Pass length {num(s, 'duration_s')} s, of which welding (arc on) {num(s, 'arc_on_s')} s "
        f"({num(s, 'arc_on_pct', '{:.0f}')} %). Feedback given {num(s, 'feedback.n_events', '{:.0f}')} times."
    )
    how = s.get("arc_on_method")
    if how and how not in ("detected", "column"):
        w(f"<br><span class='note'>Arc-on time: {_esc(how)} — every sample was scored.</span>")
    w("</div>")
    w("</div></section>")

    # -- quantities
    w("<section><h2>Torch quantities against the procedure</h2>")
    w(
        "<table class='data'><tr><th>Quantity</th><th>Target</th><th>Band</th><th>Mean</th><th>Std</th>"
        "<th>% in tolerance</th><th>Longest excursion [s]</th></tr>"
    )
    for q, st in ((s.get("scoring") or {}).get("quantities") or {}).items():
        u = st.get("unit", "")
        k = f"scoring.quantities.{q}"
        w(
            f"<tr><td>{_esc(LABELS.get(q, q))} [{_esc(u)}]</td><td>{num(s, k + '.target', '{:g}')}</td>"
            f"<td>{num(s, k + '.low', '{:g}')} … {num(s, k + '.high', '{:g}')}</td>"
            f"<td>{num(s, k + '.mean', '{:.2f}')}</td><td>{num(s, k + '.std', '{:.2f}')}</td>"
            f"<td class='{_grade(st.get('pct_in_tolerance'))}'>{num(s, k + '.pct_in_tolerance')}</td>"
            f"<td>{num(s, k + '.longest_excursion_s', '{:.2f}')}</td></tr>"
        )
    w("</table>")
    w(
        "<p class='note'>Blue: arc on; grey background: arc off; green band: tolerance, dashed: target; "
        "red: out of band; orange dotted: a sudden change found in the welder's behaviour.</p>"
    )
    w(_img(plots.quantities_figure(t, df, s, mask) if len(df) else None, "quantities over time"))
    w("</section>")

    # -- behaviour
    beh = s.get("behaviour") or {}
    w("<section><h2>Welder behaviour</h2><ul class='findings'>")
    for f in beh.get("findings") or ["No behaviour analysis available."]:
        w(f"<li>{_esc(f)}</li>")
    w("</ul>")
    w(
        "<table class='data'><tr><th>Quantity</th><th>Drift [/min]</th><th>Offset from target</th>"
        "<th>Sudden changes</th><th>Correction τ [s]</th><th>Return-to-target τ, AR(1) [s]</th></tr>"
    )
    for q, d in (beh.get("quantities") or {}).items():
        k = f"behaviour.quantities.{q}"
        w(
            f"<tr><td>{_esc(LABELS.get(q, q))} [{_esc(d.get('unit', ''))}]</td><td>{num(s, k + '.drift_per_min', '{:+.2f}')}</td>"
            f"<td>{num(s, k + '.offset', '{:+.2f}')}</td><td>{num(s, k + '.n_shifts', '{:.0f}')}</td>"
            f"<td>{num(s, k + '.correction_tau_s', '{:.2f}')}</td><td>{num(s, k + '.ar1_tau_s', '{:.2f}')}</td></tr>"
        )
    w("</table>")
    w(
        f"<p>Weave: {num(s, 'weave.detected')}; frequency {num(s, 'weave.frequency_hz', '{:.2f}')} Hz, "
        f"amplitude {num(s, 'weave.amplitude_mm', '{:.2f}')} mm. "
        f"Tremor (6–12 Hz) amplitude {num(s, 'behaviour.tremor.amplitude_deg', '{:.2f}')}° at "
        f"{num(s, 'behaviour.tremor.frequency_hz', '{:.1f}')} Hz.</p>"
    )
    if "aim_mm" in df.columns and len(df):
        w(
            _img(
                plots.weave_figure(t, df["aim_mm"].to_numpy(float), mask, s.get("weave")),
                "weave spectrum",
            )
        )
    w("</section>")

    # -- feedback
    fb = s.get("feedback") or {}
    w("<section><h2>Feedback given to the welder</h2>")
    counts = fb.get("counts") or {}
    if counts:
        w("<table class='data'><tr><th>Advice</th><th>Times</th></tr>")
        for msg in counts:
            w(f"<tr><td>{_esc(msg)}</td><td>{num(s, 'feedback.counts.' + msg, '{:.0f}')}</td></tr>")
        w("</table>")
        first = [e for e in fb.get("events", []) if e.get("kind") == "correct"][:12]
        w(
            "<p class='note'>First events: "
            + "; ".join(f"{e['t']:.1f} s {_esc(e['message'])}" for e in first)
            + "</p>"
        )
    else:
        w(
            "<p>No corrections were needed: every quantity stayed within its band (with hysteresis).</p>"
        )
    w("</section>")

    # -- sensors and estimator
    w(
        "<section><h2>Sensors and estimator</h2><table class='data'><tr><th>Item</th><th>Value</th></tr>"
    )
    w(f"<tr><td>Vision used [% of time]</td><td>{num(s, 'sensor_use_pct.vision_pct')}</td></tr>")
    w(f"<tr><td>IMU used [% of time]</td><td>{num(s, 'sensor_use_pct.imu_pct')}</td></tr>")
    for k, v in (s.get("sensor_health") or {}).items():
        if (
            isinstance(v, int | float)
            and not isinstance(v, bool)
            and k not in ("vision_pct", "imu_pct")
        ):
            w(
                f"<tr><td>Sensor health: {_esc(k.replace('_', ' '))}</td><td>{num(s, 'sensor_health.' + k, '{:.1f}')}</td></tr>"
            )
    vq = s.get("vision_quality") or {}
    if vq.get("frames"):
        flags = ", ".join(f"{_esc(k.replace('_', ' '))} {v:.0f} %" for k, v in (vq.get("flagged_pct") or {}).items())
        w(f"<tr><td>Camera frames good</td><td>{num(s, 'vision_quality.good_pct', '{:.0f}')} % of {int(vq['frames'])} frames"
          f"{' (flagged: ' + flags + ')' if flags else ''}</td></tr>")
        if vq.get("warning"):
            w(f"<tr><td>Vision warning</td><td>{_esc(vq['warning'])}</td></tr>")
        if s.get("marker_undecided_frames"):  # camera only: poses its corners did not tell from their mirror image
            w(f"<tr><td>Marker poses left out</td><td>{int(s['marker_undecided_frames'])} good frames: the corners "
              "do not tell the pose from its mirror image (a small or far marker)</td></tr>")
    cv = s.get("camera_view") or {}
    if isinstance(cv.get("distance_mm"), int | float):
        # how the camera sees the seam, and what a tip off the side plane costs (vision.plane.ViewGeometry)
        w(f"<tr><td>Camera view of the seam</td><td>{num(s, 'camera_view.distance_mm', '{:.0f}')} mm away, "
          f"{num(s, 'camera_view.px_per_mm', '{:.2f}')} px/mm, looking down {num(s, 'camera_view.look_down_deg', '{:.1f}')}°, "
          f"yawed {num(s, 'camera_view.yaw_deg', '{:+.1f}')}° from square"
          + (f"; a tip 1 mm off the side plane reads {num(s, 'camera_view.travel_mm_per_mm_off_plane', '{:.2f}')} mm "
             f"along the seam and {num(s, 'camera_view.height_mm_per_mm_off_plane', '{:.2f}')} mm in height"
             if s.get("vision_mode") == "silhouette" else "") + "</td></tr>")
        if cv.get("advice"):
            w(f"<tr><td>Camera advice</td><td>{_esc(cv['advice'])}</td></tr>")
    how = s.get("time_offset_method")  # says "uncertain" / "ambiguous" where it is not confident
    how = f" ({_esc(how)})" if how else ""
    w(
        f"<tr><td>Camera–IMU time offset [ms]</td><td>{num(s, 'time_offset_s', '{:.1f}', 1000.0)}{how}</td></tr>"
    )
    gb = _fmt_bias(
        s.get("gyro_bias_rad_s") if s.get("gyro_bias_rad_s") is not None else s.get("gyro_bias")
    )
    if gb is not None:
        gbh = [float(np.rad2deg(v) * 3600.0) for v in gb]
        w(
            f"<tr><td>Gyro bias [deg/h] (x, y, z)</td><td>{', '.join(f'{v:+.1f}' for v in gbh)}</td></tr>"
        )
    else:
        w("<tr><td>Gyro bias</td><td>–</td></tr>")
    ic = s.get("imu_calibration")
    if isinstance(ic, dict) and ic.get("applied"):
        what = ", ".join(x for x in (
            f"{int(ic['positions'])} orientations" if isinstance(ic.get("positions"), int | float) else "",
            f"model {_esc(str(ic['model']))}" if ic.get("model") else "",
            f"residual {1000.0 * ic['residual_rms_m_s2']:.2f} mm/s²" if isinstance(ic.get("residual_rms_m_s2"), int | float) else "",
        ) if x)
        w(f"<tr><td>IMU calibration</td><td>applied{' (' + what + ')' if what else ''}</td></tr>")
    elif isinstance(ic, dict):
        w("<tr><td>IMU calibration</td><td>none</td></tr>")
        if s.get("vision_mode") == "silhouette":
            # a side camera does not see the torch lean toward it: the work angle rests on gravity
            w("<tr><td>Work angle note</td><td>Seen from the side, the work angle rests on the accelerometer's "
              "tilt, and its bias, scale and misalignment go into it (0.1–0.5° for a typical MEMS unit). "
              "Record the IMU held still in 12 or more orientations, run <code>weldsense calibrate-imu</code> "
              "on it and process with <code>--imu-calib</code>.</td></tr>")
    rt = s.get("rigid_tip")
    if isinstance(rt, dict) and (rt.get("offline_distance_from") or rt.get("stated_distance_mm") is not None):
        # the distance the tip was carried with under the arc's glare (body end -> tip), and from what
        src = {"electrode": "learned from the frames that saw the electrode",
               "stated": "stated in weld.yaml", "electrode and stated": "sightings and weld.yaml combined",
               "placements": "the tracker's placements only (the electrode was never seen)"}.get(
            rt.get("offline_distance_from"), "")
        w(f"<tr><td>Torch body end to tip [mm]</td><td>{num(s, 'rigid_tip.offline_distance_mm', '{:.2f}')}"
          f"{' (' + _esc(src) + ')' if src else ''}</td></tr>")
        if rt.get("offline_distance_from") == "placements":
            w("<tr><td>Tip warning</td><td>The electrode was never seen: the tip height (CTWD) keeps the error of "
              "the tracker's placements under the arc. State torch.body_end_to_tip_m in weld.yaml (measured on "
              "the torch, or from a pass that saw it).</td></tr>")
        elif rt.get("stated_distance_used") is False:
            w(f"<tr><td>Tip warning</td><td>weld.yaml's torch.body_end_to_tip_m "
              f"({num(s, 'rigid_tip.stated_distance_mm', '{:.1f}')} mm) disagrees with what the camera saw: not used."
              f"</td></tr>")
    mnt = s.get("mounting")
    if isinstance(mnt, dict):
        for k, v in mnt.items():
            if isinstance(v, int | float) and not isinstance(v, bool):
                w(
                    f"<tr><td>Mounting: {_esc(k.replace('_', ' '))}</td><td>{num(s, 'mounting.' + k, '{:.3g}')}</td></tr>"
                )
        chk = mnt.get("check")
        if isinstance(chk, dict) and chk.get("estimated"):
            # the given T_BS against the mounting the pass's motion gives (pipeline.check_mounting)
            full = chk.get("rotation_disagreement_deg") is not None
            key = "rotation_disagreement_deg" if full else "axis_disagreement_deg"
            what = "rotation" if full else "torch axis"
            w(f"<tr><td>Mounting check ({what}) [deg]</td><td>{num(s, 'mounting.check.' + key, '{:.1f}')} off the "
              f"motion's estimate{'' if chk.get('agrees') else ' — check T_BS' + (' and the marker T_TM' if full else '')}</td></tr>")
        elif isinstance(chk, dict) and chk.get("error"):
            w(f"<tr><td>Mounting check</td><td>could not fit the motion: {_esc(str(chk['error']))}</td></tr>")
    w("</table>")
    w(_img(plots.health_figure(t, df) if len(df) else None, "sensor health timeline"))
    tb, bb = diag
    if tb is None:
        tb, bb = _bias_from_columns(df, t)
    if tb is not None:
        w(_img(plots.bias_figure(tb, bb), "gyro bias over time"))
    w("</section>")

    # -- history
    h = s.get("history")
    w("<section><h2>Compared with previous passes</h2>")
    if h and h.get("n_previous"):
        w(
            f"<p>{num(s, 'history.n_previous', '{:.0f}')} previous pass(es) of this welder on this procedure; "
            f"their mean score {num(s, 'history.previous_mean_score')}, best {num(s, 'history.best_previous_score')}; "
            f"change from the last pass {num(s, 'history.change_from_last', '{:+.1f}')}; "
            f"trend {num(s, 'history.trend_per_pass', '{:+.2f}')} points per pass.</p>"
        )
        prev = h.get("previous") or []
        w(
            _img(
                plots.history_figure([r.get("score") for r in prev], s.get("score")),
                "score history",
            )
        )
        w(
            "<table class='data'><tr><th>Date</th><th>Score</th>"
            + "".join(f"<th>{_esc(LABELS[q].split(' (')[0])} %</th>" for q in QUANTITIES)
            + "</tr>"
        )
        for r in prev[-8:]:
            cells = "".join(
                f"<td>{'–' if r.get(q + '_pct') is None else format(r[q + '_pct'], '.0f')}</td>"
                for q in QUANTITIES
            )
            sc = "–" if r.get("score") is None else format(r["score"], ".0f")
            w(
                f"<tr><td style='white-space:nowrap'>{_esc(str(r.get('date', ''))[:16].replace('T', ' '))}</td><td>{sc}</td>{cells}</tr>"
            )
        w("</table>")
    else:
        w("<p class='note'>No previous passes of this welder in the history.</p>")
    w("</section>")
    from .. import __version__

    w(
        f"<footer>weldsense {__version__} — generated {_dt.datetime.now(_dt.UTC).isoformat(timespec='seconds')}; "
        f"procedure sources: {_esc('; '.join(_sources(proc)))}</footer>"
    )
    w("</body></html>")
    return "\n".join(P)


def _sources(proc):
    return list(getattr(proc, "sources", ()) or ())


def _atomic_write(path: Path, text: str):
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def write_report(out_dir, procedure=None, history=None, update_summary: bool = True) -> Path:
    """(Re)build OUT/report.html from OUT/estimates.csv and OUT/summary.json; returns its path.

    ``history``: a History, a db path, False (no comparison) or None (the default
    database, if it exists).  ``update_summary`` writes the completed summary.json.
    """
    import pandas as pd

    from .history import default_history_path
    from .summary import build_summary

    out = Path(out_dir)
    est = out / "estimates.csv"
    if not est.is_file():
        raise SessionError(
            f"{est}: missing (expected the estimates.csv written by 'weldsense process')"
        )
    try:
        df = pd.read_csv(est)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise SessionError(f"{est}: not a readable CSV ({exc})") from None
    if "t_ns" not in df.columns:
        raise SessionError(
            f"{est}: no 't_ns' column (header: {', '.join(map(str, df.columns[:6]))} ...)"
        )
    base = {}
    sj = out / "summary.json"
    if sj.is_file():
        try:
            base = json.loads(sj.read_text(encoding="utf-8"))
        except json.JSONDecodeError as exc:
            raise SessionError(f"{sj}: not valid JSON (line {exc.lineno}: {exc.msg})") from None
    base.pop("history", None)
    if history is None:
        history = default_history_path()
    elif history is False:
        history = None
    s = build_summary(df, base, procedure, history=history, out_dir=out)
    if update_summary:
        _atomic_write(sj, json.dumps(s, indent=2, allow_nan=False))
    page = render(s, df, _load_diagnostics(out))
    rp = out / "report.html"
    _atomic_write(rp, page)
    return rp
