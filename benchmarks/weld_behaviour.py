"""Welder behaviour (X3), scoring and feedback: accuracy against known synthetic welders, and speed.

First, simulator passes (the welder of sim/motion.py, measured on the truth) on validation seeds
that were not used to develop the fit: the distribution of the correction time constant τ's
error per quantity (all shifts found, and those whose τ the fit calls resolved), the 95 % CI
coverage, and weave, tremor power, drift and offset errors.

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
        taus.append((rel(hit[0]["tau_s"], p["tau"]), bool(hit[0].get("tau_resolved", True))))
    false = len(r["shifts"]) - (2 - missed)
    t0 = time.perf_counter()
    scoring.score(df, PROC)
    t_sc = time.perf_counter() - t0
    t0 = time.perf_counter()
    feedback.events(df, PROC)
    t_ev = time.perf_counter() - t0
    return err, sizes, taus, missed, false, (t_an, t_sc, t_ev, len(df))


# -- simulator passes (sim/motion.py's welder), behaviour measured on the truth ---------------------
# The settings the τ fit was developed on used simulator seeds 0-29 (and 1, 2, 4, 7 in the tests);
# these validation seeds were never looked at during development.
VALIDATION_SEEDS = list(range(100, 125))
SIM_OVERRIDES = dict(vision_mode="none", duration_s=30.0, wander_angle_deg=0.2, wander_aim_mm=0.1,
                     wander_speed_frac=0.01, wander_ctwd_mm=0.05, tremor_amp_deg=0.6, tremor_freq_hz=9.5,
                     events=())  # fmt: skip  (the same pass as tests/test_weld_sim_truth.py)
CHANNELS = {"travel": "travel_angle", "work": "work_angle", "speed": "travel_speed", "aim": "aim"}


def sim_one(seed, analyse=None):
    """Simulate a weave pass, analyse its truth estimates; per-shift and per-parameter errors."""
    import tempfile

    import yaml

    from weldsense.session.reader import load_session
    from weldsense.sim import simulate
    from weldsense.weld import truth_estimates
    from weldsense.weld.procedures import load_procedure

    with tempfile.TemporaryDirectory() as d:
        out = simulate("weave", seed=seed, out=Path(d) / "s", **SIM_OVERRIDES)
        session = load_session(out)
        df = truth_estimates(session)
        wt = yaml.safe_load((out / "sim_truth.yaml").read_text())["welder"]
        proc = load_procedure(session.rig.procedure)
    t0 = time.perf_counter()
    r = (analyse or behaviour.analyse)(df, proc)
    t_an = time.perf_counter() - t0
    sh = []
    for s in wt["shifts"]:
        q = CHANNELS[s["channel"]]
        size = s["size"] * (wt["target_speed_mm_s"] if q == "travel_speed" else 1.0)
        hit = [e for e in r["shifts"] if e["quantity"] == q and abs(e["t"] - s["t_s"]) < 0.3]
        row = {"seed": seed, "quantity": q, "tau_true_s": s["tau_s"], "size_true": size}
        if hit:
            e = hit[0]
            row.update(tau_s=e["tau_s"], tau_err=(e["tau_s"] - s["tau_s"]) / s["tau_s"],
                       size_err=(e["size"] - size) / size, tau_rel_se=e.get("tau_rel_se"),
                       tau_ci_s=e.get("tau_ci_s"), resolved=bool(e.get("tau_resolved", True)))  # fmt: skip
        sh.append(row)
    false = sum(
        not any(CHANNELS[s["channel"]] == e["quantity"] and abs(e["t"] - s["t_s"]) < 0.3 for s in wt["shifts"])
        for e in r["shifts"]
    )
    rel = lambda e, t: abs(e - t) / abs(t) if e is not None and t else float("inf")  # noqa: E731
    qa, qw, qc = (r["quantities"][k] for k in ("travel_angle", "work_angle", "ctwd"))
    rms_true = wt["tremor_amp_deg"] * np.sqrt((1 + 0.3**2 / 2) / 3)  # sim/motion.py's tremor RMS
    rms = np.mean([v["rms_deg"] for v in r["tremor"]["per_angle"].values()])
    par = {
        "weave_freq": rel(r["weave"]["frequency_hz"], wt["weave_freq_hz"]),
        "weave_amp": rel(r["weave"]["amplitude_mm"], wt["weave_amp_mm"]),
        "tremor_power": rel(rms**2, rms_true**2),
        "drift_travel": rel(qa["drift_per_s"], wt["drift_travel_deg_s"]),
        "drift_work": rel(qw["drift_per_s"], wt["drift_work_deg_s"]),
        "drift_ctwd": rel(qc["drift_per_s"], wt["drift_ctwd_mm_s"]),
        "offset_travel": rel(qa["offset"], wt["habit_travel_deg"]),
        "offset_work": rel(qw["offset"], wt["habit_work_deg"]),
    }
    # the same checks with the absolute slack of tests/test_weld_sim_truth.py (a near-zero
    # truth makes a relative error meaningless: drift ±0.01 deg/s, offset ±0.3°, ctwd ±0.003 mm/s)
    slack = {
        "drift_travel": abs(qa["drift_per_s"] - wt["drift_travel_deg_s"]) < 0.2 * abs(wt["drift_travel_deg_s"]) + 0.01,
        "drift_work": abs(qw["drift_per_s"] - wt["drift_work_deg_s"]) < 0.2 * abs(wt["drift_work_deg_s"]) + 0.01,
        "drift_ctwd": abs(qc["drift_per_s"] - wt["drift_ctwd_mm_s"]) < 0.2 * abs(wt["drift_ctwd_mm_s"]) + 0.003,
        "offset_travel": abs(qa["offset"] - wt["habit_travel_deg"]) < 0.2 * abs(wt["habit_travel_deg"]) + 0.3,
        "offset_work": abs(qw["offset"] - wt["habit_work_deg"]) < 0.2 * abs(wt["habit_work_deg"]) + 0.3,
    }  # fmt: skip
    return sh, false, par, slack, t_an, len(df)


def sim_table(seeds=VALIDATION_SEEDS):
    shifts, false, pars, slacks, times = [], 0, {}, {}, []
    for seed in seeds:
        sh, f, par, slack, t_an, n = sim_one(seed)
        shifts += sh
        false += f
        times.append(t_an)
        for k, v in par.items():
            pars.setdefault(k, []).append(v)
        for k, v in slack.items():
            slacks.setdefault(k, []).append(bool(v))
    print(f"\nsimulator passes, validation seeds {seeds[0]}..{seeds[-1]} ({len(seeds)} passes, {len(shifts)} shifts)")
    print(f"{'shifts':<14} {'n':>3} {'found':>5} {'resolv':>6} {'med':>6} {'p90':>6} {'worst':>6} {'in20%':>6}"
          f" {'all med':>7} {'all p90':>7} {'worst':>6} {'in20%':>6} {'CI cov':>6}")  # fmt: skip
    summary = {}
    for q in ("travel_angle", "work_angle", "angles", "travel_speed", "aim", "all"):
        sel = [s for s in shifts if q == "all" or s["quantity"] == q
               or (q == "angles" and s["quantity"] in ("travel_angle", "work_angle"))]  # fmt: skip
        found = [s for s in sel if "tau_err" in s]
        res = [s for s in found if s["resolved"]]
        ea = np.abs([s["tau_err"] for s in found]) if found else np.array([np.inf])
        er = np.abs([s["tau_err"] for s in res]) if res else np.array([np.inf])
        cov = [s["tau_ci_s"] is None or s["tau_ci_s"][0] <= s["tau_true_s"] <= s["tau_ci_s"][1] for s in found]
        d = {
            "n": len(sel), "found": len(found), "resolved": len(res),
            "resolved_median": float(np.median(er)), "resolved_p90": float(np.percentile(er, 90)),
            "resolved_worst": float(er.max()), "resolved_within_20": int((er < 0.2).sum()),
            "all_median": float(np.median(ea)), "all_p90": float(np.percentile(ea, 90)),
            "all_worst": float(ea.max()), "all_within_20": int((ea < 0.2).sum()),
            "ci95_coverage": float(np.mean(cov)) if cov else None,
            "size_median": float(np.median(np.abs([s["size_err"] for s in found]))) if found else None,
        }  # fmt: skip
        summary[q] = d
        print(f"{q:<14} {d['n']:3d} {d['found']:5d} {d['resolved']:6d} {d['resolved_median']:6.3f} "
              f"{d['resolved_p90']:6.3f} {d['resolved_worst']:6.3f} {d['resolved_within_20']:6d} {d['all_median']:7.3f} "
              f"{d['all_p90']:7.3f} {d['all_worst']:6.3f} {d['all_within_20']:6d} "
              f"{d['ci95_coverage'] if d['ci95_coverage'] is not None else float('nan'):6.2f}")  # fmt: skip
    print(f"false shifts: {false}")
    print(f"{'param':<14} {'median':>7} {'p90':>7} {'worst':>7} {'in20%':>6} {'in20%+slack':>11}")
    params = {}
    for k, v in pars.items():
        v = np.array(v)
        ok_slack = int(np.sum(slacks[k])) if k in slacks else None
        params[k] = {"median_rel_err": float(np.median(v)), "p90_rel_err": float(np.percentile(v, 90)),
                     "worst_rel_err": float(v.max()), "within_20": int((v < 0.2).sum()), "within_20_or_slack": ok_slack,
                     "of": int(v.size)}  # fmt: skip
        print(f"{k:<14} {np.median(v):7.3f} {np.percentile(v, 90):7.3f} {v.max():7.3f} {int((v < 0.2).sum()):6d} "
              f"{ok_slack if ok_slack is not None else '-':>11}")  # fmt: skip
    speed = {"analyse_s_median": float(np.median(times)), "analyse_s_max": float(np.max(times))}
    print(f"analyse per simulator pass: median {speed['analyse_s_median']:.2f} s, max {speed['analyse_s_max']:.2f} s")
    return {"seeds": list(seeds), "overrides": {k: v for k, v in SIM_OVERRIDES.items() if k != "events"},
            "shifts_by_quantity": summary, "false_shifts": false, "params": params, "speed": speed,
            "per_shift": shifts}  # fmt: skip


def main():
    sim = sim_table()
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
        errs["shift_size"], errs["shift_tau"] = sizes, [e for e, _ in taus]
        # τ of the shifts the fit calls resolved (the others say so instead of giving a number)
        errs["shift_tau_resolved"] = [e for e, ok in taus if ok] or [np.inf]
        n_unres = sum(not ok for _, ok in taus)
        for k, v in errs.items():
            med, p90 = float(np.median(v)), float(np.percentile(v, 90))
            rows.append(
                {"wander_deg": wander, "param": k, "median_rel_err": med, "p90_rel_err": p90}
            )
            print(f"{wander:7.1f} {k:<12} {med:8.3f} {p90:8.3f}")
        print(f"{wander:7.1f} shifts missed {missed}/24, false {false}, τ unresolved {n_unres}/{len(taus)}")
        rows.append(
            {
                "wander_deg": wander,
                "param": "shifts_missed",
                "count": missed,
                "of": 24,
                "false": false,
                "tau_unresolved": n_unres,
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
        json.dumps({"machine": platform.platform(), "accuracy": rows, "speed": speed, "simulator": sim}, indent=2)
    )
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
