"""Figures of the report, drawn with matplotlib's Agg backend and returned as PNG bytes."""

from __future__ import annotations

import io

import numpy as np

from ..weld.arc import runs
from ..weld.procedures import LABELS, QUANTITIES

_W = 7.2  # inches: fits A4 portrait with 15 mm margins


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def to_png(fig, dpi=110) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, bbox_inches="tight")
    _plt().close(fig)
    return buf.getvalue()


def _shade_mask(ax, t, mask, color, alpha, label=None):
    for k, (a, b) in enumerate(runs(mask)):
        ax.axvspan(
            t[a],
            t[min(b, len(t) - 1)],
            color=color,
            alpha=alpha,
            lw=0,
            label=label if k == 0 else None,
        )


def quantities_figure(t, df, summary, arc_mask) -> bytes | None:
    """One panel per scored quantity: the value, its tolerance band, target, arc-on time, shifts."""
    plt = _plt()
    qs = [q for q in summary["procedure"]["bands"] if QUANTITIES[q][0] in df.columns
          and np.isfinite(df[QUANTITIES[q][0]].to_numpy(float)).any()]  # fmt: skip
    if not qs:
        return None
    fig, axes = plt.subplots(
        len(qs), 1, figsize=(_W, 1.3 * len(qs) + 0.4), sharex=True, squeeze=False
    )
    shifts = (summary.get("behaviour") or {}).get("shifts") or []
    for ax, q in zip(axes[:, 0], qs, strict=True):
        b = summary["procedure"]["bands"][q]
        x = df[QUANTITIES[q][0]].to_numpy(float)
        ax.axhspan(b["low"], b["high"], color="#2e7d32", alpha=0.15, lw=0)
        ax.axhline(b["target"], color="#2e7d32", lw=0.8, ls="--")
        _shade_mask(ax, t, ~arc_mask, "#9e9e9e", 0.18)
        xm = np.where(arc_mask, x, np.nan)
        ax.plot(t, x, color="#b0b0b0", lw=0.6)
        ax.plot(t, xm, color="#0d47a1", lw=0.8)
        out = arc_mask & ((x < b["low"]) | (x > b["high"]))
        ax.plot(t, np.where(out, x, np.nan), color="#c62828", lw=0.9)
        for e in shifts:
            if e.get("quantity") == q:
                ax.axvline(e["t"], color="#ef6c00", lw=0.8, ls=":")
        # y range: the band plus the arc-on data, robustly
        v = xm[np.isfinite(xm)]
        lo, hi = b["low"], b["high"]
        if v.size:
            lo, hi = min(lo, np.percentile(v, 0.5)), max(hi, np.percentile(v, 99.5))
        pad = 0.15 * (hi - lo)
        ax.set_ylim(lo - pad, hi + pad)
        ax.set_ylabel(f"{LABELS[q].split(' (')[0]}\n[{b['unit']}]", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.25, lw=0.5)
    axes[-1, 0].set_xlabel("time [s]", fontsize=8)
    fig.tight_layout(h_pad=0.4)
    return to_png(fig)


def health_figure(t, df) -> bytes | None:
    """Timeline of vision_ok / imu_ok: green where the sensor was used, red where not."""
    keys = [k for k in ("vision_ok", "imu_ok") if k in df.columns]
    if not keys or len(t) < 2:
        return None
    plt = _plt()
    fig, ax = plt.subplots(figsize=(_W, 0.45 * len(keys) + 0.6))
    for i, k in enumerate(keys):
        v = df[k]
        if v.dtype == object:
            v = v.astype(str).str.lower().isin(["1", "true", "yes"])
        v = np.asarray(v.fillna(False), bool)
        for a, b in runs(v):
            ax.broken_barh([(t[a], t[min(b, len(t) - 1)] - t[a])], (i - 0.35, 0.7), color="#43a047")
        for a, b in runs(~v):
            ax.broken_barh(
                [(t[a], max(t[min(b, len(t) - 1)] - t[a], t[1] - t[0]))],
                (i - 0.35, 0.7),
                color="#e53935",
            )
    ax.set_yticks(range(len(keys)), [k.replace("_ok", "") for k in keys], fontsize=8)
    ax.set_xlim(t[0], t[-1])
    ax.set_xlabel("time [s]  (green: used, red: not used)", fontsize=8)
    ax.tick_params(labelsize=7)
    fig.tight_layout()
    return to_png(fig)


