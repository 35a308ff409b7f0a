"""Welder behaviour (X3), scoring and feedback: accuracy against known synthetic welders, and speed.

For each wander level (band-limited 0.05-0.5 Hz std on the angles, the thing that makes
behaviour hard to see) and 12 seeds, a 36 s GTAW pass with a random weave, tremor,
drift, habitual offset and two corrected shifts is analysed; the table gives the median
and 90th percentile of the relative error of each recovered parameter.  Speed: analyse,
score and offline events per pass, and FeedbackTracker.update per sample (the live path).

    .venv/bin/python benchmarks/weld_behaviour.py
"""

from __future__ import annotations

import json
import platform
import time
from pathlib import Path

import numpy as np

from weldsense.weld import behaviour, feedback, scoring
from weldsense.weld.synthetic import PassSpec, Shift, synthetic_pass

REPO = Path(__file__).resolve().parents[1]
PROC = "gtaw-flat-butt"


def one(seed, wander):
    rng = np.random.default_rng(1000 + seed)
    p = dict(
        wf=rng.uniform(0.6, 5.0), wa=rng.uniform(1.0, 3.0), tf=rng.uniform(7.0, 11.0), ta=rng.uniform(0.3, 1.0),
        dr=rng.uniform(0.05, 0.2) * rng.choice([-1, 1]), off=rng.uniform(2.5, 5.0) * rng.choice([-1, 1]),
        sz=rng.uniform(5.0, 10.0), tau=rng.uniform(0.6, 1.6),
    )  # fmt: skip
    spec = PassSpec(
        duration_s=36, weave_freq_hz=p["wf"], weave_amp_mm=p["wa"], tremor_freq_hz=p["tf"], tremor_amp_deg=p["ta"],
        drift_per_s={"travel_angle": p["dr"]}, offset={"work_angle": p["off"]},
        shifts=[Shift(12.0, "travel_angle", p["sz"], p["tau"]), Shift(24.0, "work_angle", -p["sz"], p["tau"])],
        wander={"travel_angle": wander, "work_angle": wander},
    )  # fmt: skip
    df = synthetic_pass(PROC, spec, seed=seed)
    t0 = time.perf_counter()
    r = behaviour.analyse(df, PROC)
    t_an = time.perf_counter() - t0
    rel = lambda e, t: abs(e - t) / abs(t) if e is not None else np.inf  # noqa: E731
    err = {
        "weave_freq": rel(r["weave"]["frequency_hz"], p["wf"]),
        "weave_amp": rel(r["weave"]["amplitude_mm"], p["wa"]),
        "tremor_amp": rel(r["tremor"]["amplitude_deg"], p["ta"]),
        "drift": rel(r["quantities"]["travel_angle"]["drift_per_s"], p["dr"]),
        "offset": rel(r["quantities"]["work_angle"]["offset"], p["off"]),
    }
    t_on = df.attrs["t_on_s"]
    sizes, taus, missed = [], [], 0
    for q, ts, sz in (("travel_angle", 12.0, p["sz"]), ("work_angle", 24.0, -p["sz"])):
        hit = [e for e in r["shifts"] if e["quantity"] == q and abs(e["t"] - t_on - ts) < 0.3]
        if not hit:
            missed += 1
            continue
        sizes.append(rel(hit[0]["size"], sz))
        taus.append(rel(hit[0]["tau_s"], p["tau"]))
    false = len(r["shifts"]) - (2 - missed)
    t0 = time.perf_counter()
    scoring.score(df, PROC)
    t_sc = time.perf_counter() - t0
    t0 = time.perf_counter()
    feedback.events(df, PROC)
    t_ev = time.perf_counter() - t0
    return err, sizes, taus, missed, false, (t_an, t_sc, t_ev, len(df))


def main():
    rows = []
    print(f"{'wander':>7} {'param':<12} {'median':>8} {'p90':>8}")
    for wander in (0.0, 0.3, 1.0):
        errs, sizes, taus, missed, false, times = {}, [], [], 0, 0, []
        for seed in range(12):
            e, s, tu, m, f, tm = one(seed, wander)
            for k, v in e.items():
                errs.setdefault(k, []).append(v)
            sizes += s
            taus += tu
            missed += m
            false += f
            times.append(tm)
        errs["shift_size"], errs["shift_tau"] = sizes, taus
        for k, v in errs.items():
            med, p90 = float(np.median(v)), float(np.percentile(v, 90))
            rows.append(
                {"wander_deg": wander, "param": k, "median_rel_err": med, "p90_rel_err": p90}
            )
            print(f"{wander:7.1f} {k:<12} {med:8.3f} {p90:8.3f}")
        print(f"{wander:7.1f} shifts missed {missed}/24, false {false}")
        rows.append(
            {
                "wander_deg": wander,
                "param": "shifts_missed",
                "count": missed,
                "of": 24,
                "false": false,
            }
        )
    tm = np.array(times)
    speed = {
        "analyse_s_per_pass": float(np.median(tm[:, 0])),
        "score_s_per_pass": float(np.median(tm[:, 1])),
        "events_s_per_pass": float(np.median(tm[:, 2])),
        "samples_per_pass": int(tm[0, 3]),
    }
    tr = feedback.FeedbackTracker(PROC)
    x = np.random.default_rng(0).normal(3.0, 1.5, 20000)
    t0 = time.perf_counter()
    for k in range(x.size):
        tr.update(
            k * 0.005,
            {
                "travel_speed": x[k],
                "travel_angle": 17.0,
                "ctwd": 2.4,
                "aim": 0.0,
                "work_angle": 90.0,
            },
        )
    speed["tracker_update_us"] = 1e6 * (time.perf_counter() - t0) / x.size
    for k, v in speed.items():
        print(f"{k:<22} {v:.4g}")
    out = REPO / "benchmarks" / "results" / "weld_behaviour.json"
    out.parent.mkdir(exist_ok=True)
    out.write_text(
        json.dumps({"machine": platform.platform(), "accuracy": rows, "speed": speed}, indent=2)
    )
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
