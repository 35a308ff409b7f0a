"""The correction time constant τ of sudden shifts under slow wander: GLS fit, uncertainty, the
'unresolved' flag — on simulator passes (sim/motion.py's welder) and on closed forms."""

import numpy as np
import pytest
import yaml

from weldsense.session.reader import load_session
from weldsense.weld import behaviour, truth_estimates
from weldsense.weld.procedures import load_procedure
from weldsense.weld.synthetic import PassSpec, Shift, synthetic_pass

# the pass of test_weld_sim_truth.py (small wander, strong tremor, a weave)
OVERRIDES = dict(vision_mode="none", duration_s=30.0, wander_angle_deg=0.2, wander_aim_mm=0.1,
                 wander_speed_frac=0.01, wander_ctwd_mm=0.05, tremor_amp_deg=0.6, tremor_freq_hz=9.5,
                 events=())  # fmt: skip
CHANNELS = {"travel": "travel_angle", "work": "work_angle", "speed": "travel_speed", "aim": "aim"}
# seeds by rule: 40..45, every one, every shift in them (none were looked at while developing)
SEEDS = range(40, 46)


def _sim(sim_session, seed):
    path = sim_session("weave", seed=seed, **OVERRIDES)
    session = load_session(path)
    wt = yaml.safe_load((path / "sim_truth.yaml").read_text())["welder"]
    r = behaviour.analyse(truth_estimates(session), load_procedure(session.rig.procedure))
    return r, wt


@pytest.fixture(scope="module")
def sim_passes(sim_session):
    return [_sim(sim_session, seed) for seed in SEEDS]


def test_weave_tremor_drift_offset_within_20_percent(sim_passes):
    """The other behaviour terms on the same passes (drift and offset with the absolute slack of
    test_weld_sim_truth.py, for a truth near zero)."""
    for r, wt in sim_passes:
        assert abs(r["weave"]["frequency_hz"] - wt["weave_freq_hz"]) < 0.2 * wt["weave_freq_hz"]
        assert abs(r["weave"]["amplitude_mm"] - wt["weave_amp_mm"]) < 0.2 * wt["weave_amp_mm"]
        # band power of the sim's tremor env(t)·Σ_3 sin(...)/√4.5, env = 1 + 0.3 sin(...)
        p_true = wt["tremor_amp_deg"] ** 2 * (1 + 0.3**2 / 2) / 3
        p = np.mean([v["rms_deg"] ** 2 for v in r["tremor"]["per_angle"].values()])
        assert abs(p - p_true) < 0.2 * p_true
        qa, qw = r["quantities"]["travel_angle"], r["quantities"]["work_angle"]
        for est, true in ((qa["drift_per_s"], wt["drift_travel_deg_s"]), (qw["drift_per_s"], wt["drift_work_deg_s"])):
            assert abs(est - true) < 0.2 * abs(true) + 0.01
        assert abs(qa["offset"] - wt["habit_travel_deg"]) < 0.2 * abs(wt["habit_travel_deg"]) + 0.3
        assert abs(qw["offset"] - wt["habit_work_deg"]) < 0.2 * abs(wt["habit_work_deg"]) + 0.3


@pytest.fixture(scope="module")
def sim_shifts(sim_passes):
    """(quantity, true shift, fitted shift or None) for every simulated shift of SEEDS."""
    out = []
    for seed, (r, wt) in zip(SEEDS, sim_passes, strict=True):
        for s in wt["shifts"]:
            q = CHANNELS[s["channel"]]
            if q == "travel_speed":
                s = dict(s, size=s["size"] * wt["target_speed_mm_s"])
            hits = [e for e in r["shifts"] if e["quantity"] == q and abs(e["t"] - s["t_s"]) < 0.3]
            assert len(hits) <= 1, hits
            out.append((q, s, hits[0] if hits else None))
        # no shift where the simulator made none
        for e in r["shifts"]:
            assert any(
                CHANNELS[s["channel"]] == e["quantity"] and abs(e["t"] - s["t_s"]) < 0.3 for s in wt["shifts"]
            ), (seed, e)
    return out


def test_angle_and_aim_shifts_are_all_found(sim_shifts):
    missed = [(q, s) for q, s, e in sim_shifts if e is None and q != "travel_speed"]
    assert not missed
    assert sum(e is not None for _, _, e in sim_shifts) >= 0.9 * len(sim_shifts)


def test_resolved_tau_within_20_percent(sim_shifts):
    """Every τ the fit calls resolved is within 20 % of the simulator's, and so is its size
    (and the size of every angle shift: the slow wander blurs the return, not the slip)."""
    found = [(q, s, e) for q, s, e in sim_shifts if e is not None]
    for q, s, e in found:
        if e["tau_resolved"] or q in ("travel_angle", "work_angle"):
            assert abs(e["size"] - s["size"]) < 0.2 * abs(s["size"]), (q, s, e)
        if e["tau_resolved"]:
            assert abs(e["tau_s"] - s["tau_s"]) < 0.2 * s["tau_s"], (q, s, e)
            lo, hi = e["tau_ci_s"]
            assert lo < e["tau_s"] < hi and hi / lo < np.exp(4 * 1.96 * 0.1) + 1e-9