def bias_figure(t_bias, bias_rad_s) -> bytes | None:
    """Estimated gyro bias over time, three axes, in deg/h."""
    if t_bias is None or bias_rad_s is None or len(t_bias) < 2:
        return None
    plt = _plt()
    b = np.rad2deg(np.asarray(bias_rad_s, float)) * 3600.0
    fig, ax = plt.subplots(figsize=(_W, 1.8))
    for i, c in enumerate("xyz"):
        ax.plot(t_bias, b[:, i], lw=0.8, label=f"b_{c}")
    ax.set_ylabel("gyro bias [deg/h]", fontsize=8)
    ax.set_xlabel("time [s]", fontsize=8)
    ax.legend(fontsize=7, ncol=3, loc="upper right")
    ax.tick_params(labelsize=7)
    ax.grid(alpha=0.25, lw=0.5)
    fig.tight_layout()
    return to_png(fig)


def history_figure(previous_scores, score) -> bytes | None:
    """The welder's score over passes, this pass highlighted, with the trend line."""
    ys = [s for s in previous_scores if s is not None]
    if not ys:
        return None
    plt = _plt()
    fig, ax = plt.subplots(figsize=(_W, 1.9))
    x = np.arange(1, len(ys) + 1)
    ax.plot(x, ys, "o-", color="#607d8b", ms=4, lw=1, label="previous passes")
    allx, ally = list(x), list(ys)
    if score is not None:
        ax.plot([len(ys) + 1], [score], "o", color="#0d47a1", ms=7, label="this pass")
        allx.append(len(ys) + 1)
        ally.append(score)
    if len(ally) >= 2:
        g, a = np.polyfit(allx, ally, 1)
        xx = np.array([allx[0], allx[-1]])
        ax.plot(xx, a + g * xx, "--", color="#ef6c00", lw=1, label=f"trend {g:+.1f} / pass")
    ax.set_ylim(0, 100)
    ax.set_xlabel("pass", fontsize=8)
    ax.set_ylabel("score", fontsize=8)
    ax.legend(fontsize=7, loc="lower right")
    ax.tick_params(labelsize=7)
    ax.grid(alpha=0.25, lw=0.5)
    fig.tight_layout()
    return to_png(fig)


def weave_figure(t, aim_mm, arc_mask, weave: dict) -> bytes | None:
    """Spectrum of the lateral tip position over arc-on time, with the weave peak marked."""
    from scipy import signal

    x = np.asarray(aim_mm, float)[arc_mask]
    tt = np.asarray(t, float)[arc_mask]
    ok = np.isfinite(x)
    if ok.sum() < 64:
        return None
    fs = 1.0 / np.median(np.diff(tt))
    f, P = signal.welch(np.interp(np.arange(tt[0], tt[-1], 1 / fs), tt[ok], x[ok]), fs=fs,
                        nperseg=int(min(ok.sum(), 8 * fs)), detrend="linear")  # fmt: skip
    plt = _plt()
    fig, ax = plt.subplots(figsize=(_W / 2, 1.7))
    sel = (f > 0) & (f <= 6)
    ax.semilogy(f[sel], P[sel], lw=0.8, color="#0d47a1")
    if weave and weave.get("detected"):
        ax.axvline(weave["frequency_hz"], color="#ef6c00", ls="--", lw=0.8)
    ax.set_xlabel("frequency [Hz]", fontsize=8)
    ax.set_ylabel("aim PSD [mm²/Hz]", fontsize=8)
    ax.tick_params(labelsize=7)
    ax.grid(alpha=0.25, lw=0.5)
    fig.tight_layout()
    return to_png(fig)
