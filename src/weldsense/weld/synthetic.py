"""Synthetic estimates of a welding pass with known behaviour (for tests, demos and benchmarks).

Each quantity follows the welder model of :mod:`.behaviour`:

    x(t) = target + offset + drift·(t - t_on) + Σ shifts + weave (aim) + tremor (angles) + noise

Before ``t_on`` and after ``t_off`` the torch is lifted (tip 60 mm up) and still,
so arc-on detection has something to find.  Quaternions are built from the
angles with :func:`weldsense.geometry.quantities.torch_from_angles`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from ..geometry import quantities as gq
from .procedures import load_procedure

COLUMNS = [
    "t_ns", "q_w", "q_x", "q_y", "q_z", "tip_x_mm", "tip_y_mm", "tip_z_mm", "work_angle_deg",
    "travel_angle_deg", "travel_speed_mm_s", "ctwd_mm", "aim_mm", "vision_ok", "imu_ok",
]  # fmt: skip


@dataclass
class Shift:
    t: float  # s from the start of the pass
    quantity: str
    size: float  # edge units
    tau_s: float  # correction time constant


@dataclass
class PassSpec:
    """Behaviour of a synthetic pass (edge units: deg, mm, mm/s; s; Hz)."""

    duration_s: float = 30.0
    rate_hz: float = 200.0
    lead_s: float = 1.5  # torch lifted before and after
    weave_freq_hz: float = 0.0
    weave_amp_mm: float = 0.0
    tremor_freq_hz: float = 9.0
    tremor_amp_deg: float = 0.0
    drift_per_s: dict = field(default_factory=dict)
    offset: dict = field(default_factory=dict)
    shifts: list = field(default_factory=list)
    noise: dict = field(
        default_factory=lambda: {"travel_angle": 0.2, "work_angle": 0.2, "ctwd": 0.05, "aim": 0.05}
    )
    vision_dropouts: list = field(default_factory=list)  # (t_start, t_end) with vision_ok = False
    wander: dict = field(
        default_factory=dict
    )  # quantity -> std of a 0.05-0.5 Hz band-limited wander


def synthetic_pass(
    procedure, spec: PassSpec | None = None, seed: int = 0, t0_ns: int = 1_000_000_000
) -> pd.DataFrame:
    """A DataFrame with the estimates.csv columns and a known welder behaviour."""
    spec = spec or PassSpec()
    proc = load_procedure(procedure)
    rng = np.random.default_rng(seed)
    fs = spec.rate_hz
    total = spec.duration_s + 2 * spec.lead_s
    t = np.arange(int(round(total * fs))) / fs
    t_on, t_off = spec.lead_s, spec.lead_s + spec.duration_s
    on = (t >= t_on) & (t < t_off)
    u = np.clip(t - t_on, 0.0, spec.duration_s)

    def target(q, default):
        b = proc.bands.get(q)
        return b.target if b is not None else default

    x = {}
    for q, default in (
        ("travel_angle", 10.0),
        ("work_angle", 90.0),
        ("travel_speed", 4.0),
        ("ctwd", 5.0),
        ("aim", 0.0),
    ):
        v = target(q, default) + spec.offset.get(q, 0.0) + spec.drift_per_s.get(q, 0.0) * u
        for sh in spec.shifts:
            if sh.quantity == q:
                du = t - t_on - sh.t
                v = v + np.where(du >= 0, sh.size * np.exp(-np.clip(du, 0, None) / sh.tau_s), 0.0)
        x[q] = v
    for q, sd in spec.wander.items():  # Σ of 10 sines, f ~ U[0.05, 0.5] Hz, total std sd
        f = rng.uniform(0.05, 0.5, 10)
        ph = rng.uniform(0, 2 * np.pi, 10)
        x[q] = x[q] + sd * np.sqrt(2 / 10) * np.sin(2 * np.pi * np.outer(t, f) + ph).sum(axis=1)
    phase_w = rng.uniform(0, 2 * np.pi)
    if spec.weave_amp_mm > 0:
        x["aim"] = x["aim"] + spec.weave_amp_mm * np.sin(
            2 * np.pi * spec.weave_freq_hz * t + phase_w
        )
    if spec.tremor_amp_deg > 0:
        for q in ("travel_angle", "work_angle"):
            ph = rng.uniform(0, 2 * np.pi)
            # slightly wandering tremor frequency, as a hand's is
            f_inst = spec.tremor_freq_hz * (1 + 0.03 * np.sin(2 * np.pi * 0.1 * t + ph))
            x[q] = x[q] + spec.tremor_amp_deg * np.sin(2 * np.pi * np.cumsum(f_inst) / fs + ph)
    for q, sd in spec.noise.items():
        x[q] = x[q] + sd * rng.standard_normal(t.size)
    speed_true = np.where(on, x["travel_speed"], 0.0)
    px = np.cumsum(speed_true) / fs
    travel = np.deg2rad(x["travel_angle"])
    work = np.deg2rad(x["work_angle"])
    q_WT = gq.torch_from_angles(travel, work)
    a = gq.pointing(q_WT)
    lift = np.where(on, 0.0, 60.0)
    ctwd = x["ctwd"] + lift
    pz = ctwd * (-a[:, 2])
    p = np.stack([px * 1e-3, x["aim"] * 1e-3, pz * 1e-3], axis=1)
    speed = gq.travel_speed(t, p[:, 0], 0.5) * 1e3
    vision_ok = np.ones(t.size, bool)
    for s0, s1 in spec.vision_dropouts:
        vision_ok &= ~((t >= s0) & (t < s1))
    df = pd.DataFrame(
        {
            "t_ns": (t0_ns + np.round(t * 1e9)).astype(np.int64),
            "q_w": q_WT[:, 0], "q_x": q_WT[:, 1], "q_y": q_WT[:, 2], "q_z": q_WT[:, 3],
            "tip_x_mm": p[:, 0] * 1e3, "tip_y_mm": p[:, 1] * 1e3, "tip_z_mm": p[:, 2] * 1e3,
            "work_angle_deg": np.rad2deg(gq.work_angle(q_WT)),
            "travel_angle_deg": np.rad2deg(gq.travel_angle(q_WT)),
            "travel_speed_mm_s": speed,
            "ctwd_mm": gq.ctwd(q_WT, p) * 1e3,
            "aim_mm": gq.aim(p) * 1e3,
            "vision_ok": vision_ok,
            "imu_ok": np.ones(t.size, bool),
        }
    )  # fmt: skip
    df.attrs["t_on_s"], df.attrs["t_off_s"] = t_on, t_off
    return df
