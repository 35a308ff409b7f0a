"""A human welder's torch motion (METHODS.md X3): smooth truth trajectories.

The pass is built on a dense internal grid as six channels — tip x, y, z (m) and
travel angle, work angle, roll about the torch axis (rad) — and interpolated by a
quintic spline, so position, velocity and orientation can be evaluated at any
instant from one smooth function.  The orientation follows from the angles with
:func:`weldsense.geometry.quantities.torch_from_angles`.

What the welder does (every term is a parameter of the scenario):

    angle(t) = target + habit + drift·(t - t_on) + wander(t) + Σ shifts(t) + tremor(t)
    speed(t) = v_target·(1 + habit + drift·(t - t_on) + wander(t) + Σ shifts(t))
    x(t)     = ∫ speed dt,   y(t) = aim habit + wander + weave + shifts,
    z(t)     = CTWD(t)·(-a_z)                      (tip height from the along-axis distance)

    shift(t) = Δ · rise(t - t_s) · exp(-(t - t_s - t_rise)/τ)    (a sudden slip, corrected with τ ≈ 1 s)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import make_interp_spline
from scipy.ndimage import gaussian_filter1d

from ..geometry import quantities
from .scenarios import Scenario, draw

# A torch pointing down is close to a half turn about Y_W; the sign of q_WT is chosen
# in that hemisphere so that quaternions of a pass are continuous and reproducible.
_Q_DOWN = np.array([0.0, 0.0, 1.0, 0.0])


def minimum_jerk(s):
    """Smooth 0 -> 1 step: 10 s³ - 15 s⁴ + 6 s⁵ on [0, 1], flat outside (C² continuous)."""
    s = np.clip(np.asarray(s, dtype=float), 0.0, 1.0)
    return s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)


def bump(t, t0, t1, ramp):
    """0 outside [t0, t1], 1 inside, with minimum-jerk ramps of ``ramp`` s at both ends."""
    ramp = max(min(ramp, 0.5 * (t1 - t0)), 1e-3)
    return minimum_jerk((t - t0) / ramp) * (1.0 - minimum_jerk((t - (t1 - ramp)) / ramp))


def band_noise(rng, t, f_lo, f_hi, std, n=10):
    """Band-limited noise: Σ_i A sin(2π f_i t + φ_i), f_i ~ U[f_lo, f_hi], A = std·√(2/n)."""
    f = rng.uniform(f_lo, f_hi, n)
    ph = rng.uniform(0.0, 2.0 * np.pi, n)
    return std * np.sqrt(2.0 / n) * np.sin(2.0 * np.pi * np.outer(t, f) + ph).sum(axis=1)


@dataclass
class SplineTrajectory:
    """Torch truth from splines of (x, y, z, travel, work, roll) on a dense grid."""

    t_grid: np.ndarray
    values: np.ndarray  # (N, 6)

    def __post_init__(self):
        self._spl = make_interp_spline(self.t_grid, self.values, k=5)
        self._dspl = self._spl.derivative()

    def channels(self, t):
        return self._spl(np.asarray(t, dtype=float))

    def pose(self, t):
        """Tip position p_W (N, 3) in m and q_WT (N, 4) at times t (s)."""
        c = self.channels(np.atleast_1d(t))
        q = quantities.torch_from_angles(c[:, 3], c[:, 4], c[:, 5])
        q = np.where((q @ _Q_DOWN)[:, None] < 0.0, -q, q)
        return c[:, :3].copy(), q

    def velocity(self, t):
        """Tip velocity dp/dt (N, 3) in m/s, the analytic derivative of the position spline."""
        return self._dspl(np.atleast_1d(np.asarray(t, dtype=float)))[:, :3]


@dataclass
class WeldTimeline:
    """Phases of a pass (s from the session start)."""

    t_rest_end: float  # end of the rest at the start
    t_on: float  # arc on (pass starts at x = 0)
    t_off: float  # arc off
    t_lifted: float  # torch back at rest height

    def arc_on(self, t):
        t = np.asarray(t, dtype=float)
        return (t >= self.t_on) & (t < self.t_off)

    def pass_fraction_to_time(self, frac):
        return self.t_on + frac * (self.t_off - self.t_on)


def weld_timeline(scn: Scenario) -> WeldTimeline:
    """Rest, approach (arc on), pass, lift (arc off), rest; short sessions shrink every phase."""
    D = float(scn.duration_s)
    r0 = min(scn.rest_start_s, 0.12 * D)
    app = min(1.0, 0.06 * D)
    r1 = min(scn.rest_end_s, 0.08 * D)
    lift = min(0.8, 0.05 * D)
    return WeldTimeline(t_rest_end=r0, t_on=r0 + app, t_off=D - r1 - lift, t_lifted=D - r1)


def weld_motion(scn: Scenario, rng: np.random.Generator, events=()):
    """The torch trajectory of one pass; returns (SplineTrajectory, WeldTimeline, params dict).

    ``events`` are resolved vision events (kind, t0_s, t1_s); a ``features_lost``
    event turns the torch toward the camera (work angle +55°, roll +60°) for its span.
    """
    D = float(scn.duration_s)
    fs = 2000.0  # internal grid, independent of the IMU rate (same welder at any rate)
    tg = np.arange(-0.5, D + 0.5 + 0.5 / fs, 1.0 / fs)
    tl = weld_timeline(scn)
    r0, app, lift = tl.t_rest_end, tl.t_on - tl.t_rest_end, tl.t_lifted - tl.t_off
    t_pass = tl.t_off - tl.t_on
    deg, mm = np.pi / 180.0, 1e-3

    # -- draws (fixed order: the same seed gives the same welder whatever is overridden) ----
    v_target = draw(rng, scn.speed_mm_s) * mm
    ctwd0 = draw(rng, scn.ctwd_mm) * mm
    habit = {k: draw(rng, getattr(scn, f"habit_{k}")) for k in ("travel_deg", "work_deg", "aim_mm", "speed_frac")}
    drift = {
        k: draw(rng, getattr(scn, f"drift_{k}")) for k in ("travel_deg_s", "work_deg_s", "speed_frac_s", "ctwd_mm_s")
    }
    trem_f = draw(rng, scn.tremor_freq_hz)
    trem_deg = draw(rng, scn.tremor_amp_deg)
    trem_mm = draw(rng, scn.tremor_amp_mm)
    rest_off = {k: rng.uniform(-3.0, 3.0) for k in ("travel_deg", "work_deg")}
    rest_y = rng.uniform(-1.0, 1.0) * mm
    shifts = []
    kinds = ("travel", "work", "speed", "aim")
    lo, hi = tl.t_on + 0.12 * t_pass, tl.t_off - 0.12 * t_pass - 1.0
    for _ in range(int(scn.n_shifts)):
        u, k, sgn = rng.random(), int(rng.integers(4)), rng.choice([-1.0, 1.0])
        size = draw(rng, getattr(scn, {"travel": "shift_travel_deg", "work": "shift_work_deg",
                                         "speed": "shift_speed_frac", "aim": "shift_aim_mm"}[kinds[k]]))
        tau = draw(rng, scn.shift_tau_s)
        if hi > lo:
            shifts.append({"channel": kinds[k], "t_s": lo + u * (hi - lo), "size": sgn * size, "tau_s": tau})
    shifts.sort(key=lambda s: s["t_s"])
    wander = {k: band_noise(rng, tg, 0.05, 0.5, 1.0) for k in ("travel", "work", "roll", "aim", "speed", "ctwd")}
    trem = {}
    for k in ("travel", "work", "roll", "x", "y", "z"):
        f = trem_f + rng.uniform(-1.0, 1.0, 3)
        ph = rng.uniform(0, 2 * np.pi, 3)
        env = 1.0 + 0.3 * np.sin(2 * np.pi * rng.uniform(0.2, 0.6) * tg + rng.uniform(0, 2 * np.pi))
        trem[k] = env * np.sin(2 * np.pi * np.outer(tg, f) + ph).sum(axis=1) / np.sqrt(1.5 * 3)
    weave_ph = rng.uniform(0, 2 * np.pi)

    # -- phase weights --------------------------------------------------------------------
    m_act = minimum_jerk((tg - r0) / app) * (1.0 - minimum_jerk((tg - tl.t_off) / lift))
    m_pass = bump(tg, tl.t_on, tl.t_off, 0.5)
    rf = scn.rest_tremor_factor
    m_trem = rf + (1 - rf) * bump(tg, r0 - 0.3, tl.t_lifted + 0.3, 0.3)
    t_in = np.cumsum(m_pass) / fs  # elapsed pass time, smooth at both ends (drifts have no kinks)

    def shift_curve(channel):
        out = np.zeros_like(tg)
        for s in shifts:
            if s["channel"] == channel:
                tp = tg - s["t_s"]
                out += s["size"] * minimum_jerk(tp / 0.12) * np.exp(-np.maximum(tp - 0.12, 0.0) / s["tau_s"])
        return gaussian_filter1d(out, 0.02 * fs)

    # -- angles ---------------------------------------------------------------------------
    tr_pass = (scn.travel_angle_deg + habit["travel_deg"] + drift["travel_deg_s"] * t_in) * deg
    wk_pass = (scn.work_angle_deg + habit["work_deg"] + drift["work_deg_s"] * t_in) * deg
    tr_rest = (scn.travel_angle_deg + habit["travel_deg"] + rest_off["travel_deg"]) * deg
    wk_rest = (scn.work_angle_deg + habit["work_deg"] + rest_off["work_deg"]) * deg
    travel = (1 - m_act) * tr_rest + m_act * (tr_pass + scn.wander_angle_deg * deg * wander["travel"])
    work = (1 - m_act) * wk_rest + m_act * (wk_pass + scn.wander_angle_deg * deg * wander["work"])
    travel += shift_curve("travel") * deg + trem_deg * deg * m_trem * trem["travel"]
    work += shift_curve("work") * deg + trem_deg * deg * m_trem * trem["work"]
    roll = scn.wander_roll_deg * deg * wander["roll"] * m_act + trem_deg * deg * m_trem * trem["roll"]
    travel_nom, work_nom = travel.copy(), work.copy()
    for kind, t0, t1 in events:
        if kind == "features_lost":
            b = bump(tg, t0, t1, 0.4)
            work = work + 55.0 * deg * b
            roll = roll + 60.0 * deg * b

    # -- position -------------------------------------------------------------------------
    speed = v_target * (1.0 + habit["speed_frac"] + drift["speed_frac_s"] * t_in
                        + scn.wander_speed_frac * wander["speed"] + shift_curve("speed"))
    speed = m_pass * np.maximum(speed, 0.0)
    x_rest = -0.004
    x = x_rest * (1.0 - minimum_jerk((tg - r0) / app))
    x += np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) / fs)])
    x += trem_mm * mm * m_trem * trem["x"]
    weave = scn.weave_amp_mm * mm * np.sin(2 * np.pi * scn.weave_freq_hz * (tg - tl.t_on) + weave_ph) * m_pass
    y = (1 - m_act) * rest_y + m_act * (habit["aim_mm"] + scn.wander_aim_mm * wander["aim"]) * mm
    y += shift_curve("aim") * mm + weave + trem_mm * mm * m_trem * trem["y"]
    ctwd = np.maximum(ctwd0 + drift["ctwd_mm_s"] * mm * t_in + scn.wander_ctwd_mm * mm * wander["ctwd"], 0.5 * ctwd0)
    down = np.cos(travel_nom) * np.sin(work_nom)  # -a_z of the torch without a features_lost turn
    z_rest = max(0.015, ctwd0 + 0.012)
    z = (1 - m_act) * z_rest + m_act * ctwd * down + trem_mm * mm * m_trem * trem["z"]

    traj = SplineTrajectory(tg, np.column_stack([x, y, z, travel, work, roll]))
    params = {
        "target_speed_mm_s": v_target / mm,
        "target_ctwd_mm": ctwd0 / mm,
        "target_travel_deg": scn.travel_angle_deg,
        "target_work_deg": scn.work_angle_deg,
        "habit_travel_deg": habit["travel_deg"],
        "habit_work_deg": habit["work_deg"],
        "habit_aim_mm": habit["aim_mm"],
        "habit_speed_frac": habit["speed_frac"],
        "drift_travel_deg_s": drift["travel_deg_s"],
        "drift_work_deg_s": drift["work_deg_s"],
        "drift_speed_frac_s": drift["speed_frac_s"],
        "drift_ctwd_mm_s": drift["ctwd_mm_s"],
        "tremor_freq_hz": trem_f,
        "tremor_amp_deg": trem_deg,
        "tremor_amp_mm": trem_mm,
        "weave_freq_hz": float(scn.weave_freq_hz),
        "weave_amp_mm": float(scn.weave_amp_mm),
        "shifts": [
            {"channel": s["channel"], "t_s": float(s["t_s"]), "size": float(s["size"]),
             "unit": {"travel": "deg", "work": "deg", "speed": "frac", "aim": "mm"}[s["channel"]],
             "tau_s": float(s["tau_s"])}
            for s in shifts
        ],
        "t_rest_end_s": tl.t_rest_end,
        "t_arc_on_s": tl.t_on,
        "t_arc_off_s": tl.t_off,
        "t_lifted_s": tl.t_lifted,
    }
    return traj, tl, params