def test_unresolved_only_when_truly_uncertain_and_a_minority(sim_shifts):
    """A flagged shift has a wide interval (or a truth error to match); flags are a minority;
    the 95 % intervals cover the truth for most shifts (they are honest, not decoration)."""
    found = [(q, s, e) for q, s, e in sim_shifts if e is not None]
    flagged = [(q, s, e) for q, s, e in found if not e["tau_resolved"]]
    for q, s, e in flagged:
        lo, hi = e["tau_ci_s"] or (0.0, np.inf)
        err = abs(e["tau_s"] - s["tau_s"]) / s["tau_s"]
        assert hi > 1.2**2 * lo or err > 0.2, (q, s, e)
    assert len(flagged) <= 0.25 * len(found)
    assert sum(e["tau_resolved"] for q, s, e in found if q in ("travel_angle", "work_angle")) >= (
        sum(q in ("travel_angle", "work_angle") for q, _, _ in found) - 1
    )
    covered = [(e["tau_ci_s"] or (0, np.inf))[0] <= s["tau_s"] <= (e["tau_ci_s"] or (0, np.inf))[1] for _, s, e in found]
    assert np.mean(covered) >= 0.8


@pytest.mark.parametrize("seed", [61, 62, 63])
def test_shift_drowned_in_wander_is_flagged_not_given_a_wrong_tau(seed):
    """Small shifts in a strong 0.05-0.5 Hz wander: each τ is either within 20 % or flagged."""
    rng = np.random.default_rng(seed)
    sh = [Shift(t, q, float(rng.uniform(3, 5) * rng.choice([-1, 1])), float(rng.uniform(0.8, 1.5)))
          for t, q in ((6.0, "travel_angle"), (14.0, "work_angle"), (22.0, "travel_angle"))]  # fmt: skip
    spec = PassSpec(duration_s=28, wander={"travel_angle": 0.8, "work_angle": 0.8}, shifts=sh, tremor_amp_deg=0.3)
    r = behaviour.analyse(synthetic_pass("gtaw-flat-butt", spec, seed=seed), "gtaw-flat-butt")
    t_on = 1.5
    for s in sh:
        hits = [e for e in r["shifts"] if e["quantity"] == s.quantity and abs(e["t"] - t_on - s.t) < 0.3]
        if not hits:
            continue
        (e,) = hits
        if e["tau_resolved"]:
            assert abs(e["tau_s"] - s.tau_s) < 0.2 * s.tau_s, (s, e)
        else:
            assert e["tau_rel_se"] is None or e["tau_rel_se"] > 0.1
    q = r["quantities"]["travel_angle"]
    assert q["n_tau_unresolved"] == sum(
        not e["tau_resolved"] for e in r["shifts"] if e["quantity"] == "travel_angle"
    )


def test_noise_model_ar1_closed_form():
    """An AR(1) residual: Levinson gives φ, and the autocovariance path σ²φ^l/(1-φ²)."""
    rng = np.random.default_rng(3)
    fs, block_s, phi = 100.0, 0.1, 0.8
    nb = 20000
    e = np.zeros(nb)
    for k in range(1, nb):
        e[k] = phi * e[k - 1] + rng.standard_normal()
    x = np.repeat(e, int(fs * block_s))  # constant within a block: block means are e
    t = np.arange(x.size) / fs
    m = behaviour.noise_model(t, x, block_s=block_s, max_order=4)
    assert m.block == 10 and m.ar[0] == pytest.approx(phi, abs=0.02)
    assert all(abs(a) < 0.03 for a in m.ar[1:])
    m2 = behaviour.noise_model(t, x, block_s=block_s, acf_lags=40)
    r_true = phi ** np.arange(5) / (1 - phi**2)
    np.testing.assert_allclose(m2.acf[:5], r_true * 0.5 * (1 + np.cos(np.pi * np.arange(5) / 41)), rtol=0.1)


def test_gls_whitening_equals_the_closed_form():
    """Toeplitz whitening: lstsq(L⁻¹A, L⁻¹y) = (AᵀΣ⁻¹A)⁻¹AᵀΣ⁻¹y."""
    from scipy.linalg import toeplitz

    rng = np.random.default_rng(4)
    acf = tuple(0.9 ** np.arange(30))
    m = behaviour.NoiseModel(block=1, acf=acf)
    A = rng.standard_normal((25, 3))
    y = rng.standard_normal(25)
    Si = np.linalg.inv(toeplitz(np.array(acf[:25])))
    beta = np.linalg.solve(A.T @ Si @ A, A.T @ Si @ y)
    got, *_ = np.linalg.lstsq(m.reduce(A), m.reduce(y), rcond=None)
    np.testing.assert_allclose(got, beta, rtol=1e-9)
