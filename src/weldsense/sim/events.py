"""Vision-breaking events: when they happen and how strong they are at a frame.

An event is ``VisionEvent(kind, t0, t1)`` in s from the session start.  Its
strength ramps up and down smoothly; ``flash`` rises in one frame and decays.
``occlusion`` and ``flash`` hide the tip for their whole span (``visible = 0`` in
truth.csv); ``smoke`` lowers the contrast; ``features_lost`` is a torch pose
(turned toward the camera, see :func:`weldsense.sim.motion.weld_motion`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .scenarios import Scenario

HIDES_TIP = ("occlusion", "flash")


@dataclass(frozen=True)
class VisionEvent:
    kind: str
    t0: float
    t1: float

    def strength(self, t):
        """0 outside, up to 1 inside; occlusion is full from t0 to t1 (it slides in just before)."""
        if self.kind == "flash":
            if t < self.t0 or t > self.t1:
                return 0.0
            return float(np.exp(-3.0 * (t - self.t0) / max(self.t1 - self.t0, 1e-3)))
        ramp = 0.2 if self.kind == "occlusion" else 0.3
        if self.kind == "occlusion":
            if self.t0 <= t <= self.t1:
                return 1.0
            if self.t0 - ramp < t < self.t0:
                return float((t - (self.t0 - ramp)) / ramp)
            if self.t1 < t < self.t1 + ramp:
                return float(1.0 - (t - self.t1) / ramp)
            return 0.0
        if t < self.t0 or t > self.t1:
            return 0.0
        r = min(ramp, 0.5 * (self.t1 - self.t0))
        return float(min(1.0, (t - self.t0) / r, (self.t1 - t) / r))

    def progress(self, t):
        return float(np.clip((t - self.t0) / max(self.t1 - self.t0, 1e-9), 0.0, 1.0))

    def covers(self, t):
        return self.t0 <= t <= self.t1


def plan_events(scn: Scenario, t_on: float, t_off: float, rng: np.random.Generator) -> list[VisionEvent]:
    """The scenario's planned events (pass fractions -> s) plus its random natural hiccups."""
    out = []
    span = t_off - t_on
    for kind, frac, dur in scn.events:
        t0 = t_on + float(frac) * span
        t1 = min(t0 + float(dur), t_off)
        if t1 > t0:
            out.append(VisionEvent(str(kind), t0, t1))
    for _ in range(int(scn.hiccups)):
        kind = "occlusion" if rng.random() < 0.6 else "smoke"
        dur = rng.uniform(0.2, 0.4) if kind == "occlusion" else rng.uniform(0.5, 0.9)
        for _try in range(20):
            t0 = t_on + rng.uniform(0.1, 0.9) * span
            t1 = t0 + dur
            if t1 < t_off and all(t1 + 0.5 < e.t0 or t0 > e.t1 + 0.5 for e in out):
                out.append(VisionEvent(kind, t0, t1))
                break
    return sorted(out, key=lambda e: e.t0)
