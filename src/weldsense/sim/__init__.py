"""The simulator: synthetic welding sessions with ground truth (writes session folders).

    from weldsense.sim import simulate
    simulate("gtaw-side", seed=1, out="session", duration_s=8)

Scenarios live in :data:`weldsense.sim.scenarios.SCENARIOS`; see docs/simulator.md.
"""

from .run import simulate
from .scenarios import SCENARIOS, Scenario

__all__ = ["simulate", "SCENARIOS", "Scenario"]
